"""A joint trajectory played in time, as ros2_control's joint_trajectory_controller plays one.

The twin's stand-in for a ros2_control arm (obb_fabric_sim.joint_controller_node serves it as
control_msgs/FollowJointTrajectory): positions [rad] and velocities [rad/s] at time t [s]
after the start, by cubic Hermite interpolation between the points (positions and velocities
at both ends of each segment), held at the last point after the end. `stop(t)` brings the arm
to rest from wherever it is at t: it decelerates every joint at `deceleration` [rad/s^2]
(all joints together, along the path's direction) and then holds, as a controller's cancel
does (ros2_control holds at once; a bounded deceleration is the safe variant).
No rclpy.
"""

import numpy as np


class JointTrajectoryPlayer:
    """Sample one joint trajectory: times (N,) [s], positions and velocities (N, J)."""

    def __init__(self, times, positions, velocities=None, deceleration: float = 4.0):
        self.times = np.asarray(times, dtype=float)
        self.q = np.asarray(positions, dtype=float)
        if self.q.ndim != 2 or len(self.q) != len(self.times) or len(self.times) < 1:
            raise ValueError(f'positions must be (N, J) for N = {len(self.times)} times, '
                             f'got {self.q.shape}')
        if np.any(np.diff(self.times) <= 0):
            raise ValueError('time_from_start must increase from point to point')
        self.qd = np.zeros_like(self.q) if velocities is None else \
            np.asarray(velocities, dtype=float).reshape(self.q.shape)
        if not np.all(np.isfinite(self.q)) or not np.all(np.isfinite(self.qd)):
            raise ValueError('positions and velocities must be finite')
        if deceleration <= 0:
            raise ValueError(f'deceleration must be > 0, got {deceleration}')
        self.deceleration = deceleration
        self._stop = None       # (t0, q0, qd0, duration) of a stop in progress

    @property
    def duration(self) -> float:
        """Time [s] of the last point (or of the end of a stop)."""
        if self._stop is not None:
            return self._stop[0] + self._stop[3]
        return float(self.times[-1])

    def _planned(self, t: float):
        times, q, qd = self.times, self.q, self.qd
        if t <= times[0]:
            return q[0].copy(), np.zeros(q.shape[1]) if t < times[0] else qd[0].copy()
        if t >= times[-1]:
            return q[-1].copy(), np.zeros(q.shape[1])
        i = int(np.searchsorted(times, t, side='right')) - 1
        h = times[i + 1] - times[i]
        s = (t - times[i]) / h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, \
            -2 * s**3 + 3 * s**2, s**3 - s**2
        d00, d10, d01, d11 = (6 * s**2 - 6 * s) / h, 3 * s**2 - 4 * s + 1, \
            (-6 * s**2 + 6 * s) / h, 3 * s**2 - 2 * s
        position = h00 * q[i] + h10 * h * qd[i] + h01 * q[i + 1] + h11 * h * qd[i + 1]
        velocity = d00 * q[i] + d10 * qd[i] + d01 * q[i + 1] + d11 * qd[i + 1]
        return position, velocity

    def state(self, t: float):
        """Return (positions (J,) [rad], velocities (J,) [rad/s]) at t [s] after the start."""
        if self._stop is None:
            return self._planned(t)
        t0, q0, qd0, length = self._stop
        tau = min(max(t - t0, 0.0), length)
        scale = 1.0 - tau / length if length > 0 else 0.0   # linear ramp of the speed to 0
        position = q0 + qd0 * (tau - 0.5 * tau**2 / length) if length > 0 else q0
        return position, qd0 * scale

    def stop(self, t: float) -> float:
        """Decelerate to rest from the state at t [s]; return when the arm is at rest [s]."""
        if self._stop is not None:
            return self.duration
        q0, qd0 = self.state(t)
        length = float(np.max(np.abs(qd0)) / self.deceleration)
        self._stop = (t, q0, qd0, length)
        return t + length

    def at_rest(self, t: float) -> bool:
        """Tell whether t [s] is past the end (of the trajectory or of the stop)."""
        return t >= self.duration
