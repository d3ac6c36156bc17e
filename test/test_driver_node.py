"""The denso_bridge node in its own process over DDS, streaming to fake_rc8 in this one."""

import contextlib
import os
import subprocess
import sys

import numpy as np
import pytest

os.environ['ROS_DOMAIN_ID'] = '60'

import rclpy  # noqa: E402
from action_msgs.msg import GoalStatus  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Point, Vector3  # noqa: E402
from obb_fabric_msgs.action import ExecuteTrajectory  # noqa: E402
from obb_fabric_msgs.msg import EndpointState, PlannedTrajectory  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from tf2_msgs.msg import TFMessage  # noqa: E402
from wait_helpers import wait_until  # noqa: E402

from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS  # noqa: E402
from obb_fabric.tf_buffer import message_matrix  # noqa: E402
from obb_fabric.tf_io import TF_QOS  # noqa: E402
from obb_fabric_driver.demo_trajectory import rest_to_rest  # noqa: E402
from obb_fabric_driver.fake_rc8 import FakeRc8  # noqa: E402

OFFSET = np.array([-0.06, 0.0, 0.03])


def trajectory_msg(traj, stamp):
    msg = PlannedTrajectory()
    msg.header.frame_id = 'base_link'
    msg.header.stamp = stamp
    msg.time_from_start = [float(t) for t in traj.t]
    msg.positions = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in traj.p]
    msg.velocities = [Vector3(x=float(x), y=float(y), z=float(z)) for x, y, z in traj.v]
    msg.accelerations = [Vector3(x=float(x), y=float(y), z=float(z)) for x, y, z in traj.a]
    return msg


def spin_until(node, condition, timeout):
    return wait_until(condition, timeout, every=lambda: rclpy.spin_once(node, timeout_sec=0.05),
                      period=0.0)


def run_goal(node, client, msg, cancel_after_poses=None):
    """Send a goal; cancel it once feedback reports cancel_after_poses poses sent, if given.

    A count, not a delay: on a loaded machine a fixed delay can end before the arm moved.
    """
    feedback = []
    sent = client.send_goal_async(ExecuteTrajectory.Goal(trajectory=msg),
                                  feedback_callback=lambda f: feedback.append(f.feedback))
    assert spin_until(node, sent.done, 10)
    handle = sent.result()
    assert handle.accepted
    if cancel_after_poses is not None:
        assert spin_until(node, lambda: feedback and
                          feedback[-1].poses_sent >= cancel_after_poses, 20)
        handle.cancel_goal_async()
    result = handle.get_result_async()
    assert spin_until(node, result.done, 20)
    return result.result(), feedback


@contextlib.contextmanager
def bridge_cell(execute_from_topic=False):
    """fake_rc8 here, denso_bridge in a subprocess, and a client node; -> (fake, node)."""
    # Tolerant of a loaded test machine: this test is about the action and its reports over DDS;
    # the strict controller's timing is test_driver_streaming's and bench driver's.
    with FakeRc8(port=0, max_empty_cycles=50, holder_timeout_s=2.0) as fake:
        process = subprocess.Popen(
            [sys.executable, '-m', 'obb_fabric_driver.denso_bridge_node', '--ros-args',
             '-p', f'controller:=tcp:127.0.0.1:{fake.port}', '-p', 'poll_period:=0.05',
             '-p', 'status_period:=0.2', '-p', 'cycle_timeout:=1.0',
             '-p', f'execute_from_topic:={execute_from_topic}'],
            env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        rclpy.init()
        node = rclpy.create_node('bridge_test_client')
        try:
            yield fake, node
        finally:
            node.destroy_node()
            rclpy.shutdown()
            process.terminate()
            print(process.communicate(timeout=20)[0])


def test_action_goal_streams_the_plan_and_reports_over_dds():
    with bridge_cell() as (fake, node):
        action_goals(fake, node)


def action_goals(fake, node):
    endpoints, statuses, tf = [], [], []
    node.create_subscription(EndpointState, '/robot/endpoint', endpoints.append, RELIABLE_QOS)
    node.create_subscription(TFMessage, '/tf', tf.append, TF_QOS)
    node.create_subscription(DiagnosticArray, '/robot/status', statuses.append, RELIABLE_QOS)
    client = ActionClient(node, ExecuteTrajectory, 'execute_trajectory')
    assert client.wait_for_server(timeout_sec=30), 'action server did not come up'
    assert spin_until(node, lambda: endpoints, 10), 'no idle @CURRENT_POSITION poll'
    start = fake.commanded_endpoint()
    polled = endpoints[-1].position
    np.testing.assert_allclose([polled.x, polled.y, polled.z], start)
    # The same flange pose on TF, base_link -> tool0, tool pointing down.
    assert spin_until(node, lambda: tf, 5)
    tool = tf[-1].transforms[0]
    assert (tool.header.frame_id, tool.child_frame_id) == ('base_link', 'tool0')
    np.testing.assert_allclose(message_matrix(tool.transform)[:3, 3], start, atol=1e-9)
    np.testing.assert_allclose(message_matrix(tool.transform)[:3, 2], [0, 0, -1], atol=1e-9)

    traj = rest_to_rest(start, start + OFFSET, 1.0)
    result, feedback = run_goal(node, client, trajectory_msg(traj, node.get_clock().now().to_msg()))
    assert result.status == GoalStatus.STATUS_SUCCEEDED, result.result.message
    assert result.result.success and result.result.poses_sent == 129
    _, poses = fake.pose_log()
    np.testing.assert_allclose(poses[-1, :3] / 1000, start + OFFSET, atol=1e-12)
    assert len(feedback) >= 5
    assert [f.poses_sent for f in feedback] == sorted(f.poses_sent for f in feedback)
    streamed = [e for e in endpoints if e.velocity.x < -1e-3]  # replies while moving in -x
    assert len(streamed) > 50
    # The goal reached on /robot/endpoint (a buffered stream's last replies come while its
    # queue still holds the last poses: then from the idle poll that follows).
    assert spin_until(node, lambda: min(e.position.x for e in endpoints) == pytest.approx(
        (start + OFFSET)[0], abs=1e-9), 5)
    def values(status):
        return {kv.key: kv.value for kv in status.status[0].values}
    assert spin_until(node, lambda: any(
        values(s)['state'] == 'idle' and 'completed' in values(s).get('last_result', '')
        for s in statuses), 5)
    assert statuses[-1].status[0].level == DiagnosticStatus.OK

    bad = rest_to_rest(fake.commanded_endpoint(), start + [0, 0, 0.5], 1.0)
    result, _ = run_goal(node, client, trajectory_msg(bad, node.get_clock().now().to_msg()))
    assert not result.result.success and 'outside the workspace' in result.result.message
    assert result.result.poses_sent == 0

    here = fake.commanded_endpoint()
    back = rest_to_rest(here, start, 1.0)
    result, _ = run_goal(node, client, trajectory_msg(back, node.get_clock().now().to_msg()),
                         cancel_after_poses=40)
    assert result.status == GoalStatus.STATUS_CANCELED
    assert result.result.message.startswith('cancelled')
    stopped = fake.commanded_endpoint()
    assert 0.005 < np.linalg.norm(stopped - here) < np.linalg.norm(start - here) - 0.005
    assert fake.slave_mode == 0 and not fake.arm_taken and fake.error_code == 0


@pytest.mark.parametrize('from_topic', [False, True])
def test_topic_trajectories_run_only_when_enabled_and_fresh(from_topic):
    with bridge_cell(from_topic) as (fake, node):
        topic_trajectories(fake, node, from_topic)


def topic_trajectories(fake, node, from_topic):
    publisher = node.create_publisher(PlannedTrajectory, '/planner/trajectory', LATCHED_QOS)
    endpoints = []
    node.create_subscription(EndpointState, '/robot/endpoint', endpoints.append, RELIABLE_QOS)
    assert spin_until(node, lambda: endpoints, 30), 'bridge did not come up'
    start = fake.commanded_endpoint()
    traj = rest_to_rest(start, start + OFFSET, 0.5)
    publisher.publish(trajectory_msg(traj, rclpy.time.Time(seconds=1).to_msg()))  # stale
    spin_until(node, lambda: False, 1.0)
    assert fake.moves == 0
    publisher.publish(trajectory_msg(traj, node.get_clock().now().to_msg()))
    if not from_topic:  # the default: a plan on the topic never moves the robot
        spin_until(node, lambda: False, 1.0)
        assert fake.moves == 0
        return
    assert spin_until(node, lambda: fake.moves >= 60 and not fake.arm_taken, 10)
    np.testing.assert_allclose(fake.commanded_endpoint(), start + OFFSET, atol=1e-12)
