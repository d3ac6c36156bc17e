"""Test doubles of the planner tests (no tests here): a fabric that swings in the air stream.

`SwingPredictor` is a stand-in for a trained model until one lands: the fabric is a flat plate
hinged at its top edge, tilted towards the trailing side by the quasi-static balance of air
drag and weight, 0.5 rho C_n A v^2 cos^2(phi) = m g sin(phi) with the flat plate's C_n = 1.2
(37 deg at 0.8 m/s, DESIGN.md's sanity anchor), reached with a first-order lag of 0.15 s. Not
a physics model: just enough swing for Table III's obstacles to be passable by some but not
all of the 25 candidates.
"""

import numpy as np

from obb_fabric.cell_geometry import AT_REST, FABRIC_ATTACH_OFFSET, FABRIC_SIZES
from obb_fabric_predictor.rollout import CAMERA_PERIOD, WindowedPredictor, check_rollout_inputs

#: Fabric A's width and height [m] (paper V-A).
FABRIC_A_WIDTH, FABRIC_A_HEIGHT = FABRIC_SIZES['M']

AIR_DENSITY = 1.2
NORMAL_COEFFICIENT = 1.2
FABRIC_A_MASS = 0.05 * FABRIC_A_HEIGHT * FABRIC_A_WIDTH


def equilibrium_tilt(speed, area=FABRIC_A_HEIGHT * FABRIC_A_WIDTH, mass=FABRIC_A_MASS):
    """Return the steady tilt phi [rad] of the hinged plate at `speed` [m/s] (vectorized)."""
    ratio = 0.5 * AIR_DENSITY * NORMAL_COEFFICIENT * area * np.square(speed) / (mass * 9.81)
    # ratio cos^2 = sin  <=>  ratio s^2 + s - ratio = 0, s = sin(phi) in [0, 1).
    safe = np.maximum(ratio, 1e-12)
    sine = (-1 + np.sqrt(1 + 4 * safe**2)) / (2 * safe)
    return np.arcsin(np.where(ratio > 1e-12, sine, 0.0))


class SwingPredictor:
    """Fabric A as a lagged quasi-static hinged plate swinging in the x-z plane."""

    window = 1

    def __init__(self, time_constant=0.15, period=CAMERA_PERIOD):
        self.time_constant = time_constant
        self.period = period

    def rollout(self, observed_s, observed_pv, future_pv, stop=None):
        """Predict (B, T, 7) boxes along (B, T, 6) endpoint states (stop: not used)."""
        _, _, future_pv = check_rollout_inputs(observed_s, observed_pv, future_pv, self.window)
        return self.boxes(np.zeros(len(future_pv)), future_pv)

    def windowed(self) -> WindowedPredictor:
        """Return the same predictor stepping L-frame windows (it honours `stop`)."""
        def step(past_s, past_pv, next_pv):
            tilt = np.broadcast_to(past_s[:, -1, 6] - np.pi / 2, len(next_pv))
            return self.boxes(tilt, next_pv)
        return WindowedPredictor(step)

    def boxes(self, tilt, future_pv):
        """Return the boxes (B, T, 7) along future_pv (B, T, 6) from the tilts (B,) [rad]."""
        velocity_x = future_pv[..., 3]
        target = equilibrium_tilt(np.abs(velocity_x)) * np.sign(-velocity_x)
        gain = 1 - np.exp(-self.period / self.time_constant)
        previous = np.asarray(tilt, dtype=float)
        tilt = np.zeros(target.shape)
        for k in range(target.shape[1]):
            previous = previous + gain * (target[:, k] - previous)
            tilt[:, k] = previous
        attach = future_pv[..., :3] + FABRIC_ATTACH_OFFSET
        half = FABRIC_A_HEIGHT / 2
        out = np.broadcast_to(AT_REST, tilt.shape + (7,)).copy()
        out[..., 0] = attach[..., 0] + half * np.sin(tilt)
        out[..., 1] = attach[..., 1]
        out[..., 2] = attach[..., 2] - half * np.cos(tilt)
        out[..., 6] = np.pi / 2 + tilt
        return out


def rigid_low_top(depth=0.015):
    """Return an obstacle top [m] `depth` above the rigid at-rest fabric's lowest corner at p_s.

    With the obstacle at x 0.0 .. 0.2 m the straight path collides and about half of the 25
    candidates clear d*_min, whatever the twin's attach offset and at-rest box.
    """
    from obb_fabric.cell_geometry import START
    from obb_fabric.obb import obb_corners_3d
    return float(obb_corners_3d(AT_REST + np.r_[START, np.zeros(4)])[:, 2].min() + depth)


def obstacle(x_min, x_max, z_max):
    """Build an obstacle message in base_link from the paper's 2D description [m]."""
    from obb_fabric_msgs.msg import Obstacle
    msg = Obstacle()
    msg.header.frame_id = 'base_link'
    msg.x_min, msg.x_max, msg.z_max = x_min, x_max, z_max
    return msg
