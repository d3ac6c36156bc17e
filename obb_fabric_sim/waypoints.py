"""A rest-to-rest path through waypoints, for executing e.g. the naive lift-move-lower transport.

Each leg is a straight line timed by a rest-to-rest quintic (minimum jerk), so the endpoint
stops at every waypoint; a leg of length D takes 1.875 D / peak_speed, which makes its peak
speed `peak_speed`. Same interface as obb_fabric.trajectory.TransportTrajectory:
`duration`, `start`, `goal`, `sample(times)`. Units: m, s, base_link.
"""

import numpy as np

#: Peak speed of a rest-to-rest quintic leg over its length / duration.
_QUINTIC_PEAK = 1.875


class WaypointTrajectory:
    """Straight legs between waypoints (K, 3), each from rest to rest at `peak_speed` [m/s]."""

    def __init__(self, waypoints, peak_speed: float = 0.8):
        self.waypoints = np.asarray(waypoints, dtype=float)
        lengths = np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)
        self.durations = np.maximum(_QUINTIC_PEAK * lengths / peak_speed, 1e-9)
        self.ends = np.cumsum(self.durations)
        self.duration = float(self.ends[-1])
        self.start, self.goal = self.waypoints[0], self.waypoints[-1]

    def sample(self, times):
        """Positions, velocities, accelerations (T, 3) at `times` (T,) [s]; rest outside."""
        t = np.clip(np.asarray(times, dtype=float), 0.0, self.duration)
        leg = np.minimum(np.searchsorted(self.ends, t, side='right'), len(self.durations) - 1)
        begin = self.ends[leg] - self.durations[leg]
        T = self.durations[leg]
        s = np.clip((t - begin) / T, 0.0, 1.0)
        shape = s**3 * (10 - 15 * s + 6 * s**2)
        rate = 30 * s**2 * (1 - s) ** 2 / T
        accel = 60 * s * (1 - s) * (1 - 2 * s) / T**2
        delta = self.waypoints[leg + 1] - self.waypoints[leg]
        return (self.waypoints[leg] + shape[:, None] * delta, rate[:, None] * delta,
                accel[:, None] * delta)
