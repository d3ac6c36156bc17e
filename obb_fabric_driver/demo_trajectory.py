"""Rest-to-rest quintic trajectories for the benchmark, the tests and a standalone bridge.

Not the planner's trajectories (those come from obb_fabric_planner): a minimum-jerk quintic
between two points, sampled like a PlannedTrajectory (SI units, base_link).
"""

import numpy as np

from obb_fabric_driver.trajectory_check import Trajectory, make_trajectory


def rest_to_rest(start, goal, duration: float, samples: int = 50) -> Trajectory:
    """Quintic from `start` to `goal` [m] in `duration` [s], at rest at both ends."""
    t = np.linspace(0.0, duration, samples)
    s = t / duration
    shape = 10 * s**3 - 15 * s**4 + 6 * s**5
    rate = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    curvature = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    start = np.asarray(start, dtype=float)
    delta = np.asarray(goal, dtype=float) - start
    return make_trajectory(t, start + shape[:, None] * delta, rate[:, None] * delta,
                           curvature[:, None] * delta)


def out_and_back(start, turn, duration: float, samples: int = 100) -> Trajectory:
    """Quintic from `start` to `turn` and back [m], `duration` [s] in all, at rest at the turn."""
    out = rest_to_rest(start, turn, duration / 2, samples // 2)
    back = rest_to_rest(turn, start, duration / 2, samples // 2)
    return make_trajectory(np.concatenate([out.t, back.t[1:] + out.duration]),
                           np.vstack([out.p, back.p[1:]]), np.vstack([out.v, back.v[1:]]),
                           np.vstack([out.a, back.a[1:]]))
