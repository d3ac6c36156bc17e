"""Node `denso_bridge`: streams planned endpoint trajectories to a DENSO RC8 over b-CAP.

- action `execute_trajectory` (obb_fabric_msgs/action/ExecuteTrajectory): validate, stream in
  synchronous slave mode (8 ms), feedback every `feedback_every` cycles, cancel = a controlled
  stop along the path; result with the controller's error text after a fault;
- topic `/planner/trajectory` (PlannedTrajectory, transient local): executed like a goal only
  when `execute_from_topic` (off by default: the planner publishes every plan there, also the
  ones planned without `execute`), and only when stamped after the bridge started (a latched
  plan from before a restart must never move the robot);
- `robot/endpoint` (EndpointState): from every slvMove reply while streaming, and by polling
  @CURRENT_POSITION every `poll_period` while idle; the same pose on `tf` as base_link ->
  tool0 (with the reported orientation);
- `/robot/status` (diagnostic_msgs/DiagnosticArray): state, last result, controller error.
It talks to the one `controller` address configured and to nothing else. After a fault it
stops, leaves slave mode, gives the arm back, reports GetCurErrorInfo and sends nothing more,
not even position polls, until the next goal. The algorithms live in `streaming` and
`trajectory_check`; this module only wires them to ROS.
"""

import threading

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from obb_fabric_msgs.action import ExecuteTrajectory
from obb_fabric_msgs.msg import EndpointState, PlannedTrajectory
from obb_fabric_msgs.srv import SpliceTrajectory
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.time import Time

from obb_fabric.cell_geometry import TOOL_FRAME
from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS
from obb_fabric.ros_node import declare_dataclass, run
from obb_fabric.tf_io import TfBroadcaster
from obb_fabric_driver import bcap_protocol as bp
from obb_fabric_driver.bridge_params import BridgeParams
from obb_fabric_driver.p_pose import position_m
from obb_fabric_driver.splice import StreamSplicer
from obb_fabric_driver.streaming import DensoSession, StreamResult, run_trajectory
from obb_fabric_driver.trajectory_check import TrajectoryRejected, checked_trajectory
from obb_fabric_driver.vs087_kinematics import pose_from_p


class DensoBridgeNode(Node):
    """Wires the b-CAP streaming driver to its action, topics and diagnostics."""

    def __init__(self):
        super().__init__('denso_bridge')
        # A value out of its range or a malformed address stops the node here, saying which.
        p = self.params = declare_dataclass(self, BridgeParams)
        self.session_config = p.session_config()
        self.limits = p.motion_limits()
        self._motion = threading.Lock()  # one trajectory at a time
        self._link = threading.Lock()  # the idle session
        self._session = None
        self._state = 'idle'
        self._fault = ''
        self._last = None
        self._previous_endpoint = None
        self._started = self.get_clock().now()
        self._stopping = threading.Event()
        self.endpoint_pub = self.create_publisher(EndpointState, p.endpoint_topic, RELIABLE_QOS)
        self.tf = TfBroadcaster(self)   # frame_id -> tool0, the reported flange pose
        self.status_pub = self.create_publisher(DiagnosticArray, p.status_topic, RELIABLE_QOS)
        motion = ReentrantCallbackGroup()
        self.create_subscription(PlannedTrajectory, p.trajectory_topic, self._on_trajectory,
                                 LATCHED_QOS, callback_group=motion)
        self._action = ActionServer(
            self, ExecuteTrajectory, p.action_name, execute_callback=self._execute_goal,
            goal_callback=self._on_goal, cancel_callback=lambda _: CancelResponse.ACCEPT,
            callback_group=motion)
        # Splices come while the goal's callback streams: their own group, its own thread.
        self.splicer = StreamSplicer(self.limits, p.cycle_period, p.settle_cycles,
                                     p.splice_lead_cycles)
        self.create_service(SpliceTrajectory, p.splice_service, self._on_splice,
                            callback_group=MutuallyExclusiveCallbackGroup())
        idle = MutuallyExclusiveCallbackGroup()
        self.create_timer(p.poll_period, self._poll, callback_group=idle)
        self.create_timer(p.status_period, self._publish_status, callback_group=idle)
        self.get_logger().info(f'denso_bridge for {p.controller}'
                               + (' (dry run)' if p.dry_run else ''))

    # --- commands ----------------------------------------------------------------------------
    def _on_goal(self, _goal) -> GoalResponse:
        return GoalResponse.REJECT if self._motion.locked() else GoalResponse.ACCEPT

    def _execute_goal(self, goal_handle):
        feedback = ExecuteTrajectory.Feedback()
        every = max(1, self.params.feedback_every)
        cycle = self.params.cycle_period

        sent = 0  # counts braking poses too (their index restarts)

        def on_cycle(_k, commanded, _reported, _stamp):
            nonlocal sent
            sent += 1
            if sent % every == 1 or every == 1:
                feedback.time_from_start = (sent - 1) * cycle
                feedback.poses_sent = sent
                feedback.commanded.x, feedback.commanded.y, feedback.commanded.z = map(
                    float, commanded)
                goal_handle.publish_feedback(feedback)

        request = goal_handle.request
        result = self._execute(request.trajectory, request.dry_run,
                               lambda: goal_handle.is_cancel_requested, on_cycle)
        if goal_handle.is_cancel_requested and result.reason.startswith('cancelled'):
            goal_handle.canceled()
        elif result.success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        return ExecuteTrajectory.Result(success=result.success, message=result.reason,
                                        controller_error=result.controller_error,
                                        poses_sent=result.poses_sent)

    def _on_splice(self, request, response):
        """Hand a new tail or a stop to the running stream (splice.StreamSplicer)."""
        timeout = self.params.splice_timeout
        if request.stop:
            answer = self.splicer.request_stop(request.splice_time, request.stop_deceleration,
                                               timeout)
        else:
            try:
                tail = checked_trajectory(request.tail)
            except TrajectoryRejected as exc:
                answer = None
                response.accepted, response.message = False, f'splice rejected: {exc}'
            else:
                answer = self.splicer.request_tail(request.splice_time, tail, timeout)
        if answer is not None:
            response.accepted, response.message = answer.accepted, answer.message
            response.splice_time, response.duration = answer.splice_time, answer.duration
        text = (f'splice at {request.splice_time:.3f} s ({"stop" if request.stop else "tail"})'
                f': {response.message}')
        if response.accepted:  # rclpy wants one severity per call site
            self.get_logger().info(text)
        else:
            self.get_logger().warn(text)
        return response

    def _on_trajectory(self, msg: PlannedTrajectory) -> None:
        if not self.params.execute_from_topic:
            return
        if Time.from_msg(msg.header.stamp) < self._started:
            self.get_logger().warn('ignoring a trajectory stamped before the bridge started')
            return
        if self._motion.locked():
            self.get_logger().error('trajectory on the topic ignored: already streaming')
            return
        threading.Thread(target=self._execute, args=(msg, False), daemon=True).start()

    def _execute(self, msg, dry_run: bool, should_cancel=None, on_cycle=None) -> StreamResult:
        """Validate and stream one trajectory; returns what happened (also in /robot/status)."""
        if not self._motion.acquire(blocking=False):
            return StreamResult(False, 'rejected: another trajectory is streaming')
        try:
            self._fault = ''  # a new command: the operator has seen the last fault
            dry_run = dry_run or self.params.dry_run
            result = self._stream(msg, dry_run, should_cancel, on_cycle)
            self._last = result
            self._state = 'idle'
            if result.faulted:
                self._fault = result.reason
                self._state = 'fault'
                self._close_session()
            text = result.reason + (f'; controller: {result.controller_error}'
                                    if result.controller_error else '')
            if result.success:  # rclpy wants one severity per call site
                self.get_logger().info(text)
            else:
                self.get_logger().error(text)
            self._publish_status()
            return result
        finally:
            self._motion.release()

    def _stream(self, msg, dry_run, should_cancel, on_cycle) -> StreamResult:
        if msg.header.frame_id not in ('', self.params.frame_id):
            return StreamResult(False, f'rejected: frame {msg.header.frame_id!r}, '
                                f'not {self.params.frame_id!r}')
        try:
            traj = checked_trajectory(msg)
        except TrajectoryRejected as exc:
            return StreamResult(False, f'rejected before any motion: {exc}')
        with self._link:
            try:
                session = self._open_session()
            except (bp.BcapError, bp.ProtocolError) as exc:
                return StreamResult(False, f'cannot reach the controller: {exc}')
            self._state = 'dry run' if dry_run else 'streaming'
            self._previous_endpoint = None

            broken = []

            def cycle(k, commanded, reported, stamp):
                try:
                    self._publish_endpoint(reported, stamp)
                    if on_cycle is not None:
                        on_cycle(k, commanded, reported, stamp)
                except Exception as exc:  # e.g. ROS shut down: brake, do not drop the stream
                    broken.append(exc)

            def cancel():
                return (self._stopping.is_set() or bool(broken)
                        or (should_cancel is not None and should_cancel()))
            try:
                return run_trajectory(session, traj, self.limits, dry_run=dry_run,
                                      should_cancel=cancel, on_cycle=cycle,
                                      splicer=self.splicer)
            finally:
                self._previous_endpoint = None  # controller stamps: another time base

    # --- the idle link -----------------------------------------------------------------------
    def _open_session(self) -> DensoSession:
        if self._session is None or not self._session.alive:
            self._close_session()
            self._session = DensoSession(self.session_config).open()
        return self._session

    def _close_session(self) -> None:
        if self._session is not None:
            self._session.close()
            self._session = None

    def _poll(self) -> None:
        if self._fault or self._motion.locked() or not self._link.acquire(blocking=False):
            return
        try:
            pose = self._open_session().current_pose()
            self._publish_endpoint(pose, None)
            if self._state == 'disconnected':
                self._state = 'idle'
        except (bp.BcapError, bp.ProtocolError) as exc:
            if self._state != 'disconnected':
                self.get_logger().warn(f'controller {self.params.controller} unreachable: {exc}')
            self._state = 'disconnected'
            self._close_session()
        finally:
            self._link.release()

    # --- outputs -----------------------------------------------------------------------------
    def _publish_endpoint(self, pose, stamp_s) -> None:
        """Publish a controller-reported P pose; velocity from the previous one [m/s]."""
        now = self.get_clock().now()
        t = stamp_s if stamp_s is not None else now.nanoseconds * 1e-9
        position = position_m(pose)
        msg = EndpointState()
        msg.header.stamp = now.to_msg()
        msg.header.frame_id = self.params.frame_id
        msg.position.x, msg.position.y, msg.position.z = map(float, position)
        previous = self._previous_endpoint
        if previous is not None and t > previous[0]:
            velocity = (position - previous[1]) / (t - previous[0])
            msg.velocity.x, msg.velocity.y, msg.velocity.z = map(float, velocity)
        self._previous_endpoint = (t, position)
        self.endpoint_pub.publish(msg)
        self.tf.send(self.params.frame_id, TOOL_FRAME, pose_from_p(pose), msg.header.stamp)

    def _publish_status(self) -> None:
        level = {'fault': DiagnosticStatus.ERROR, 'disconnected': DiagnosticStatus.WARN}.get(
            self._state, DiagnosticStatus.OK)
        last = self._last
        values = {'state': self._state, 'controller': self.params.controller,
                  'dry_run': str(self.params.dry_run)}
        if last is not None:
            values.update(last_result=last.reason, controller_error=last.controller_error,
                          poses_sent=str(last.poses_sent))
            periods = last.periods()
            if periods.size:
                values['cycle_p99_ms'] = f'{np.percentile(periods, 99) * 1e3:.3f}'
        status = DiagnosticStatus(
            level=level, name='denso_bridge: controller', hardware_id=self.params.controller,
            message=self._fault or self._state,
            values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.status_pub.publish(array)

    def destroy_node(self) -> None:
        """Stop a running stream along its path, release the controller, go away."""
        self._stopping.set()
        with self._link:
            self._close_session()
        super().destroy_node()


def main(args=None) -> int:
    """Run the node (console script `denso_bridge`)."""
    return run(DensoBridgeNode, args, multithreaded=True)


if __name__ == '__main__':
    main()
