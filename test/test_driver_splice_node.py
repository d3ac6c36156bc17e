"""A splice over DDS, the bridge node in its own process and fake_rc8 in this one.

The denso_bridge node takes a new tail for its running execute_trajectory goal (service
splice_trajectory), and fake_rc8 sees one continuous, valid stream: the plan up to the splice
cycle, then the tail, no gap, no error.
"""

import os

import numpy as np
from action_msgs.msg import GoalStatus
from obb_fabric_msgs.action import ExecuteTrajectory
from obb_fabric_msgs.srv import SpliceTrajectory
from rclpy.action import ActionClient
from test_driver_node import bridge_cell, spin_until, trajectory_msg

from obb_fabric.cell_geometry import GOAL, START
from obb_fabric.trajectory import TransportTrajectory
from obb_fabric_driver.trajectory_check import MotionLimits, make_trajectory
from obb_fabric_planner.monitor import BlendTail

#: This file's DDS domain, set when its test runs (test_driver_node, whose cell it uses, sets
#: its own on import).
DOMAIN = '151'

CYCLE = 0.008
LIMITS = MotionLimits()


def _samples(motion, begin=0.0):
    times = np.append(np.arange(begin, motion.duration, CYCLE), motion.duration)
    return make_trajectory(times - begin, *motion.sample(times))


def test_a_tail_spliced_over_dds_reaches_the_fake_rc8_as_one_continuous_stream():
    os.environ['ROS_DOMAIN_ID'] = DOMAIN
    plan = TransportTrajectory(START, [0.05, START[1], -0.96], GOAL)
    with bridge_cell() as (fake, node):
        np.testing.assert_allclose(fake.commanded_endpoint(), START, atol=1e-9)
        client = ActionClient(node, ExecuteTrajectory, 'execute_trajectory')
        splice = node.create_client(SpliceTrajectory, 'splice_trajectory')
        assert client.wait_for_server(timeout_sec=30) and splice.wait_for_service(timeout_sec=30)
        refused = splice.call_async(SpliceTrajectory.Request(splice_time=0.5, stop=True))
        assert spin_until(node, refused.done, 10)
        assert not refused.result().accepted and 'nothing' in refused.result().message
        stamp = node.get_clock().now().to_msg()
        sent = client.send_goal_async(ExecuteTrajectory.Goal(
            trajectory=trajectory_msg(_samples(plan), stamp)))
        assert spin_until(node, sent.done, 10) and sent.result().accepted
        assert spin_until(node, lambda: fake.moves >= 25, 10)
        splice_time = fake.moves * CYCLE + 0.25       # well in the stream's future
        higher = TransportTrajectory(START, [0.05, START[1], -0.90], GOAL)
        tail = BlendTail(plan, higher, splice_time, 0.25, 0.06)
        answer = splice.call_async(SpliceTrajectory.Request(
            splice_time=splice_time, tail=trajectory_msg(_samples(tail, splice_time), stamp)))
        assert spin_until(node, answer.done, 10)
        assert answer.result().accepted, answer.result().message
        result = sent.result().get_result_async()
        assert spin_until(node, result.done, 30)
        assert result.result().status == GoalStatus.STATUS_SUCCEEDED, \
            result.result().result.message
    _, poses = fake.pose_log()
    poses_m = poses[:, :3] / 1000
    times = np.arange(len(poses_m) - 3) * CYCLE
    at = answer.result().splice_time
    expected = np.where((times < at)[:, None], plan.sample(times)[0], tail.sample(times)[0])
    np.testing.assert_allclose(poses_m[:-3], expected, atol=2e-6)
    assert poses_m[:, 2].max() > plan.control[2] + 0.05
    velocity = np.diff(poses_m, axis=0) / CYCLE
    assert np.linalg.norm(velocity, axis=1).max() <= LIMITS.max_speed
    assert np.linalg.norm(np.diff(velocity, axis=0), axis=1).max() / CYCLE <= LIMITS.max_accel
    np.testing.assert_allclose(poses_m[-1], GOAL, atol=1e-9)
    assert fake.error_code == 0 and fake.slave_mode == 0
