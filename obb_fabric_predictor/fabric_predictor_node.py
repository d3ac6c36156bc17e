"""Node `fabric_predictor`: fabric-motion prediction as a service and as a rolling topic.

- service `predict_fabric_motion` (obb_fabric_msgs/srv/PredictFabricMotion): the last L observed
  boxes and endpoint states plus a candidate's future endpoint states (camera period apart) in,
  one predicted box per future state out, stamped like it;
- topic `fabric/predicted` (FabricObbSeries): on every new non-partial box on `fabric/obb`
  once L boxes are buffered, the boxes of the next `horizon` seconds assuming the endpoint
  keeps its current velocity (the latest `robot/endpoint` state), from the last L observed
  boxes, whose endpoint states are interpolated from `robot/endpoint` at their stamps. The
  subscriber only buffers; a timer (twice per camera period, same thread) rolls out the newest
  window, so a rollout slower than the camera loses no box (which would restart the window):
  it predicts from the newest window when it is free, skipping those it could not keep up
  with. (A rollout thread of its own was tried: it competed for the GIL with the executor's
  thread and gave fewer predictions.)
The predictor (a checkpoint, 'rigid' or 'physics') is loaded once at start-up; a missing or
incompatible checkpoint stops the node with the loader's message.
"""

from collections import deque

import numpy as np
from builtin_interfaces.msg import Time
from obb_fabric_msgs.msg import EndpointState, FabricObb, FabricObbSeries
from obb_fabric_msgs.srv import PredictFabricMotion
from rclpy.node import Node
from rclpy.qos import QoSProfile

from obb_fabric.guard import finite_obb, finite_vector, guarded, stamp_of
from obb_fabric.obb import obb_from_msg, obb_to_msg
from obb_fabric.qos import RELIABLE_QOS
from obb_fabric.ros_node import declare_parameters, run
from obb_fabric_predictor.config import RUNTIME_PARAMETERS
from obb_fabric_predictor.dataset import interpolate_endpoint
from obb_fabric_predictor.registry import load_predictor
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
        self.params = declare_parameters(self, {
            'model': ('', "predictor: a checkpoint path, 'rigid' or 'physics'; empty = the "
                          'shipped models/obb_transformer.pt'),
            **RUNTIME_PARAMETERS,
            'obb_topic': ('fabric/obb', 'observed fabric boxes (FabricObb)'),
            'endpoint_topic': ('robot/endpoint', 'endpoint states (EndpointState)'),
            'predicted_topic': ('fabric/predicted', 'rolling prediction (FabricObbSeries)'),
            'service_name': ('predict_fabric_motion', 'name of the PredictFabricMotion service'),
            'horizon': (1.0, 'time span of the rolling prediction [s]'),
            'max_gap': (0.12, 'largest gap between consecutive observed boxes that still '
                              'counts as one sequence [s]'),
        })
        self.predictor = self._load_predictor()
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
        self.create_subscription(EndpointState, self.params.endpoint_topic,
                                 guarded(self, self.params.endpoint_topic, self._on_endpoint),
                                 deep)
        self.create_service(PredictFabricMotion, self.params.service_name, self._on_request)
        self._latest = None                # the newest window waiting for its rollout
        self.create_timer(CAMERA_PERIOD / 2, self._on_rollout_timer)
        self.get_logger().info(f'predictor {self.model_name} ready (L = {self.window})')

    def _load_predictor(self):
        import torch
        torch.set_num_threads(self.params.threads)
        if self.params.model:
            self.model_name = self.params.model
        else:
            from obb_fabric_predictor.registry import shipped_checkpoint
            self.model_name = str(shipped_checkpoint())
        try:
            return load_predictor(self.model_name, self.params.device, self.params.precision)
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

    def _on_box(self, msg: FabricObb) -> None:
        if msg.partial:
            return
        stamp_of(msg.header)
        finite_obb(msg)
        t = stamp_seconds(msg.header.stamp)
        if self.boxes and not 0 < t - self.boxes[-1][0] <= self.params.max_gap:
            self.boxes.clear()  # a gap or a replay jump: start a new sequence
        self.boxes.append((t, obb_from_msg(msg)))
        if len(self.boxes) < self.window or len(self.endpoints) < 2:
            return
        self._latest = (msg.header, list(self.boxes), list(self.endpoints))

    def _on_rollout_timer(self) -> None:
        """Predict from the newest buffered window, if one waits."""
        if self._latest is None:
            return
        window, self._latest = self._latest, None
        self._predict(*window)

    def _predict(self, header, boxes, endpoints) -> None:
        """Publish the rolling prediction of one window of boxes."""
        t = stamp_seconds(header.stamp)
        stamps = np.array([e[0] for e in endpoints])
        if not stamps[0] <= boxes[0][0]:
            return
        pvs = np.array([e[1] for e in endpoints])
        observed_pv = np.array([interpolate_endpoint(stamps, pvs[:, :3], pvs[:, 3:], b[0])
                                for b in boxes])
        steps = max(1, int(round(self.params.horizon / CAMERA_PERIOD)))
        future = constant_velocity_future(observed_pv[-1], steps)
        predicted = self.predictor.rollout(np.array([b[1] for b in boxes]), observed_pv,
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
