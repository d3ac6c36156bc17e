"""A predictor that calls the `predict_fabric_motion` service, one request per candidate.

It wraps an rclpy client made by the planner node (this module imports no rclpy): the node must
spin the client's responses on another executor thread while `rollout` waits.
"""

import threading

import numpy as np
from obb_fabric_msgs.msg import EndpointState
from obb_fabric_msgs.srv import PredictFabricMotion

from obb_fabric.obb import obb_from_msg, obb_to_msg
from obb_fabric_planner.trajectory_msg import add_seconds
from obb_fabric_predictor.rollout import CAMERA_PERIOD, WINDOW


def _endpoint(pv, stamp) -> EndpointState:
    msg = EndpointState()
    msg.header.stamp = stamp
    msg.header.frame_id = 'base_link'
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in pv[:3])
    msg.velocity.x, msg.velocity.y, msg.velocity.z = (float(v) for v in pv[3:])
    return msg


class ServicePredictor:
    """`rollout` over the PredictFabricMotion service (see obb_fabric_predictor.rollout).

    client: an rclpy client of PredictFabricMotion; stamp: a callable returning the current
    builtin_interfaces/Time (observed boxes are stamped one period apart up to it); window: the
    L the remote predictor needs [steps]; timeout: per request [s].
    """

    def __init__(self, client, stamp, window: int = WINDOW, timeout: float = 10.0,
                 period: float = CAMERA_PERIOD):
        self.client, self.stamp, self.window = client, stamp, window
        self.timeout, self.period = timeout, period

    def rollout(self, observed_s, observed_pv, future_pv, stop=None) -> np.ndarray:
        """Predict (B, T, 7) boxes by one service call per candidate; raises on failure.

        stop: not used (the service predicts whole trajectories).
        """
        now = self.stamp()
        count = len(observed_s)
        request = PredictFabricMotion.Request()
        stamps = [add_seconds(now, (k - count + 1) * self.period) for k in range(count)]
        request.observed = [obb_to_msg(s, t) for s, t in zip(observed_s, stamps, strict=True)]
        request.observed_endpoint = [_endpoint(pv, t)
                                     for pv, t in zip(observed_pv, stamps, strict=True)]
        future_stamps = [add_seconds(now, (k + 1) * self.period)
                         for k in range(np.shape(future_pv)[1])]
        out = []
        for candidate in future_pv:
            request.future_endpoint = [_endpoint(pv, t)
                                       for pv, t in zip(candidate, future_stamps, strict=True)]
            response = self._call(request)
            if not response.success:
                raise RuntimeError(f'predict_fabric_motion failed: {response.message}')
            out.append([obb_from_msg(box) for box in response.predicted.boxes])
        return np.array(out)

    def _call(self, request):
        """Call the service and wait for its response (another thread spins it)."""
        if not self.client.wait_for_service(timeout_sec=self.timeout):
            raise TimeoutError(f'service {self.client.srv_name} not available')
        done = threading.Event()
        future = self.client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(self.timeout):
            self.client.remove_pending_request(future)
            raise TimeoutError(f'service {self.client.srv_name} did not answer in '
                               f'{self.timeout} s')
        return future.result()
