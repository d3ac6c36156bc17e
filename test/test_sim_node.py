"""The sim_cell node over DDS: live topics, a PlannedTrajectory executed, the fake RC8 path."""

import os
import time

import numpy as np
import pytest

os.environ['ROS_DOMAIN_ID'] = '70'

import rclpy  # noqa: E402
from obb_fabric_msgs.msg import EndpointState, FabricObb, PlannedTrajectory  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from obb_fabric.cell_geometry import (  # noqa: E402
    CAMERA_POSITION,
    CAMERA_QUATERNION,
    GOAL,
    PAPER_CASES,
    START,
)
from obb_fabric.geometry import pose_matrix  # noqa: E402
from obb_fabric.pointcloud import read_points  # noqa: E402
from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS  # noqa: E402
from obb_fabric.tf_io import TfListener  # noqa: E402
from obb_fabric.trajectory import TransportTrajectory  # noqa: E402
from obb_fabric_app.bringup import NodeThreads  # noqa: E402
from obb_fabric_planner.trajectory_msg import trajectory_to_msg  # noqa: E402
from obb_fabric_sim.sim_cell_node import SimCellNode  # noqa: E402

PARAMS = {'camera_width': 56, 'camera_height': 40, 'real_time_factor': 1.0,
          'obstacle': 'case1'}


@pytest.fixture
def graph():
    args = ['--ros-args'] + [a for k, v in PARAMS.items() for a in ('-p', f'{k}:={v}')]
    rclpy.init(args=args)
    threads = NodeThreads()      # an executor per node: a shared one starves the sim's timer
    yield threads
    threads.stop()
    rclpy.try_shutdown()


def _wait(predicate, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.05)
    return predicate()


def test_sim_cell_publishes_and_executes_a_planned_trajectory(graph):
    sim = graph.add(SimCellNode())
    client = graph.add(rclpy.create_node('sim_client'))
    endpoints, clouds, boxes = [], [], []
    client.create_subscription(EndpointState, '/robot/endpoint', endpoints.append, RELIABLE_QOS)
    tf = TfListener(client)
    client.create_subscription(PointCloud2, '/camera/points', clouds.append, SENSOR_QOS)
    client.create_subscription(FabricObb, '/sim/fabric_obb', boxes.append, RELIABLE_QOS)
    assert _wait(lambda: len(clouds) >= 3 and len(boxes) >= 3, 20.0)
    cloud = read_points(clouds[-1], organized=True)
    assert cloud.shape == (40, 56, 3) and clouds[-1].header.frame_id == 'camera_optical_frame'
    assert abs(boxes[-1].theta - np.pi / 2) < np.radians(3)
    # TF: the twin's camera pose (static) and tool0 at the endpoint.
    assert _wait(lambda: tf.can_transform('base_link', 'tool0'), 5.0)
    np.testing.assert_allclose(tf.lookup('base_link', 'camera_optical_frame'),
                               pose_matrix(CAMERA_POSITION, CAMERA_QUATERNION), atol=1e-6)
    np.testing.assert_allclose(tf.lookup('base_link', 'tool0')[:3, 3], START, atol=1e-6)
    trajectory = TransportTrajectory(START, (0.25, START[1], -0.92), GOAL)
    plans = client.create_publisher(PlannedTrajectory, '/planner/trajectory', LATCHED_QOS)
    plans.publish(trajectory_to_msg(trajectory, client.get_clock().now().to_msg()))

    def at_goal():
        p = endpoints[-1].position
        return np.linalg.norm([p.x - GOAL[0], p.y - GOAL[1], p.z - GOAL[2]]) < 1e-6

    assert _wait(at_goal, 40.0)
    xs = np.array([m.position.x for m in endpoints])
    assert xs.max() == pytest.approx(START[0]) and np.all(np.diff(xs) <= 1e-9)
    tilts = [abs(b.theta - np.pi / 2) for b in boxes]
    assert max(tilts) > np.radians(20)                  # it swung on the way
    assert sim.cell.obstacle_cases == [PAPER_CASES[0]]


def test_sim_cell_follows_the_in_process_fake_rc8(graph):
    from obb_fabric_driver.demo_trajectory import rest_to_rest
    from obb_fabric_driver.streaming import DensoSession, SessionConfig, run_trajectory
    from obb_fabric_driver.trajectory_check import MotionLimits

    overrides = [Parameter('endpoint_source', value='fake_rc8'),
                 Parameter('fake_rc8_port', value=0),
                 Parameter('fake_rc8_max_empty_cycles', value=10)]
    sim = graph.add(SimCellNode(parameter_overrides=overrides))
    goal = START + np.array([-0.08, 0.0, 0.04])
    config = SessionConfig(connection=f'tcp:127.0.0.1:{sim.fake_rc8.port}', timeout_s=1.0,
                           cycle_timeout_s=0.3)
    with DensoSession(config) as session:
        result = run_trajectory(session, rest_to_rest(START, goal, 1.0), MotionLimits())
    assert result.success, result.reason
    assert _wait(lambda: np.allclose(sim.cell.endpoint, goal, atol=1e-9), 10.0)
