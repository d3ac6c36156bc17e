"""Node `fabric_predictor`: fabric-motion prediction as a service and as a rolling topic.

- service `predict_fabric_motion` (obb_fabric_msgs/srv/PredictFabricMotion): the last L observed
  boxes and endpoint states plus a candidate's future endpoint states (camera period apart) in,
  one predicted box per future state out, stamped like it;
- topic `fabric/predicted` (FabricObbSeries): on every new non-partial box on `fabric/obb`
  once L boxes are buffered, the boxes of the next `horizon` seconds assuming the endpoint
  keeps its current velocity (the latest `robot/endpoint` state), from the last L observed
  boxes, whose endpoint states are interpolated from `robot/endpoint` at their stamps (taken
  from an on-demand subscription when a box comes, obb_fabric.on_demand). Every box is
  buffered (deep queues: a slow rollout loses none, which would restart the window);
  a box is rolled out at once when it waited at most `max_box_wait` in the subscription's
  queue, else it is stale (the rollouts fell behind) and only buffered: the node predicts the
  newest window it has caught up with instead of working through a backlog. A stale window
  still waiting one camera period later (the stream paused or ended) is rolled out by a timer.
  (A rollout thread of its own was tried: it competed for the GIL with the executor's thread
  and gave fewer predictions.)
The predictor (a checkpoint, 'rigid' or 'physics') is loaded once at start-up; a missing or
incompatible checkpoint stops the node with the loader's message. The rolling prediction runs
in `rolling_precision` (bfloat16 by default: 4x less CPU per box than float32 with one thread,
0.5 mm apart over its 1 s horizon, docs/results.md), the service in `precision`, and torch
uses `threads` threads in the node's own executor thread (torch's thread count is per thread,
so in the one-process bring-up the planner's setting does not apply to it).
"""

import sys
import time
from collections import deque

import numpy as np
from builtin_interfaces.msg import Time
from obb_fabric_msgs.msg import EndpointState, FabricObb, FabricObbSeries
from obb_fabric_msgs.srv import PredictFabricMotion
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile

from obb_fabric.guard import finite_obb, finite_vector, guarded, stamp_of
from obb_fabric.obb import obb_from_msg, obb_to_msg
from obb_fabric.on_demand import on_demand_subscription, take_pending
from obb_fabric.qos import RELIABLE_QOS
from obb_fabric.ros_node import declare_dataclass, run
from obb_fabric_predictor.dataset import interpolate_endpoint
from obb_fabric_predictor.fabric_predictor_params import FabricPredictorParams
from obb_fabric_predictor.registry import is_named_predictor, load_predictor, shipped_checkpoint
from obb_fabric_predictor.rollout import CAMERA_PERIOD

#: Endpoint states kept for interpolation at box stamps (the endpoint streams at >= 125 Hz).
ENDPOINT_HISTORY = 500
#: Subscription depth of boxes and endpoint states: 2 s of the 125 Hz endpoint stream.
INPUT_QUEUE = 250


def stamp_seconds(stamp) -> float:
    """Return a builtin_interfaces/Time as seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def seconds_stamp(seconds: float) -> Time:
    """Return seconds as a builtin_interfaces/Time."""
    nanoseconds = int(round(seconds * 1e9))
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def endpoint_pv(msg: EndpointState) -> np.ndarray:
    """Return (p, v) (6,) of an EndpointState [m, m/s]."""
    p, v = msg.position, msg.velocity
    return np.array([p.x, p.y, p.z, v.x, v.y, v.z])


def constant_velocity_future(pv, steps: int, period: float = CAMERA_PERIOD) -> np.ndarray:
    """Future endpoint states (steps, 6) at period spacing if the velocity stays (pv (6,))."""
    k = np.arange(1, steps + 1)[:, None] * period
    return np.concatenate([pv[:3] + k * pv[3:], np.broadcast_to(pv[3:], (steps, 3))], axis=1)


class FabricPredictorNode(Node):
    """Wires the predictor to its service and its rolling prediction topic."""

    def __init__(self):
        super().__init__('fabric_predictor')
        self.params = declare_dataclass(self, FabricPredictorParams)
        self.predictor = self._load_predictor(self.params.precision)
        same = self.params.rolling_precision == self.params.precision or \
            is_named_predictor(self.model_name)          # no precision to choose
        self.rolling = self.predictor if same else \
            self._load_predictor(self.params.rolling_precision)
        self.window = self.predictor.window
        self.boxes = deque(maxlen=self.window)
        self.endpoints = deque(maxlen=ENDPOINT_HISTORY)
        self.publisher = self.create_publisher(FabricObbSeries, self.params.predicted_topic,
                                               RELIABLE_QOS)
        # Deep queues: a rollout may take longer than a camera period (much longer on a loaded
        # machine), and the boxes and 125 Hz endpoint states of that time must all come.
        deep = QoSProfile(depth=INPUT_QUEUE, reliability=RELIABLE_QOS.reliability,
                          durability=RELIABLE_QOS.durability)
        self.create_subscription(FabricObb, self.params.obb_topic,
                                 guarded(self, self.params.obb_topic, self._on_box), deep)
        # Endpoint states are only needed when a box comes: taken then, not at 125 Hz.
        self.endpoint_sub = on_demand_subscription(
            self, EndpointState, self.params.endpoint_topic,
            guarded(self, self.params.endpoint_topic, self._on_endpoint), deep)
        self.create_service(PredictFabricMotion, self.params.service_name, self._on_request)
        self._stale = None        # (window, monotonic time) of a stale box not yet rolled out
        # Steady time, like the waits it measures (the sim-time clock moves in /clock steps).
        self.create_timer(CAMERA_PERIOD, self._on_stale_timer,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'predictor {self.model_name} ready (L = {self.window})')

    def _load_predictor(self, precision: str):
        if self.params.model:
            self.model_name = self.params.model
        else:
            self.model_name = str(shipped_checkpoint())
        try:
            return load_predictor(self.model_name, self.params.device, precision)
        except (FileNotFoundError, ValueError, NotImplementedError) as exc:
            self.get_logger().fatal(f'cannot load the predictor: {exc}')
            raise SystemExit(f'fabric_predictor: cannot load the predictor: {exc}') from exc

    # --- rolling prediction ----------------------------------------------------------------
    def _on_endpoint(self, msg: EndpointState) -> None:
        stamp_of(msg.header)
        finite_vector(msg.position, 'position')
        finite_vector(msg.velocity, 'velocity')
        t = stamp_seconds(msg.header.stamp)
        if self.endpoints and t < self.endpoints[-1][0] - self.params.max_gap:
            self.endpoints.clear()  # a jump back in time (a looped bag): a new history
        elif self.endpoints and t < self.endpoints[-1][0]:
            return                  # out of order: interpolation needs increasing stamps
        self.endpoints.append((t, endpoint_pv(msg)))

    def _on_box(self, msg: FabricObb, info: dict) -> None:
        if msg.partial:
            return
        stamp_of(msg.header)
        finite_obb(msg)
        t = stamp_seconds(msg.header.stamp)
        if self.boxes and not 0 < t - self.boxes[-1][0] <= self.params.max_gap:
            self.boxes.clear()  # a gap or a replay jump: start a new sequence
        self.boxes.append((t, obb_from_msg(msg)))
        take_pending(self.endpoint_sub)
        if len(self.boxes) < self.window or len(self.endpoints) < 2:
            return
        window = (msg.header, list(self.boxes), list(self.endpoints))
        waited = 1e-9 * (time.time_ns() - info['received_timestamp'])
        if waited > self.params.max_box_wait:
            self._stale = (window, time.monotonic())
            return
        self._stale = None
        self._predict(*window)

    def _use_threads(self) -> None:
        """Give torch `threads` threads in the calling thread (torch's count is per thread)."""
        torch = sys.modules.get('torch')      # loaded by a checkpoint, not by the baselines
        if torch is not None and torch.get_num_threads() != self.params.threads:
            torch.set_num_threads(self.params.threads)

    def _on_stale_timer(self) -> None:
        """Predict a stale window that no fresher box followed within a camera period."""
        if self._stale is not None and time.monotonic() - self._stale[1] >= CAMERA_PERIOD:
            window, self._stale = self._stale[0], None
            self._predict(*window)

    def _predict(self, header, boxes, endpoints) -> None:
        """Publish the rolling prediction of one window of boxes."""
        self._use_threads()
        t = stamp_seconds(header.stamp)
        stamps = np.array([e[0] for e in endpoints])
        if not stamps[0] <= boxes[0][0]:
            return
        pvs = np.array([e[1] for e in endpoints])
        observed_pv = np.array([interpolate_endpoint(stamps, pvs[:, :3], pvs[:, 3:], b[0])
                                for b in boxes])
        steps = max(1, int(round(self.params.horizon / CAMERA_PERIOD)))
        future = constant_velocity_future(observed_pv[-1], steps)
        predicted = self.rolling.rollout(np.array([b[1] for b in boxes]), observed_pv,
                                         future[None])[0]
        series = FabricObbSeries()
        series.header.stamp = header.stamp
        series.header.frame_id = header.frame_id or 'base_link'
        series.boxes = [obb_to_msg(s, seconds_stamp(t + (k + 1) * CAMERA_PERIOD),
                                   series.header.frame_id) for k, s in enumerate(predicted)]
        self.publisher.publish(series)

    # --- service -----------------------------------------------------------------------------
    def _on_request(self, request, response):
        observed, endpoints = request.observed, request.observed_endpoint
        response.predicted.header.frame_id = 'base_link'
        if len(observed) < self.window or len(endpoints) != len(observed):
            response.success = False
            response.message = (f'need at least {self.window} observed boxes and as many '
                                f'endpoint states; got {len(observed)} and {len(endpoints)}')
            return response
        if not request.future_endpoint:
            response.success = False
            response.message = 'no future endpoint state given'
            return response
        self._use_threads()
        try:
            predicted = self.predictor.rollout(
                np.array([obb_from_msg(b) for b in observed]),
                np.array([endpoint_pv(e) for e in endpoints]),
                np.array([endpoint_pv(e) for e in request.future_endpoint])[None])[0]
        except ValueError as exc:
            response.success = False
            response.message = str(exc)
            return response
        response.predicted.header.stamp = observed[-1].header.stamp
        response.predicted.boxes = [obb_to_msg(s, e.header.stamp) for s, e in
                                    zip(predicted, request.future_endpoint, strict=True)]
        response.success = True
        response.message = f'{len(predicted)} boxes predicted by {self.model_name}'
        return response


def main(args=None) -> int:
    """Run the fabric_predictor node."""
    return run(FabricPredictorNode, args)


if __name__ == '__main__':
    main()
