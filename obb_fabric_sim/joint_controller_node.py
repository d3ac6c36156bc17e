"""Node `joint_trajectory_controller`: the twin's ros2_control-like arm, FollowJointTrajectory.

Serves control_msgs/FollowJointTrajectory on `action_name` (as ros2_control's
joint_trajectory_controller does for DENSO's ROS 2 driver) and publishes the arm's
sensor_msgs/JointState on `joint_states` at `rate` (the joint_state_broadcaster's part). A goal
is played in time (obb_fabric_sim.joint_trajectory: cubic between the points) from when it is
accepted. A cancel brings the arm to rest (decelerating at `deceleration`) and holds it; the
goal then ends cancelled with the stop in `error_string`. A goal for other joints, or one whose
first point is more than `start_tolerance` from where the arm is, is rejected, with
INVALID_JOINTS or INVALID_GOAL. One goal at a time: a new goal while one runs is rejected.
"""

import threading
import time

import numpy as np
from control_msgs.action import FollowJointTrajectory
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState

from obb_fabric.qos import RELIABLE_QOS
from obb_fabric.ros_node import declare_parameters, run
from obb_fabric.topics import FOLLOW_JOINT_TRAJECTORY_ACTION
from obb_fabric_driver.vs087_kinematics import JOINT_NAMES
from obb_fabric_sim.joint_trajectory import JointTrajectoryPlayer

RESULT = FollowJointTrajectory.Result


def _seconds(duration) -> float:
    return duration.sec + 1e-9 * duration.nanosec


class JointControllerNode(Node):
    """A FollowJointTrajectory server that plays the trajectory and publishes joint states."""

    def __init__(self):
        super().__init__('joint_trajectory_controller')
        self.params = declare_parameters(self, {
            'action_name': (FOLLOW_JOINT_TRAJECTORY_ACTION,
                            'the control_msgs/FollowJointTrajectory action served'),
            'joint_names': (list(JOINT_NAMES), "the arm's joints, in this order"),
            'joint_states_topic': ('joint_states', 'sensor_msgs/JointState published'),
            'initial_positions': ([0.0] * len(JOINT_NAMES), 'joint positions at start [rad]'),
            'rate': (100.0, 'joint state rate, and the step a goal is played with [Hz]'),
            'deceleration': (4.0, 'joint deceleration of a stop after a cancel [rad/s^2]'),
            'start_tolerance': (0.05, "largest distance of a goal's first point from the "
                                      'current joint positions, per joint [rad]'),
        })
        p = self.params
        if len(p.initial_positions) != len(p.joint_names):
            raise SystemExit('joint_trajectory_controller: initial_positions needs one value '
                             f'per joint of {list(p.joint_names)}')
        self._lock = threading.Lock()
        self._player = JointTrajectoryPlayer([0.0], [list(p.initial_positions)])
        self._started = time.monotonic()
        self._busy = False
        group = ReentrantCallbackGroup()
        self.joint_pub = self.create_publisher(JointState, p.joint_states_topic, RELIABLE_QOS)
        self.create_timer(1.0 / p.rate, self._publish_state, callback_group=group)
        self.server = ActionServer(self, FollowJointTrajectory, p.action_name,
                                   execute_callback=self._execute, goal_callback=self._on_goal,
                                   cancel_callback=lambda _: CancelResponse.ACCEPT,
                                   callback_group=group)

    def state(self):
        """Return the arm's (positions (J,) [rad], velocities (J,) [rad/s]) now."""
        with self._lock:
            return self._player.state(time.monotonic() - self._started)

    def _publish_state(self) -> None:
        positions, velocities = self.state()
        msg = JointState(name=list(self.params.joint_names), position=positions.tolist(),
                         velocity=velocities.tolist())
        msg.header.stamp = self.get_clock().now().to_msg()
        self.joint_pub.publish(msg)

    def _on_goal(self, goal) -> GoalResponse:
        with self._lock:
            if self._busy:
                self.get_logger().error('goal rejected: a trajectory is running')
                return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _player_for(self, trajectory):
        """Return (player, None) for a goal's JointTrajectory, or (None, Result) rejecting it."""
        names = list(self.params.joint_names)
        if sorted(trajectory.joint_names) != sorted(names) or not trajectory.points:
            return None, RESULT(error_code=RESULT.INVALID_JOINTS,
                                error_string=f'expected points for the joints {names}, got '
                                             f'{list(trajectory.joint_names)}')
        order = [list(trajectory.joint_names).index(name) for name in names]
        try:
            positions = np.array([[p.positions[i] for i in order] for p in trajectory.points])
            velocities = np.array([[p.velocities[i] for i in order] if p.velocities else
                                   [0.0] * len(names) for p in trajectory.points])
            player = JointTrajectoryPlayer([_seconds(p.time_from_start)
                                            for p in trajectory.points], positions, velocities,
                                           self.params.deceleration)
        except (IndexError, ValueError) as error:
            return None, RESULT(error_code=RESULT.INVALID_GOAL, error_string=str(error))
        offset = np.abs(positions[0] - self.state()[0]).max()
        if offset > self.params.start_tolerance:
            return None, RESULT(error_code=RESULT.INVALID_GOAL,
                                error_string=f'the first point is {offset:.3f} rad from the '
                                             'current joint positions')
        return player, None

    def _execute(self, goal_handle):
        player, rejection = self._player_for(goal_handle.request.trajectory)
        if rejection is not None:
            self.get_logger().error(f'trajectory rejected: {rejection.error_string}')
            goal_handle.abort()
            return rejection
        with self._lock:
            self._player, self._started, self._busy = player, time.monotonic(), True
        cancelled_at = None
        try:
            while True:
                t = time.monotonic() - self._started
                if cancelled_at is None and goal_handle.is_cancel_requested:
                    with self._lock:
                        rest = player.stop(t)
                    cancelled_at = t
                    self.get_logger().info(f'cancel at {t:.2f} s of {player.times[-1]:.2f} s: '
                                           f'stopping in {rest - t:.2f} s')
                if player.at_rest(t):
                    break
                time.sleep(1.0 / self.params.rate)
        finally:
            with self._lock:
                self._busy = False
        if cancelled_at is not None:
            goal_handle.canceled()
            return RESULT(error_code=RESULT.SUCCESSFUL,
                          error_string=f'cancelled at {cancelled_at:.2f} s; stopped and holding')
        goal_handle.succeed()
        return RESULT(error_code=RESULT.SUCCESSFUL)


def main(args=None) -> int:
    """Run the joint_trajectory_controller node."""
    return run(JointControllerNode, args, multithreaded=True)   # goals beside the state timer


if __name__ == '__main__':
    main()
