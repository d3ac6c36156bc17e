"""The rollout interface every fabric-motion predictor implements (registry.py loads them).

A predictor turns the last L observed fabric OBBs and endpoint states plus a batch of candidate
future endpoint trajectories into predicted OBBs along each candidate (paper IV-B):

    predictor.rollout(observed_S (L, 7), observed_pv (L, 6), future_pv (B, T, 6)) -> (B, T, 7)

All arrays are numpy float64, SI units, base_link. S = (cx, cy, cz, lx, ly, lz, theta)
(obb_fabric.obb); pv = (px, py, pz, vx, vy, vz) of the endpoint [m, m/s]. Rows are at the camera
period `CAMERA_PERIOD`: observed_S[-1] holds at time t, future_pv[:, k] at t + (k + 1) *
CAMERA_PERIOD. Every candidate starts from the same observed boxes; learned models iterate
L-step windows to the end of the trajectory (`WindowedPredictor`).

A rollout may also take `stop(alive (A,), boxes (A, n, 7)) -> (A,) bool`: called with the
candidates still predicted and the n boxes just predicted for them; those it flags True are
predicted no further, and their later boxes are NaN. A planner uses it to drop a candidate as
soon as it is unsafe. A predictor that cannot stop early (rigid, physics, the service client)
ignores it and predicts every step.
"""

from typing import Protocol

import numpy as np

from obb_fabric.obb import PV_DIM, STATE_DIM

#: Camera period [s]: the depth camera runs at 13 Hz (paper V-A); every model step is one frame.
CAMERA_PERIOD = 1.0 / 13.0
#: Number of observed and predicted steps per window (paper V-B: L = 5).
WINDOW = 5


class Predictor(Protocol):
    """Anything with the batched rollout below is a predictor (rigid, physics, learned)."""

    #: Number of observed steps the predictor needs (L).
    window: int

    def rollout(self, observed_s: np.ndarray, observed_pv: np.ndarray,
                future_pv: np.ndarray, stop=None) -> np.ndarray:
        """Predict (B, T, 7) OBBs along B candidate endpoint trajectories (B, T, 6)."""


def check_rollout_inputs(observed_s, observed_pv, future_pv, window: int):
    """Validate and convert rollout inputs; returns float64 arrays, future_pv always (B, T, 6).

    A single trajectory (T, 6) is accepted and gets a batch axis. Raises ValueError naming the
    offending argument when a shape is wrong or a value is not finite.
    """
    observed_s = np.asarray(observed_s, dtype=np.float64)
    observed_pv = np.asarray(observed_pv, dtype=np.float64)
    future_pv = np.asarray(future_pv, dtype=np.float64)
    if future_pv.ndim == 2:
        future_pv = future_pv[None]
    if observed_s.ndim != 2 or observed_s.shape[1] != STATE_DIM or len(observed_s) < window:
        raise ValueError(f'observed_S must be (L>={window}, {STATE_DIM}), got {observed_s.shape}')
    if observed_pv.shape != (len(observed_s), PV_DIM):
        raise ValueError(f'observed_pv must be ({len(observed_s)}, {PV_DIM}), '
                         f'got {observed_pv.shape}')
    if future_pv.ndim != 3 or future_pv.shape[2] != PV_DIM:
        raise ValueError(f'future_pv must be (B, T, {PV_DIM}), got {future_pv.shape}')
    for name, a in (('observed_S', observed_s), ('observed_pv', observed_pv),
                    ('future_pv', future_pv)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f'{name} holds non-finite values')
    return observed_s[-window:], observed_pv[-window:], future_pv


class WindowedPredictor:
    """Batched rollout by iterating L-step windows, for any `step` model.

    `step(past_s (B, L, 7), past_pv (B, L, 6), next_pv (B, n, 6)) -> (B, n, 7)` predicts the
    next n <= L boxes from the last L boxes and endpoint states and the next n endpoint states.
    The predicted boxes feed the next window. The first window's past has batch 1: every
    candidate starts from the same observation, which a model then encodes once. The final
    window holds only the steps left (n = T mod L when L does not divide T): both models
    predict a window's steps in causal order, so its first n boxes do not depend on the steps
    after them, and padding the window would only cost a forward pass over states that are cut
    away.
    """

    def __init__(self, step, window: int = WINDOW):
        self.step = step
        self.window = window

    def rollout(self, observed_s, observed_pv, future_pv, stop=None) -> np.ndarray:
        """Predict (B, T, 7) OBBs; `stop` is checked after each window (module docstring)."""
        observed_s, observed_pv, future_pv = check_rollout_inputs(
            observed_s, observed_pv, future_pv, self.window)
        n_batch, horizon, _ = future_pv.shape
        past_s, past_pv = observed_s[None], observed_pv[None]
        out = np.full((n_batch, horizon, STATE_DIM), np.nan)
        alive = np.arange(n_batch)
        for begin in range(0, horizon, self.window):
            window = slice(begin, min(begin + self.window, horizon))
            next_pv = future_pv[alive, window]
            past_s = self.step(past_s, past_pv, next_pv)
            past_pv = next_pv
            out[alive, window] = past_s
            if stop is not None:
                keep = ~np.asarray(stop(alive, out[alive, window]), dtype=bool)
                if not keep.any():
                    break
                alive, past_s, past_pv = alive[keep], past_s[keep], past_pv[keep]
        return out
