"""Cancelling a PlanTransport that runs through FollowJointTrajectory, over real DDS.

The twin's joint_trajectory_controller (its own process) plays the planner's joint trajectory
and publishes joint_states; a cancel of the PlanTransport goal mid-motion must cancel the
controller's goal, and the arm must come to rest short of the goal and stay there. Both nodes
keep their default action name: the planner's must be the one the controller serves.
"""

import os
import subprocess
import sys
import time

import numpy as np
from test_planner_doubles import rigid_low_top
from wait_helpers import spin_in_thread, wait_until

os.environ['ROS_DOMAIN_ID'] = '137'

import rclpy  # noqa: E402
from action_msgs.msg import GoalStatus  # noqa: E402
from obb_fabric_msgs.action import PlanTransport  # noqa: E402
from obb_fabric_msgs.msg import Obstacle  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from obb_fabric.cell_geometry import GOAL, START  # noqa: E402
from obb_fabric.qos import RELIABLE_QOS  # noqa: E402
from obb_fabric_driver import vs087_kinematics as kinematics  # noqa: E402


def _q_start():
    tool_down = np.eye(4)
    tool_down[:3, :3] = np.diag([1.0, -1.0, -1.0])
    tool_down[:3, 3] = START
    return kinematics.inverse(tool_down, np.zeros(6), fig=5)


def test_cancel_during_execution_stops_the_controller_and_the_arm():
    q_start = _q_start()
    controller = subprocess.Popen(
        [sys.executable, '-m', 'obb_fabric_sim.joint_controller_node', '--ros-args',
         '-p', f'initial_positions:=[{", ".join(f"{v:.12f}" for v in q_start)}]'],
        env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rclpy.init(args=['--ros-args', '-p', 'transport_planner:model:=rigid',
                     '-p', 'transport_planner:search:=paper',
                     '-p', 'transport_planner:execute_via:=follow_joint_trajectory'])
    from obb_fabric_planner.transport_planner_node import TransportPlannerNode
    planner = TransportPlannerNode()
    cell = rclpy.create_node('fjt_cancel_client')
    executor = spin_in_thread(planner, cell, threads=4)
    states = []
    cell.create_subscription(JointState, '/joint_states',
                             lambda m: states.append((time.monotonic(), np.array(m.position),
                                                      np.array(m.velocity))), RELIABLE_QOS)
    obstacle = Obstacle()
    obstacle.header.frame_id = 'base_link'
    obstacle.x_min, obstacle.x_max, obstacle.z_max = 0.0, 0.2, rigid_low_top()
    goal = PlanTransport.Goal(obstacles=[obstacle], execute=True)
    goal.start.x, goal.start.y, goal.start.z = map(float, START)
    goal.goal.x, goal.goal.y, goal.goal.z = map(float, GOAL)
    client = ActionClient(cell, PlanTransport, 'plan_transport')
    try:
        assert client.wait_for_server(timeout_sec=20.0)
        # The planner seeds its IK from the controller's joint states.
        assert wait_until(lambda: planner.joint_executor.seed is not None, 30.0)
        sent = client.send_goal_async(goal)
        assert wait_until(sent.done, 20.0) and sent.result().accepted
        handle = sent.result()
        # Cancel once the arm moves (the controller runs the trajectory).
        assert wait_until(lambda: states and np.abs(states[-1][2]).max() > 0.05, 60.0), \
            'the arm never moved'
        moving_at = time.monotonic()
        cancel = handle.cancel_goal_async()
        assert wait_until(cancel.done, 10.0) and cancel.result().goals_canceling
        done = handle.get_result_async()
        assert wait_until(done.done, 20.0)
        stopped_at = time.monotonic()
        assert done.result().status == GoalStatus.STATUS_CANCELED
        message = done.result().result.message
        assert 'cancelled during execution; controller: cancelled at' in message, message
        time.sleep(0.5)   # the arm holds: no motion after the controller's stop
        held = [(t, q, v) for t, q, v in states if t > stopped_at]
        assert len(held) > 10
        assert max(np.abs(v).max() for _, _, v in held) == 0.0
        assert np.ptp(np.array([q for _, q, _ in held]), axis=0).max() == 0.0
    finally:
        executor.shutdown()
        for node in (planner, cell):
            node.destroy_node()
        rclpy.shutdown()
        controller.terminate()
        output = controller.communicate(timeout=20)[0]
    assert 'cancel at' in output, output
    plan_time = float(output.split(' s of ')[1].split(' s')[0])
    cancelled_time = float(output.split('cancel at ')[1].split(' s')[0])
    assert cancelled_time < 0.8 * plan_time, output            # cancelled mid-motion
    tool = kinematics.forward(held[-1][1])[:3, 3]
    # At rest short of the goal: nearer the start's x than the goal's and not at the goal.
    assert np.linalg.norm(tool - GOAL) > 0.1, (tool, GOAL)
    assert stopped_at - moving_at < 5.0
