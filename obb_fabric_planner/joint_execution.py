"""Execute a plan through control_msgs/FollowJointTrajectory (the ros2_control route).

The planner's alternative to the DENSO bridge: the plan, turned into a JointTrajectory of the
VS-087's joints by its inverse kinematics (standard_msgs.joint_trajectory), goes to a
FollowJointTrajectory action server, such as ros2_control's joint_trajectory_controller that
DENSO's ROS 2 driver (denso_robot_ros2) runs. The IK seed is the robot's latest
sensor_msgs/JointState on `joint_states`, else the zero pose (first solution in figure 5).
Cancelling the PlanTransport goal while the controller runs the trajectory cancels the
controller's goal (`follow_result`, shared with the DENSO bridge's route): the controller
brings the arm to rest, and its result is awaited before the planner reports the cancel.
"""

import threading
import time

import numpy as np
from control_msgs.action import FollowJointTrajectory
from rclpy.action import ActionClient
from sensor_msgs.msg import JointState

from obb_fabric.qos import RELIABLE_QOS
from obb_fabric_driver.vs087_kinematics import KinematicsError
from obb_fabric_planner.standard_msgs import joint_trajectory


def wait_future(future, timeout: float):
    """Wait for an rclpy future completed by another executor thread; None on timeout [s]."""
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    return future.result() if done.wait(timeout) else None


def follow_result(goal, timeout: float, cancelled, stop_timeout: float = 10.0):
    """Wait for the result of an accepted action `goal`; cancel it once `cancelled()` is true.

    Returns (response or None on timeout [s], whether it was cancelled). A cancelled goal's
    result is awaited `stop_timeout` s more: the server reports it once the robot is at rest.
    """
    future = goal.get_result_async()
    end = time.monotonic() + timeout
    while not future.done() and time.monotonic() < end:
        if cancelled():
            wait_future(goal.cancel_goal_async(), 5.0)
            return wait_future(future, stop_timeout), True
        time.sleep(0.02)
    return (future.result() if future.done() else None), False


class JointTrajectoryExecutor:
    """A FollowJointTrajectory client of `node` for the arm's `joint_names`."""

    def __init__(self, node, action_name: str, joint_names, joint_states_topic: str,
                 callback_group=None):
        self.node, self.action_name = node, action_name
        self.joint_names = list(joint_names)
        self.client = ActionClient(node, FollowJointTrajectory, action_name,
                                   callback_group=callback_group)
        self.seed = None
        node.create_subscription(JointState, joint_states_topic, self._on_joint_state,
                                 RELIABLE_QOS, callback_group=callback_group)

    def _on_joint_state(self, msg) -> None:
        index = {name: i for i, name in enumerate(msg.name)}
        if all(name in index for name in self.joint_names) and \
                len(msg.position) == len(msg.name):
            self.seed = np.array([msg.position[index[name]] for name in self.joint_names])

    def execute(self, plan, timeout: float, cancelled=lambda: False) -> tuple:
        """Send `plan` (PlannedTrajectory) as a joint trajectory; return (ok, message).

        `cancelled()` is polled while the controller runs it: once true, the controller's goal
        is cancelled (the arm brought to rest) and (False, 'cancelled during execution; ...').
        """
        try:
            trajectory = joint_trajectory(plan, self.seed, self.joint_names)
        except KinematicsError as error:
            return False, f'no joint trajectory: {error}'
        if not self.client.wait_for_server(timeout_sec=5.0):
            return False, f'controller action {self.action_name} not available'
        trajectory.header.stamp.sec = trajectory.header.stamp.nanosec = 0   # start now
        goal = FollowJointTrajectory.Goal(trajectory=trajectory)
        accepted = wait_future(self.client.send_goal_async(goal), 5.0)
        if accepted is None or not accepted.accepted:
            return False, 'the controller rejected the joint trajectory'
        response, was_cancelled = follow_result(accepted, timeout, cancelled)
        if was_cancelled:
            said = f'; controller: {response.result.error_string}' if response else \
                '; the controller did not confirm the stop'
            return False, f'cancelled during execution{said}'
        if response is None:
            return False, f'the controller did not finish within {timeout} s'
        outcome = response.result
        ok = outcome.error_code == FollowJointTrajectory.Result.SUCCESSFUL
        detail = f' ({outcome.error_string})' if outcome.error_string else ''
        return ok, f'controller: error code {outcome.error_code}{detail}'
