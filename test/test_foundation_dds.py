"""Two OS processes exchange FabricObb messages and a 200,000-point PointCloud2 over real DDS."""

import os
import pathlib
import subprocess
import sys

import numpy as np

os.environ['ROS_DOMAIN_ID'] = '41'

import rclpy  # noqa: E402
from obb_fabric_msgs.msg import FabricObb  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from wait_helpers import wait_until  # noqa: E402

from obb_fabric.obb import obb_from_msg  # noqa: E402
from obb_fabric.pointcloud import read_points  # noqa: E402
from obb_fabric.qos import RELIABLE_QOS  # noqa: E402

SENDER = pathlib.Path(__file__).with_name('dds_sender.py')
N_POINTS = 200_000


def test_obbs_and_big_cloud_cross_processes(ros_client):
    node = ros_client
    sys.path.insert(0, str(SENDER.parent))
    from dds_sender import known_points
    boxes, clouds = [], []
    node.create_subscription(FabricObb, '/fabric/obb', boxes.append, RELIABLE_QOS)
    node.create_subscription(PointCloud2, '/camera/points', clouds.append, RELIABLE_QOS)
    sender = subprocess.Popen([sys.executable, str(SENDER), str(N_POINTS), '12'],
                              env=dict(os.environ))
    try:
        wait_until(lambda: len(boxes) >= 5 and len(clouds) >= 2, 30,
                   every=lambda: rclpy.spin_once(node, timeout_sec=0.1), period=0.0)
    finally:
        sender.terminate()
        sender.wait(timeout=10)
    assert len(boxes) >= 5, f'only {len(boxes)} FabricObb received'
    assert len(clouds) >= 2, f'only {len(clouds)} clouds received'
    for box in boxes:
        k = obb_from_msg(box)[0]
        np.testing.assert_array_equal(obb_from_msg(box)[1:], [1, 2, 3, 4, 5, 6])
        assert box.header.stamp.sec == k and box.partial == (k % 2 == 1)
    ks = [obb_from_msg(b)[0] for b in boxes]
    assert ks == sorted(ks), 'reliable stream arrived out of order'
    cloud = clouds[-1]
    assert (cloud.width, cloud.header.frame_id) == (N_POINTS, 'camera')
    np.testing.assert_array_equal(read_points(cloud), known_points(N_POINTS))
