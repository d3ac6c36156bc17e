"""A cell plugged in through standard interfaces, over real DDS.

- TF: a camera driver's cloud in its own optical frame (`camera_depth_optical_frame`, placed by
  a hand-eye transform base_link -> camera_link and the driver's camera_link -> optical frame
  on tf_static), with padded rows, gives the same OBB as the fallback camera pose parameters;
- the endpoint of a robot that is not DENSO's: geometry_msgs PoseStamped (+ TwistStamped) or
  TF base_link -> tool0 -> obb_fabric_msgs/EndpointState (endpoint_adapter).
"""

import os
import time

import numpy as np
import pytest
from wait_helpers import spin_in_thread, wait_until

os.environ['ROS_DOMAIN_ID'] = '45'

import rclpy  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import PoseStamped, TwistStamped  # noqa: E402
from obb_fabric_msgs.msg import EndpointState, FabricObb  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from obb_fabric.cell_geometry import START  # noqa: E402
from obb_fabric.endpoint_adapter_node import EndpointAdapterNode  # noqa: E402
from obb_fabric.obb import obb_from_msg  # noqa: E402
from obb_fabric.pointcloud import make_cloud  # noqa: E402
from obb_fabric.qos import RELIABLE_QOS, SENSOR_QOS  # noqa: E402
from obb_fabric.tf_buffer import transform_matrix  # noqa: E402
from obb_fabric.tf_io import TfBroadcaster  # noqa: E402
from obb_fabric_perception.fabric_obb import fabric_obb  # noqa: E402
from obb_fabric_perception.fabric_perception_node import FabricPerceptionNode  # noqa: E402
from obb_fabric_perception.synthetic_scene import SheetPose, SyntheticCamera  # noqa: E402

CAMERA = SyntheticCamera(width=280, height=200)
POSE = np.asarray(CAMERA.pose)                      # T_base_optical of the synthetic camera
#: The driver's camera_link -> optical frame (REP-103: z forward, x right, y down).
T_LINK_OPTICAL = transform_matrix([0.0, -0.02, 0.0], [-0.5, 0.5, -0.5, 0.5])
T_BASE_LINK = POSE @ np.linalg.inv(T_LINK_OPTICAL)  # what a hand-eye calibration gives
T0 = 1_700_000_200.0


def _stamp(seconds: float) -> Time:
    ns = int(round(seconds * 1e9))
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


@pytest.fixture(scope='module')
def ros():
    rclpy.init()
    executor = spin_in_thread(threads=3)
    yield executor
    executor.shutdown()
    rclpy.shutdown()


def _padded(msg: PointCloud2, pad: int) -> PointCloud2:
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.row_step)
    msg.data = np.concatenate([rows, np.zeros((msg.height, pad), np.uint8)], axis=1).tobytes()
    msg.row_step += pad
    return msg


def test_a_cloud_in_a_tf_frame_with_padded_rows_gives_the_fallback_pose_obb(ros):
    perception = FabricPerceptionNode()
    perception.set_parameters([Parameter('use_obstacles', Parameter.Type.BOOL, False)])
    probe = rclpy.create_node('tf_probe')
    ros.add_node(perception)
    ros.add_node(probe)
    received = []
    probe.create_subscription(FabricObb, '/fabric/obb', received.append, RELIABLE_QOS)
    cloud_pub = probe.create_publisher(PointCloud2, '/camera/points', SENSOR_QOS)
    endpoint_pub = probe.create_publisher(EndpointState, '/robot/endpoint', RELIABLE_QOS)
    tf = TfBroadcaster(probe)
    tf.send_static('base_link', 'camera_link', T_BASE_LINK, _stamp(0.0))
    tf.send_static('camera_link', 'camera_depth_optical_frame', T_LINK_OPTICAL, _stamp(0.0))
    points = CAMERA.render(SheetPose(tilt=np.radians(15.0)))
    for t in (T0 - 0.05, T0 + 0.05):
        msg = EndpointState()
        msg.header.stamp, msg.header.frame_id = _stamp(t), 'base_link'
        msg.position.x, msg.position.y, msg.position.z = map(float, START)
        endpoint_pub.publish(msg)
    assert wait_until(lambda: len(perception.endpoints) == 2)
    cloud = _padded(make_cloud(points, 'camera_depth_optical_frame', _stamp(T0)), 12)
    try:
        assert wait_until(lambda: received, every=lambda: cloud_pub.publish(cloud), period=0.1)
        # The fallback parameters give the same pose as the TF chain: the same box.
        expected = fabric_obb(points, POSE, START)
        assert received[0].header.frame_id == 'base_link'
        np.testing.assert_allclose(obb_from_msg(received[0]), expected.state, atol=1e-5)
        assert received[0].point_count == expected.point_count
        # A frame TF does not know, and that is not the fallback frame: dropped, and said so.
        warnings = []
        original = perception.warn
        perception.warn = lambda text: (warnings.append(text), original(text))
        stray = make_cloud(points, 'camera_color_optical_frame', _stamp(T0 + 0.01))
        assert wait_until(lambda: any('unknown frame' in w for w in warnings),
                          every=lambda: cloud_pub.publish(stray), period=0.1)
        time.sleep(0.3)
        assert all(box.header.stamp == _stamp(T0) for box in received)
    finally:
        for node in (perception, probe):
            ros.remove_node(node)
            node.destroy_node()


def test_endpoint_adapter_from_pose_and_twist_and_from_tf(ros):
    probe = rclpy.create_node('adapter_probe')
    states = []
    probe.create_subscription(EndpointState, '/robot/endpoint', states.append, RELIABLE_QOS)
    pose_pub = probe.create_publisher(PoseStamped, '/robot/pose', RELIABLE_QOS)
    twist_pub = probe.create_publisher(TwistStamped, '/robot/twist', RELIABLE_QOS)
    tf = TfBroadcaster(probe)
    # The robot reports its tool in its own base frame `world`, 1 m above base_link.
    tf.send_static('base_link', 'world', transform_matrix([0.0, 0.0, 1.0], [0, 0, 0, 1]),
                   _stamp(0.0))
    adapter = EndpointAdapterNode()
    retired = []  # nodes taken off the executor, destroyed only at the end (see below)
    ros.add_node(probe)
    ros.add_node(adapter)
    try:
        assert wait_until(lambda: adapter.tf.can_transform('base_link', 'world'))
        for k, (x, with_twist) in enumerate([(0.30, False), (0.32, False), (0.34, True)]):
            t = T0 + 0.1 * k
            if with_twist:
                twist = TwistStamped()
                twist.header.stamp = _stamp(t)
                twist.twist.linear.x = -0.5
                twist_pub.publish(twist)
                assert wait_until(lambda: adapter.twist is not None)
            pose = PoseStamped()
            pose.header.stamp, pose.header.frame_id = _stamp(t), 'world'
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, 0.45, -2.0
            pose.pose.orientation.w = 1.0
            pose_pub.publish(pose)
            assert wait_until(lambda n=k + 1: len(states) == n)
        got = [(s.position.x, s.position.z, s.velocity.x) for s in states]
        assert got[0] == pytest.approx((0.30, -1.0, 0.0))
        assert got[1] == pytest.approx((0.32, -1.0, 0.2))   # (0.32 - 0.30) / 0.1 s
        assert got[2] == pytest.approx((0.34, -1.0, -0.5))  # the robot's own twist
        assert all(s.header.frame_id == 'base_link' for s in states)

        # Source tf: base_link -> tool0 sampled at `rate` on the node clock.
        # Not destroyed here: the spinning executor may still be building its wait set from
        # the removed node, and a destroyed handle there kills the spin thread (seen in CI).
        ros.remove_node(adapter)
        retired.append(adapter)
        adapter = EndpointAdapterNode(parameter_overrides=[
            Parameter('source', Parameter.Type.STRING, 'tf')])
        ros.add_node(adapter)
        states.clear()
        tool = transform_matrix([0.1, 0.45, -1.0], [1, 0, 0, 0])
        assert wait_until(lambda: len(states) >= 3, every=lambda: tf.send(
            'base_link', 'tool0', tool, probe.get_clock().now().to_msg()), period=0.1)
        assert (states[-1].position.x, states[-1].position.y, states[-1].position.z) == \
            pytest.approx((0.1, 0.45, -1.0))
        assert states[-1].velocity.x == pytest.approx(0.0)
    finally:
        for node in (adapter, probe, *retired):
            ros.remove_node(node)
            node.destroy_node()
