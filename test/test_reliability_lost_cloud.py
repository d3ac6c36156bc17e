"""A 60 MB cloud from another process does not vanish silently: DDS loses it, the node logs it.

The publisher is a separate process (as a camera driver is); a cloud that large does not fit
the transport, and fabric_perception reports the gap it leaves from the subscription's
message-lost event. (One that does arrive is rejected by `max_cloud_bytes`, also logged:
test_reliability_inputs.py.)
"""

import os
import subprocess
import sys
import textwrap
import time

os.environ['ROS_DOMAIN_ID'] = '132'

import rclpy  # noqa: E402
from wait_helpers import spin_in_thread  # noqa: E402

from obb_fabric.ros_node import ros_args_with_defaults  # noqa: E402

PUBLISHER = textwrap.dedent("""
    import time
    import numpy as np
    import rclpy
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import PointCloud2
    from obb_fabric.pointcloud import make_cloud
    from obb_fabric.qos import SENSOR_QOS
    from obb_fabric.ros_node import ros_args_with_defaults
    rclpy.init(args=ros_args_with_defaults(['camera']))
    node = rclpy.create_node('camera_driver')
    pub = node.create_publisher(PointCloud2, 'camera/points', SENSOR_QOS)
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)
    small = make_cloud(np.ones((10, 10, 3), np.float32), 'camera', Time(sec=1))
    big = make_cloud(np.ones((1, 5_000_000, 3), np.float32), 'camera', Time(sec=2))  # 60 MB
    for sec in (1, 2):
        small.header.stamp = Time(sec=sec)
        pub.publish(small)
        time.sleep(0.3)
    pub.publish(big)
    time.sleep(1.5)
    for sec in (5, 6, 7):
        small.header.stamp = Time(sec=sec)
        pub.publish(small)
        time.sleep(0.3)
    time.sleep(1.0)
""")


def test_a_60_mb_cloud_lost_by_dds_is_logged():
    rclpy.init(args=ros_args_with_defaults(['test']))
    from obb_fabric_perception.fabric_perception_node import FabricPerceptionNode
    node = FabricPerceptionNode()
    lines = []

    class Lines:
        def warning(self, text):
            lines.append(text)

        error = info = warning

    node.input_log.logger = Lines()
    executor = spin_in_thread(node, threads=2)
    try:
        subprocess.run([sys.executable, '-c', PUBLISHER], timeout=90, check=True)
        time.sleep(1.0)
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.shutdown()
    logged = [line for line in lines if 'lost in transport' in line or 'max_cloud_bytes' in line]
    assert logged, lines
