"""Node `motion_monitor`: closes the loop during a transport (issue 15, obb_fabric_planner.monitor).

- `planner/trajectory` (PlannedTrajectory, latched): the plan the bridge executes; a two-quintic
  plan is rebuilt exactly (trajectory_msg.trajectory_from_msg), the naive path from its
  samples;
- `robot/endpoint` (EndpointState): where the arm is; the plan's time is found from it
  (`plan_time`, the stream runs one pose per cycle of the plan's own clock) and the endpoint
  states at the boxes' stamps are interpolated from it;
- `fabric/obb` (FabricObb): on every new box while the arm moves along the plan, the monitor
  decides on the last L boxes (`Monitor.decide`: going on, a replanned tail, a stop);
- `obstacles` (ObstacleArray, latched): what the rest is predicted against (a late detection
  counts from the next box on);
- a tail or stop goes to the bridge's `splice_trajectory` service (SpliceTrajectory) as the
  tail's samples at the bridge's 8 ms cycle, starting `lead_time` after the frame;
- every decision goes to `planner/monitor` (MonitorDecision) and to the log.
The algorithm is in `monitor`; this module only wires it to ROS.
"""

import time
from collections import deque

import numpy as np
from geometry_msgs.msg import Point, Vector3
from obb_fabric_msgs.msg import (
    EndpointState,
    FabricObb,
    MonitorDecision,
    ObstacleArray,
    PlannedTrajectory,
)
from obb_fabric_msgs.srv import SpliceTrajectory
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile

from obb_fabric.guard import finite_obb, finite_vector, guarded, stamp_of
from obb_fabric.obb import obb_from_msg
from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS
from obb_fabric.ros_node import declare_dataclass, run
from obb_fabric_driver.trajectory_check import samples_from_msg
from obb_fabric_planner.monitor import (
    CONTINUE,
    Monitor,
    SampledMotion,
    plan_time,
    tail_samples,
)
from obb_fabric_planner.monitor_params import MonitorParams
from obb_fabric_planner.plan_msgs import obstacles_from_msgs
from obb_fabric_planner.risk import resolve_margin
from obb_fabric_planner.trajectory_msg import trajectory_from_msg
from obb_fabric_predictor.dataset import interpolate_endpoint
from obb_fabric_predictor.registry import load_for_node

#: Endpoint states kept for the interpolation at box stamps (2 s at 125 Hz).
ENDPOINT_HISTORY = 250


def tail_msg(motion, begin: float, cycle: float, stamp, frame_id: str) -> PlannedTrajectory:
    """Return `motion` from `begin` [s] to its end as samples every `cycle` [s] (t from 0)."""
    times, p, v, a = tail_samples(motion, begin, cycle)
    msg = PlannedTrajectory()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.time_from_start = times.tolist()
    msg.positions = [Point(x=x, y=y, z=z) for x, y, z in p.tolist()]
    msg.velocities = [Vector3(x=x, y=y, z=z) for x, y, z in v.tolist()]
    msg.accelerations = [Vector3(x=x, y=y, z=z) for x, y, z in a.tolist()]
    return msg


class MotionMonitorNode(Node):
    """Wires the motion monitor to the plan, the boxes, the endpoint and the bridge."""

    def __init__(self):
        super().__init__('motion_monitor')
        # A value out of its range stops the node here, naming it (obb_fabric.parameters).
        p = self.params = declare_dataclass(self, MonitorParams)
        predictor, self.model_name = self._load_predictor()
        margin, source = self._margin()
        self.monitor = Monitor(predictor, p.settings(margin))
        self.motion = None          # the running motion (the plan, or what replaced it)
        self.plan_clock = 0.0       # the plan's time of the last box [s]
        self.boxes = deque(maxlen=p.window)
        self.endpoints = deque(maxlen=ENDPOINT_HISTORY)
        self.obstacles = []
        self.pending = None         # a splice request in flight
        self.publisher = self.create_publisher(MonitorDecision, p.decision_topic, RELIABLE_QOS)
        inputs = MutuallyExclusiveCallbackGroup()   # the 125 Hz endpoint beside a decision
        deep = QoSProfile(depth=ENDPOINT_HISTORY, reliability=RELIABLE_QOS.reliability,
                          durability=RELIABLE_QOS.durability)
        self.create_subscription(EndpointState, p.endpoint_topic,
                                 guarded(self, p.endpoint_topic, self._on_endpoint), deep,
                                 callback_group=inputs)
        self.create_subscription(PlannedTrajectory, p.trajectory_topic,
                                 guarded(self, p.trajectory_topic, self._on_plan), LATCHED_QOS,
                                 callback_group=inputs)
        self.create_subscription(ObstacleArray, p.obstacles_topic,
                                 guarded(self, p.obstacles_topic, self._on_obstacles),
                                 LATCHED_QOS, callback_group=inputs)
        self.create_subscription(FabricObb, p.obb_topic,
                                 guarded(self, p.obb_topic, self._on_box), RELIABLE_QOS)
        self.splice = self.create_client(SpliceTrajectory, p.splice_service)
        self.get_logger().info(f'motion_monitor with {self.model_name}, margin '
                               f'{margin * 1000:.1f} mm ({source})')

    def _load_predictor(self):
        p = self.params
        return load_for_node('motion_monitor', p.model, p.device, p.precision, p.threads,
                             self.get_logger().fatal)

    def _margin(self) -> tuple:
        try:
            return resolve_margin(self.model_name, self.params.margin,
                                  self.params.configured_margin, self.get_logger().warning)
        except ValueError as exc:
            raise SystemExit(f'motion_monitor: {exc}') from exc

    # --- inputs ------------------------------------------------------------------------------
    def _on_endpoint(self, msg: EndpointState) -> None:
        finite_vector(msg.position, 'position')
        finite_vector(msg.velocity, 'velocity')
        p, v = msg.position, msg.velocity
        self.endpoints.append((stamp_of(msg.header), np.array([p.x, p.y, p.z, v.x, v.y, v.z])))

    def _on_plan(self, msg: PlannedTrajectory) -> None:
        t, p, v, a = samples_from_msg(msg)
        if msg.control_velocity.x < 0:
            self.motion = trajectory_from_msg(msg)
        else:
            self.motion = SampledMotion(t, p, v, a)
        self.plan_clock = 0.0
        self.boxes.clear()

    def _on_obstacles(self, msg: ObstacleArray) -> None:
        self.obstacles = obstacles_from_msgs(msg.obstacles)

    def _on_box(self, msg: FabricObb) -> None:
        finite_obb(msg)
        stamp = stamp_of(msg.header)
        if len(self.endpoints) < 2 or self.motion is None:
            return
        stamps = np.array([e[0] for e in self.endpoints])
        pvs = np.array([e[1] for e in self.endpoints])
        pv = interpolate_endpoint(stamps, pvs[:, :3], pvs[:, 3:], stamp)
        # The window's time is the plan's, where the arm is along it: the stream runs the
        # plan's clock (in the twin slower than the wall clock the stamps are on).
        t = plan_time(self.motion, pv[:3], self.plan_clock)
        if self.boxes and t - self.boxes[-1][0] > self.params.max_gap:
            self.boxes.clear()
        self.boxes.append((t, obb_from_msg(msg), pv))
        self.plan_clock = t
        moving = np.linalg.norm(pv[3:]) > 1e-3   # along the plan, not at rest at either end
        if len(self.boxes) < self.boxes.maxlen or not moving or t >= self.motion.duration \
                or self.pending is not None:
            return
        began = time.monotonic()
        decision = self.monitor.decide(self.motion, t, np.array([b[1] for b in self.boxes]),
                                       np.array([b[2] for b in self.boxes]), self.obstacles)
        if decision.action != CONTINUE:
            self._send(decision, msg.header.stamp)
        latency = self.get_clock().now().nanoseconds * 1e-9 - stamp
        self._publish(decision, msg.header, latency)
        self.get_logger().info(
            f't {t:.3f} s: {decision.action}, predicted d_min {decision.d_min * 1000:.1f} mm '
            f'(decided in {(time.monotonic() - began) * 1000:.0f} ms); {decision.reason}')

    # --- outputs -----------------------------------------------------------------------------
    def _send(self, decision, stamp) -> None:
        """Hand the tail or stop to the bridge; the running motion changes once it is taken."""
        if not self.splice.service_is_ready():
            self.get_logger().error('no splice_trajectory service: the decision is not sent')
            return
        # The arm may have gone on past the splice point meanwhile (a slow decision, the
        # twin's clock): then the same tail, from the first point the bridge can still take.
        now = plan_time(self.motion, self.endpoints[-1][1][:3], self.plan_clock)
        earliest = now + self.params.splice_margin
        if decision.splice_time < earliest:
            self.get_logger().warn(f'{decision.action}: the splice point moves from '
                                   f'{decision.splice_time:.3f} s to {earliest:.3f} s')
            decision.motion, decision.splice_time = (decision.motion.moved(earliest),
                                                     earliest)
        request = SpliceTrajectory.Request(splice_time=decision.splice_time)
        request.tail = tail_msg(decision.motion, decision.splice_time,
                                self.params.cycle_period, stamp, self.params.frame_id)
        self.pending = self.splice.call_async(request)
        self.pending.add_done_callback(lambda future: self._spliced(future, decision))

    def _spliced(self, future, decision) -> None:
        self.pending = None
        answer = future.result()
        if answer is not None and answer.accepted:
            self.motion = decision.motion
            self.get_logger().warn(f'{decision.action} spliced at {answer.splice_time:.3f} s')
        else:
            self.get_logger().error('the bridge refused the '
                                    f'{decision.action}: {answer.message if answer else "?"}')

    def _publish(self, decision, header, latency: float) -> None:
        msg = MonitorDecision()
        msg.header.stamp, msg.header.frame_id = header.stamp, self.params.frame_id
        msg.time_from_start = float(decision.time)
        msg.predicted_min_distance = float(decision.d_min)
        msg.chosen_min_distance = float(decision.chosen_d_min)
        msg.margin = float(self.monitor.settings.margin)
        msg.action = decision.action
        msg.reason = decision.reason
        msg.latency = float(latency)
        msg.splice_time = 0.0 if decision.action == CONTINUE else float(decision.splice_time)
        self.publisher.publish(msg)


def main(args=None) -> int:
    """Run the node (console script `motion_monitor`)."""
    return run(MotionMonitorNode, args, multithreaded=True)


if __name__ == '__main__':
    main()
