"""Non-learned predictors and the at-rest initial state.

- `RigidPredictor`: the fabric hangs rigidly from the endpoint as in the last observed box
  (which, before a transport, is the fabric at rest): that box translated with the endpoint.
- `PhysicsPredictor`: the digital twin's cloth physics with nominal parameters (the paper's
  mass-spring-damper baseline, V-C2).
- `at_rest_observation`: the boxes of a fabric hanging at rest (obb_fabric.cell_geometry.AT_REST)
  as perception sees it, for callers (planner, tests) that have no observed boxes yet.

All in SI units, base_link; shapes as in obb_fabric_predictor.rollout.
"""

import numpy as np

from obb_fabric.cell_geometry import AT_REST
from obb_fabric.obb import STATE_DIM, obb_from_points
from obb_fabric_predictor.rollout import CAMERA_PERIOD, WINDOW, check_rollout_inputs
from obb_fabric_sim.cell import nominal_rollout


def at_rest_observation(endpoint, window: int = WINDOW, at_rest=AT_REST):
    """Observed boxes and endpoint states of a fabric hanging still under `endpoint` [m].

    Returns (observed_S (window, 7), observed_pv (window, 6)) for `Predictor.rollout`; `at_rest`
    is an S whose center is an offset from the endpoint (default: `AT_REST`).
    """
    endpoint = np.asarray(endpoint, dtype=np.float64)
    state = np.asarray(at_rest, dtype=np.float64).copy()
    state[:3] += endpoint
    observed_pv = np.concatenate([endpoint, np.zeros(3)])
    return np.tile(state, (window, 1)), np.tile(observed_pv, (window, 1))


class RigidPredictor:
    """The rigid-hanging baseline: the last observed box moves with the endpoint, unchanged.

    Center = future endpoint + (last observed center - last observed endpoint); size and theta
    stay those of the last observed box.
    """

    window = 1

    def rollout(self, observed_s, observed_pv, future_pv, stop=None) -> np.ndarray:
        """Predict (B, T, 7) OBBs; see obb_fabric_predictor.rollout (stop: not used)."""
        observed_s, observed_pv, future_pv = check_rollout_inputs(
            observed_s, observed_pv, future_pv, self.window)
        last = observed_s[-1]
        out = np.broadcast_to(last, future_pv.shape[:2] + (7,)).copy()
        out[..., :3] = future_pv[..., :3] + (last[:3] - observed_pv[-1, :3])
        return out


def hermite_path(start, future, substeps: int):
    """Endpoint positions between camera frames, cubic Hermite in each frame's (p, v).

    start (6,): the last observed (p, v); future (..., T, 6): the next T frames' (p, v) [m, m/s].
    Returns times (1 + T * substeps,) [s from the start] and positions (..., 1 + T * substeps,
    3) [m]: the start, then `substeps` points per camera period ending on each frame.
    """
    future = np.asarray(future, dtype=np.float64)
    start = np.broadcast_to(np.asarray(start, dtype=np.float64), future.shape[:-2] + (1, 6))
    u = (np.arange(1, substeps + 1) / substeps)[:, None]
    h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
    h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
    a = np.concatenate([start, future[..., :-1, :]], axis=-2)[..., None, :]   # (..., T, 1, 6)
    b = future[..., None, :]
    segments = (h00 * a[..., :3] + h10 * CAMERA_PERIOD * a[..., 3:] + h01 * b[..., :3]
                + h11 * CAMERA_PERIOD * b[..., 3:])                            # (..., T, s, 3)
    positions = np.concatenate([start[..., :3],
                                segments.reshape(future.shape[:-2] + (-1, 3))], axis=-2)
    times = CAMERA_PERIOD * np.arange(future.shape[-2] * substeps + 1) / substeps
    return times, positions


def cloud_boxes(clouds) -> np.ndarray:
    """Boxes (..., 7) of point sets (..., N, 3) [m] by perception's eqs 1-6.

    For the predictors whose state is a mesh or a cloud (msd, point_lstm).
    """
    clouds = np.asarray(clouds)
    flat = clouds.reshape(-1, *clouds.shape[-2:])
    return np.array([obb_from_points(c) for c in flat]).reshape(clouds.shape[:-2] + (STATE_DIM,))


class PhysicsPredictor:
    """The twin's cloth physics with nominal parameters (obb_fabric_sim.cell.nominal_rollout).

    Each candidate runs in its own nominal cell (the nominal fabric in still air, no camera)
    whose fabric hangs settled at the last observed endpoint position; the endpoint then follows
    the candidate, cubic-Hermite interpolated from its (p, v) samples at `substeps` points per
    camera period. The box of the simulated mesh (eqs 1-6) is taken at each camera frame and
    shifted by the difference between the last observed box and the simulated one at the start
    (the camera sees less of the fabric than the mesh holds). Assumes the fabric is at rest at
    the start, as every transport here starts. Slow (the twin runs at about real time): for
    evaluation, not planning.
    """

    window = 1

    def __init__(self, fabric: str = 'A', substeps: int = 8):
        self._nominal_rollout = nominal_rollout
        self.fabric = fabric
        self.substeps = substeps

    def rollout(self, observed_s, observed_pv, future_pv, stop=None) -> np.ndarray:
        """Predict (B, T, 7) OBBs; see obb_fabric_predictor.rollout (stop: not used)."""
        observed_s, observed_pv, future_pv = check_rollout_inputs(
            observed_s, observed_pv, future_pv, self.window)
        out = np.empty(future_pv.shape[:2] + (7,))
        for b, future in enumerate(future_pv):
            states = self._nominal_rollout(
                *hermite_path(observed_pv[-1], future, self.substeps), self.fabric)
            out[b] = states[self.substeps::self.substeps] + (observed_s[-1] - states[0])
        return out
