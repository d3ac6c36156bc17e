"""Node `transport_planner`: the action `plan_transport` and the plan's topics (paper IV-B).

- action `plan_transport` (obb_fabric_msgs/action/PlanTransport): plans from the goal's start to
  its goal (both all zero: the paper's p_s and p_g) over the grid of control points (start and
  goal at different y or z: the 3D variant over a box, obstacles as 3D boxes); feedback
  per predictor call; the result holds the plan, or with success = false the closest candidate;
  with `execute`, a plan is then sent to the driver's `execute_trajectory` action;
- publishes a plan (and only a plan: nothing when no candidate is safe) on
  `planner/trajectory` (PlannedTrajectory), `planner/multi_dof_trajectory`
  (trajectory_msgs/MultiDOFJointTrajectory of tool0) and `planner/path` (nav_msgs/Path, each
  pose stamped with its time), latched, and every planning run on `planner/markers`
  (MarkerArray), latched;
- a goal's start and goal are in its `frame_id` (TF moves them into base_link);
- with `execute`, the plan goes to the DENSO bridge's `execute_trajectory` or, with
  `execute_via: follow_joint_trajectory`, as a VS-087 joint trajectory to a
  control_msgs/FollowJointTrajectory server (joint_execution);
- obstacles: the goal's, else the latest `/obstacles` (ObstacleArray, latched);
- observed fabric: the last L non-partial boxes on `/fabric/obb` (shifted by start - latest
  `/robot/endpoint` position, since the plan starts from rest at the start); before any
  observation, or when the newest one's capture stamp is older than `observation_max_age`
  on the node clock, the fabric at rest. Boxes and endpoint states are read on demand, when a
  goal is planned (obb_fabric.on_demand), not through the executor at 13 and 125 Hz;
- the predictor in-process (`model`), or over the `predict_fabric_motion` service
  (`predictor_mode: service`).

Goals (obb_fabric.guard, obb_fabric_driver.trajectory_check):
- every goal is answered at once: rejected, with a log line saying why, when a number is not
  finite, an obstacle is malformed (NaN, x_min > x_max) or `max_queued_goals` wait already;
  else accepted and queued, and planned one after the other (the executor's threads stay free
  to answer goals and cancels while one plans);
- a goal can be cancelled while queued, while planning (between predictor calls) and while
  the bridge executes it (the bridge's goal is cancelled, the robot brakes);
- start, goal and every sample of a plan (resampled at the bridge's cycle) are checked
  against the bridge's own limits (config/denso_bridge.yaml: workspace, speed,
  acceleration) before anything is published; a plan outside them is refused, not published;
- a malformed /obstacles array is rejected on arrival (logged) and the last good one kept.
"""

import threading
from collections import deque
from dataclasses import replace

import numpy as np
from nav_msgs.msg import Path
from obb_fabric_msgs.action import ExecuteTrajectory, PlanTransport
from obb_fabric_msgs.msg import EndpointState, FabricObb, ObstacleArray, PlannedTrajectory
from obb_fabric_msgs.srv import PredictFabricMotion
from rclpy.action import ActionClient, ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from obb_fabric.cell_geometry import BASE_FRAME
from obb_fabric.guard import (
    BadMessage,
    InputLog,
    check_box,
    finite,
    finite_obb,
    finite_vector,
    guarded,
    stamp_of,
)
from obb_fabric.obb import obb_from_msg
from obb_fabric.on_demand import on_demand_subscription, take_pending
from obb_fabric.parameters import from_values
from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS
from obb_fabric.ros_node import config_parameters, declare_dataclass, run
from obb_fabric.tf_buffer import TransformError
from obb_fabric.tf_io import TfListener
from obb_fabric_driver.bridge_params import BridgeParams
from obb_fabric_driver.trajectory_check import (
    TrajectoryRejected,
    check_stream,
    checked_trajectory,
    resample,
)
from obb_fabric_planner.joint_execution import (
    JointTrajectoryExecutor,
    follow_result,
    wait_future,
)
from obb_fabric_planner.plan_msgs import markers_msg, obstacles_from_msgs, path_msg
from obb_fabric_planner.request import Observed, is_planar, plan_request
from obb_fabric_planner.risk import resolve_margin
from obb_fabric_planner.service_predictor import ServicePredictor
from obb_fabric_planner.standard_msgs import multi_dof_trajectory
from obb_fabric_planner.trajectory_msg import trajectory_to_msg
from obb_fabric_planner.transport_planner_params import TransportPlannerParams
from obb_fabric_predictor.registry import load_for_node

#: The action's services: rclpy's default (reliable, depth 10) drops requests and answers of a
#: burst beyond 10 that arrive before the executor takes them; 50 at once must all get one.
GOAL_SERVICE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)


#: Boxes a planning run can take [messages]: more than `observation_max_age`'s 2 s at 13 Hz,
#: so that partial boxes among them (skipped) still leave the last L whole ones.
BOX_HISTORY = 32


class _Cancelled(Exception):
    """The goal was cancelled while planning."""


def bridge_limits():
    """Return the driver bridge's MotionLimits and cycle [s] as config/denso_bridge.yaml sets them.

    The planner checks its plans against exactly what the bridge would accept (its start
    tolerance aside: a plan starts exactly at the goal's start).
    """
    bridge = from_values(BridgeParams, config_parameters().get('denso_bridge', {}))
    return replace(bridge.motion_limits(), start_tolerance=1e-6), bridge.cycle_period


def check_obstacle_msg(o, name: str) -> None:
    """Raise BadMessage for an obb_fabric_msgs/Obstacle with non-finite or inverted bounds."""
    for field in ('x_min', 'x_max', 'z_max'):
        finite(getattr(o, field), f'{name}.{field}')
    if o.x_min > o.x_max:
        raise BadMessage(f'{name}: x_min {o.x_min} > x_max {o.x_max}')
    lower = finite_vector(o.min_corner, f'{name}.min_corner')
    upper = finite_vector(o.max_corner, f'{name}.max_corner')
    if any(lower) or any(upper):
        check_box(lower, upper, name)


def _point(p) -> np.ndarray:
    return np.array([p.x, p.y, p.z], dtype=float)


class TransportPlannerNode(Node):
    """Wires request.plan_request (the planning policy) to the action, topics and a predictor.

    Parameters: transport_planner_params.TransportPlannerParams. predictor: an injected
    predictor object (tests); None loads the one the parameters name.
    """

    def __init__(self, predictor=None):
        super().__init__('transport_planner')
        self.params = declare_dataclass(self, TransportPlannerParams)
        self.group = ReentrantCallbackGroup()
        if predictor is not None:
            self.predictor, self.predictor_name = predictor, f'injected {type(predictor).__name__}'
        else:
            self.predictor = self._make_predictor()     # sets predictor_name
        self.window = max(int(self.predictor.window), 1)
        self.margin, self.margin_source = self._default_margin()
        self.boxes = deque(maxlen=self.window)
        self.endpoint = None
        self.obstacles = []
        self.input_log = InputLog(self.get_logger())
        self.limits, self.limits_cycle = bridge_limits()
        self._queue: deque = deque()     # accepted goals waiting to be planned
        self._queue_lock = threading.Lock()
        self._active = None
        self.trajectory_pub = self.create_publisher(
            PlannedTrajectory, self.params.trajectory_topic, LATCHED_QOS)
        self.path_pub = self.create_publisher(Path, self.params.path_topic, LATCHED_QOS)
        self.multi_dof_pub = self.create_publisher(MultiDOFJointTrajectory,
                                                   self.params.multi_dof_topic, LATCHED_QOS)
        self.tf = TfListener(self)
        self.joint_executor = JointTrajectoryExecutor(
            self, self.params.follow_joint_trajectory_action, list(self.params.joint_names),
            self.params.joint_states_topic, self.group) \
            if self.params.execute_via == 'follow_joint_trajectory' else None
        self.markers_pub = self.create_publisher(MarkerArray, self.params.markers_topic,
                                                 LATCHED_QOS)
        p = self.params
        self.create_subscription(ObstacleArray, p.obstacles_topic,
                                 guarded(self, p.obstacles_topic, self._on_obstacles),
                                 LATCHED_QOS, callback_group=self.group)
        # Boxes and the endpoint state are used only when a goal is planned: taken then (the
        # last BOX_HISTORY boxes, the newest state), not through the multithreaded executor
        # at 13 and 125 Hz (obb_fabric.on_demand).
        self.box_sub = on_demand_subscription(
            self, FabricObb, p.obb_topic, guarded(self, p.obb_topic, self._on_box),
            QoSProfile(depth=max(BOX_HISTORY, self.window),
                       reliability=RELIABLE_QOS.reliability, durability=RELIABLE_QOS.durability))
        self.endpoint_sub = on_demand_subscription(
            self, EndpointState, p.endpoint_topic,
            guarded(self, p.endpoint_topic, self._on_endpoint),
            QoSProfile(depth=1, reliability=RELIABLE_QOS.reliability,
                       durability=RELIABLE_QOS.durability))
        self.execute_client = ActionClient(self, ExecuteTrajectory, self.params.execute_action,
                                           callback_group=self.group)
        self.server = ActionServer(self, PlanTransport, self.params.action_name,
                                   execute_callback=self._execute, callback_group=self.group,
                                   goal_callback=self._on_goal,
                                   handle_accepted_callback=self._on_accepted,
                                   cancel_callback=lambda _: CancelResponse.ACCEPT,
                                   goal_service_qos_profile=GOAL_SERVICE_QOS,
                                   result_service_qos_profile=GOAL_SERVICE_QOS,
                                   cancel_service_qos_profile=GOAL_SERVICE_QOS)
        self.get_logger().info(f'transport planner ready (predictor {self.predictor_name}, '
                               f'L = {self.window}, d*_min = {self.margin * 1000:.1f} mm, '
                               f'{self.margin_source})')

    def _default_margin(self):
        """Return (d*_min [m], source) of goals that give none (the clearance parameter)."""
        if self.params.clearance == 'configured':
            return self.params.clearance_threshold, 'configured'
        return resolve_margin(self.predictor_name, 'calibrated',
                              self.params.clearance_threshold, self.get_logger().warning)

    def _make_predictor(self):
        if self.params.predictor_mode == 'service':
            client = self.create_client(PredictFabricMotion, self.params.service_name,
                                        callback_group=self.group)
            self.predictor_name = f'service {self.params.service_name}'
            return ServicePredictor(client, lambda: self.get_clock().now().to_msg(),
                                    self.params.service_window, self.params.service_timeout)
        p = self.params
        predictor, self.predictor_name = load_for_node(
            'transport_planner', p.model, p.device, p.precision, p.threads,
            self.get_logger().fatal)
        return predictor

    # --- inputs ------------------------------------------------------------------------------
    def _on_obstacles(self, msg: ObstacleArray) -> None:
        for i, o in enumerate(msg.obstacles):
            check_obstacle_msg(o, f'obstacles[{i}]')   # a bad array keeps the last good one
        self.obstacles = list(msg.obstacles)

    def _on_box(self, msg: FabricObb) -> None:
        if not msg.partial:
            finite_obb(msg)
            self.boxes.append((stamp_of(msg.header), obb_from_msg(msg)))

    def _now(self) -> float:
        """Return the node clock [s]: the observations' age is simulation time in bag mode."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_endpoint(self, msg: EndpointState) -> None:
        self.endpoint = np.array(finite_vector(msg.position, 'position'))

    # --- action ------------------------------------------------------------------------------
    def _on_goal(self, goal) -> GoalResponse:
        """Accept a well-formed goal if the queue has room; else reject it, with a log line."""
        try:
            for name in ('start', 'goal'):
                finite_vector(getattr(goal, name), name)
            finite(goal.clearance_threshold, 'clearance_threshold')
            for i, o in enumerate(goal.obstacles):
                check_obstacle_msg(o, f'obstacles[{i}]')
        except BadMessage as error:
            self.get_logger().error(f'goal rejected: {error}')
            return GoalResponse.REJECT
        with self._queue_lock:
            waiting = len(self._queue)
        if waiting >= self.params.max_queued_goals:
            self.get_logger().error(f'goal rejected: busy, {waiting} goals already wait '
                                    f'(max_queued_goals {self.params.max_queued_goals})')
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_accepted(self, goal_handle) -> None:
        """Plan now if idle, else queue the goal behind the others."""
        with self._queue_lock:
            if self._active is None:
                self._active = goal_handle
            else:
                self._queue.append(goal_handle)
                self.get_logger().info(f'goal queued ({len(self._queue)} waiting)')
                return
        goal_handle.execute()

    def _execute(self, goal_handle):
        cancelled = False
        try:
            if goal_handle.is_cancel_requested:
                cancelled, result = True, PlanTransport.Result(message='cancelled while queued')
            else:
                result = self._plan(goal_handle)
                cancelled = goal_handle.is_cancel_requested and 'cancelled' in result.message
        except Exception as error:  # noqa: BLE001 (abort this goal, serve the next)
            result = PlanTransport.Result(message=f'planning failed: '
                                                  f'{type(error).__name__}: {error}')
            self.get_logger().error(result.message)
        finally:
            with self._queue_lock:
                self._active = self._queue.popleft() if self._queue else None
                following = self._active
            if following is not None:
                following.execute()
        if cancelled:
            goal_handle.canceled()
        elif result.success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        return result

    def _check_plan(self, trajectory_msg, start) -> None:
        """Raise BadMessage unless the bridge would accept the plan (every resampled pose)."""
        try:
            traj = checked_trajectory(trajectory_msg)
            check_stream(resample(traj, self.limits_cycle), start, self.limits,
                         self.limits_cycle)
        except TrajectoryRejected as error:
            raise BadMessage(f"the plan breaks the bridge's limits: {error}") from None

    def _plan(self, goal_handle) -> PlanTransport.Result:
        goal, result = goal_handle.request, PlanTransport.Result()
        feedback = PlanTransport.Feedback()

        def report(stage, done=0, total=0):
            if goal_handle.is_cancel_requested:
                raise _Cancelled
            feedback.stage, feedback.candidates_evaluated = stage, done
            feedback.candidates_total = total
            goal_handle.publish_feedback(feedback)

        start, end = _point(goal.start), _point(goal.goal)
        if (start.any() or end.any()) and goal.frame_id.strip('/') not in ('', BASE_FRAME):
            try:
                pose = self.tf.lookup(BASE_FRAME, goal.frame_id)
            except TransformError as exc:
                result.message = f'refused: goal frame {goal.frame_id!r}: {exc}'
                self.get_logger().error(result.message)
                return result
            start, end = (pose[:3, :3] @ p + pose[:3, 3] for p in (start, end))
        take_pending(self.box_sub)
        take_pending(self.endpoint_sub)
        observed = Observed(list(self.boxes), self.endpoint, self._now())
        obstacles = obstacles_from_msgs(goal.obstacles or self.obstacles, is_planar(start, end))
        try:
            outcome = plan_request(
                self.predictor, self.params, start, end, obstacles, observed,
                (self.margin, self.margin_source), goal.clearance_threshold,
                (self.limits.workspace_min, self.limits.workspace_max), report)
        except _Cancelled:
            result.message = 'cancelled during planning'
            self.get_logger().info(result.message)
            return result
        result.clearance_source, result.message = outcome.clearance_source, outcome.message
        if outcome.plan is None:
            self.get_logger().error(result.message)
            return result
        plan, start, obstacles, threshold = (outcome.plan, outcome.start, list(outcome.obstacles),
                                             outcome.threshold)
        stamp = self.get_clock().now().to_msg()
        frame = self.params.frame_id
        result.trajectory = trajectory_to_msg(
            plan.trajectory, stamp, self.params.command_rate, predicted=plan.predicted,
            predicted_times=plan.prediction_times, min_distance=plan.d_min,
            clearance_threshold=threshold, frame_id=frame)
        total = len(plan.search.candidates)
        result.candidates_total, result.candidates_safe = total, int(plan.search.safe.sum())
        result.success, result.message, result.kind = plan.success, plan.message, plan.kind
        result.naive_path_length = plan.naive.path_length
        result.naive_predicted_min_distance = plan.naive_d_min
        if plan.success:
            try:
                self._check_plan(result.trajectory, start)
            except BadMessage as exc:
                result.success, result.message = False, f'refused: {exc}'
                self.get_logger().error(result.message)
                return result
        self.markers_pub.publish(markers_msg(plan, obstacles, stamp, frame))
        try:
            report('done', total, total)
        except _Cancelled:
            result.success, result.message = False, 'cancelled during planning'
            return result
        self.get_logger().info(plan.message)
        if plan.success:
            self.trajectory_pub.publish(result.trajectory)
            self.path_pub.publish(path_msg(plan, stamp, self.params.command_rate, frame))
            self.multi_dof_pub.publish(multi_dof_trajectory(result.trajectory))
            if goal.execute:
                try:
                    report('executing', total, total)
                except _Cancelled:
                    result.success, result.message = False, 'cancelled before execution'
                    return result
                send = self._send_to_driver if self.joint_executor is None else \
                    self.joint_executor.execute
                result.success, message = send(result.trajectory, self.params.execute_timeout,
                                               self._goal_cancelled)
                result.message = f'{plan.message}; {message}'
        return result

    def _send_to_driver(self, trajectory, timeout: float, cancelled) -> tuple:
        """Send the plan to the driver's ExecuteTrajectory action; return (ok, message).

        Once `cancelled()`, the driver's goal is cancelled (the robot brakes).
        """
        if not self.execute_client.wait_for_server(timeout_sec=5.0):
            return False, f'driver action {self.params.execute_action} not available'
        goal = ExecuteTrajectory.Goal(trajectory=trajectory, dry_run=False)
        accepted = self._wait(self.execute_client.send_goal_async(goal), 5.0)
        if accepted is None or not accepted.accepted:
            return False, 'the driver rejected the trajectory'
        response, was_cancelled = follow_result(accepted, timeout, cancelled)
        if was_cancelled:
            said = f'; driver: {response.result.message}' if response else ''
            return False, f'cancelled during execution{said}'
        if response is None:
            return False, f'the driver did not finish within {timeout} s'
        outcome = response.result
        return outcome.success, f'driver: {outcome.message}'

    def _goal_cancelled(self) -> bool:
        active = self._active
        return active is not None and active.is_cancel_requested

    _wait = staticmethod(wait_future)


def main(args=None) -> int:
    """Run the transport_planner node."""
    return run(TransportPlannerNode, args, multithreaded=True)


if __name__ == '__main__':
    main()
