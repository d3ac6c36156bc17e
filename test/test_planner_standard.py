"""The planner's standard robot interfaces over real DDS.

A goal given in a fixture's frame (placed by TF) is planned in base_link and executed through
control_msgs/FollowJointTrajectory by a stand-in joint trajectory controller, which checks the
joints it gets against the VS-087's forward kinematics; the plan also comes as
trajectory_msgs/MultiDOFJointTrajectory and as a nav_msgs/Path stamped with real times.
"""

import os

import numpy as np
import pytest
from test_planner_doubles import rigid_low_top
from wait_helpers import spin_in_thread, wait_until

os.environ['ROS_DOMAIN_ID'] = '46'

import rclpy  # noqa: E402
from control_msgs.action import FollowJointTrajectory  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from obb_fabric_msgs.action import PlanTransport  # noqa: E402
from obb_fabric_msgs.msg import Obstacle, PlannedTrajectory  # noqa: E402
from rclpy.action import ActionClient, ActionServer  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory  # noqa: E402

from obb_fabric.cell_geometry import GOAL, START  # noqa: E402
from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS  # noqa: E402
from obb_fabric.tf_buffer import message_matrix, transform_matrix  # noqa: E402
from obb_fabric.tf_io import TfBroadcaster  # noqa: E402
from obb_fabric_driver import vs087_kinematics as kinematics  # noqa: E402
from obb_fabric_driver.trajectory_check import samples_from_msg  # noqa: E402

#: A fixture frame: base_link turned a quarter about z and shifted.
T_BASE_FIXTURE = transform_matrix([0.2, -0.1, 0.0], [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)])


def _seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def test_goal_in_a_tf_frame_runs_through_follow_joint_trajectory():
    rclpy.init(args=['--ros-args', '-p', 'transport_planner:model:=rigid',
                     '-p', 'transport_planner:search:=paper',
                     '-p', 'transport_planner:execute_via:=follow_joint_trajectory',
                     '-p', 'transport_planner:follow_joint_trajectory_action:='
                           'arm_controller/follow_joint_trajectory'])
    from obb_fabric_planner.transport_planner_node import TransportPlannerNode
    planner = TransportPlannerNode()
    cell = rclpy.create_node('cell_stand_in')
    executor = spin_in_thread(planner, cell, threads=4)
    got = {'joint': [], 'multi': [], 'path': [], 'plan': []}

    def follow(goal_handle):
        """Record the goal and report success, as a joint trajectory controller would."""
        got['joint'].append(goal_handle.request.trajectory)
        goal_handle.succeed()
        return FollowJointTrajectory.Result(error_code=0)

    ActionServer(cell, FollowJointTrajectory, 'arm_controller/follow_joint_trajectory', follow)
    cell.create_subscription(MultiDOFJointTrajectory, '/planner/multi_dof_trajectory',
                             got['multi'].append, LATCHED_QOS)
    cell.create_subscription(Path, '/planner/path', got['path'].append, LATCHED_QOS)
    cell.create_subscription(PlannedTrajectory, '/planner/trajectory', got['plan'].append,
                             LATCHED_QOS)
    # The robot's joint state at the start, as the controller's broadcaster publishes it.
    tool_down = np.eye(4)
    tool_down[:3, :3] = np.diag([1.0, -1.0, -1.0])
    tool_down[:3, 3] = START
    q_start = kinematics.inverse(tool_down, np.zeros(6), fig=5)
    joints = cell.create_publisher(JointState, '/joint_states', RELIABLE_QOS)
    TfBroadcaster(cell).send_static('base_link', 'fixture', T_BASE_FIXTURE,
                                    cell.get_clock().now().to_msg())
    inverse = np.linalg.inv(T_BASE_FIXTURE)
    start_f, goal_f = ((inverse @ np.r_[p, 1.0])[:3] for p in (START, GOAL))
    obstacle = Obstacle()
    obstacle.header.frame_id = 'base_link'
    obstacle.x_min, obstacle.x_max, obstacle.z_max = 0.0, 0.2, rigid_low_top()
    goal = PlanTransport.Goal(obstacles=[obstacle], execute=True, frame_id='fixture')
    goal.start.x, goal.start.y, goal.start.z = map(float, start_f)
    goal.goal.x, goal.goal.y, goal.goal.z = map(float, goal_f)
    client = ActionClient(cell, PlanTransport, 'plan_transport')
    try:
        assert client.wait_for_server(timeout_sec=20.0)
        state = JointState(name=list(kinematics.JOINT_NAMES), position=q_start.tolist())
        assert wait_until(lambda: (joints.publish(state),
                                   planner.joint_executor.seed is not None)[1], 10.0, period=0.05)
        sent = client.send_goal_async(goal)
        assert wait_until(sent.done, 20.0) and sent.result().accepted
        done = sent.result().get_result_async()
        assert wait_until(done.done, 60.0)
        result = done.result().result
        assert result.success, result.message
        assert 'controller: error code 0' in result.message
        assert wait_until(lambda: got['multi'] and got['path'] and got['plan'], 10.0)
    finally:
        executor.shutdown()
        for node in (planner, cell):
            node.destroy_node()
        rclpy.shutdown()

    plan = got['plan'][-1]
    times, positions, velocities, _ = samples_from_msg(plan)
    # The fixture-frame goal was planned in base_link.
    np.testing.assert_allclose(positions[0], START, atol=1e-9)
    np.testing.assert_allclose(positions[-1], GOAL, atol=1e-9)

    multi = got['multi'][-1]
    assert multi.joint_names == ['tool0'] and multi.header.frame_id == 'base_link'
    assert len(multi.points) == len(times)
    assert [_seconds(p.time_from_start) for p in multi.points] == pytest.approx(times, abs=1e-9)
    for point, p, v in zip(multi.points[::25], positions[::25], velocities[::25], strict=True):
        pose = message_matrix(point.transforms[0])
        np.testing.assert_allclose(pose[:3, 3], p, atol=1e-12)
        np.testing.assert_allclose(pose[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)   # tool down
        linear = point.velocities[0].linear
        np.testing.assert_allclose([linear.x, linear.y, linear.z], v, atol=1e-12)

    path = got['path'][-1]
    def ns(stamp):
        return stamp.sec * 10**9 + stamp.nanosec
    stamps = np.array([ns(p.header.stamp) - ns(path.header.stamp) for p in path.poses]) * 1e-9
    assert stamps == pytest.approx(times, abs=2e-9) and stamps[-1] > 1.0

    joint = got['joint'][-1]
    assert joint.joint_names == list(kinematics.JOINT_NAMES)
    assert len(joint.points) == len(times)
    q = np.array([p.positions for p in joint.points])
    np.testing.assert_allclose(q[0], q_start, atol=1e-9)        # seeded from joint_states
    assert all(kinematics.within_limits(row) for row in q)
    for row, p in zip(q, positions, strict=True):
        np.testing.assert_allclose(kinematics.forward(row)[:3, 3], p, atol=1e-9)
    assert np.abs(np.diff(q, axis=0)).max() < 0.05          # no configuration jump (rad/8 ms)
    assert [_seconds(p.time_from_start) for p in joint.points] == pytest.approx(times, abs=1e-9)


def test_an_injected_predictor_is_the_one_that_plans():
    """The test hook TransportPlannerNode(predictor=...): no model is loaded, the object plans."""
    from obb_fabric_planner.transport_planner_node import TransportPlannerNode
    from obb_fabric_predictor.baselines import RigidPredictor

    class CountingRigid(RigidPredictor):
        calls = 0

        def rollout(self, *args, **kwargs):
            self.calls += 1
            return super().rollout(*args, **kwargs)

    rclpy.init(args=['--ros-args', '-p', 'transport_planner:search:=paper'])
    predictor = CountingRigid()
    planner = TransportPlannerNode(predictor=predictor)
    cell = rclpy.create_node('cell_stand_in')
    executor = spin_in_thread(planner, cell, threads=4)
    obstacle = Obstacle()
    obstacle.header.frame_id = 'base_link'
    obstacle.x_min, obstacle.x_max, obstacle.z_max = 0.0, 0.2, rigid_low_top()
    client = ActionClient(cell, PlanTransport, 'plan_transport')
    try:
        assert planner.predictor is predictor and planner.window == 1
        assert client.wait_for_server(timeout_sec=20.0)
        sent = client.send_goal_async(PlanTransport.Goal(obstacles=[obstacle]))
        assert wait_until(sent.done, 20.0) and sent.result().accepted
        done = sent.result().get_result_async()
        assert wait_until(done.done, 60.0)
        result = done.result().result
    finally:
        executor.shutdown()
        for node in (planner, cell):
            node.destroy_node()
        rclpy.shutdown()
    assert result.success, result.message
    assert 0 < result.candidates_safe < result.candidates_total == 25
    assert predictor.calls > 0
    assert "predictor 'injected CountingRigid' is not a checkpoint" in result.clearance_source
