"""A separate OS process for test_foundation_dds: publishes known FabricObbs and a big cloud.

Usage: python dds_sender.py N_POINTS SECONDS. Publishes reliably until a subscriber has been
matched for a while, then exits, so the receiver in the test process checks the content.
"""

import sys
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time

from obb_fabric.obb import obb_to_msg
from obb_fabric.pointcloud import make_cloud
from obb_fabric.qos import RELIABLE_QOS


def known_points(n: int) -> np.ndarray:
    """Return the cloud both sides agree on: a seeded (n, 3) float32 array."""
    return np.random.default_rng(7).normal(size=(n, 3)).astype(np.float32)


def main() -> int:
    """Publish OBB k = (k, 1, 2, 3, 4, 5, 6) and the known cloud at 20 Hz for SECONDS."""
    n_points, seconds = int(sys.argv[1]), float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node('dds_sender')
    from obb_fabric_msgs.msg import FabricObb
    from sensor_msgs.msg import PointCloud2
    obb_pub = node.create_publisher(FabricObb, '/fabric/obb', RELIABLE_QOS)
    cloud_pub = node.create_publisher(PointCloud2, '/camera/points', RELIABLE_QOS)
    cloud = make_cloud(known_points(n_points), 'camera', Time(sec=1, nanosec=2))
    deadline = time.monotonic() + seconds
    k = 0
    while time.monotonic() < deadline:
        obb_pub.publish(obb_to_msg([k, 1, 2, 3, 4, 5, 6], Time(sec=k), partial=k % 2 == 1))
        cloud_pub.publish(cloud)
        k += 1
        time.sleep(0.05)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
