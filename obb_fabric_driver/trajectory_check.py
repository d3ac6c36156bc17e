"""Checking a planned endpoint trajectory and turning it into one position per control cycle.

Pure NumPy, base_link, SI units. A trajectory is rejected before any motion unless its samples
are well formed (same lengths, finite, time strictly increasing from 0) and the resampled
stream stays inside the workspace box, under the speed and acceleration limits, starts where
the robot is and ends at rest. Resampling uses quintic Hermite interpolation of the samples'
positions, velocities and accelerations, so a piecewise-quintic plan (paper IV-A) is
reproduced exactly whatever its sampling. A PlannedTrajectory message's samples are read here
too (`samples_from_msg`, `checked_trajectory`: duck-typed, no message import), so the bridge,
the planner and the twin read them alike.
"""

from dataclasses import dataclass

import numpy as np


class TrajectoryRejected(ValueError):
    """A trajectory that must not be sent to the robot; the message says why."""


@dataclass(frozen=True)
class Trajectory:
    """Samples of an endpoint trajectory: t (N,) [s], p, v, a (N, 3) [m, m/s, m/s^2, base_link]."""

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray

    @property
    def duration(self) -> float:
        """Time of the last sample [s]."""
        return float(self.t[-1])


@dataclass(frozen=True)
class MotionLimits:
    """What the bridge lets the robot do.

    workspace_min, workspace_max: box of allowed endpoint positions [m, base_link];
    max_speed [m/s] and max_accel [m/s^2]: endpoint limits on the resampled stream;
    start_tolerance [m]: largest distance between the first pose and the robot's position;
    end_speed [m/s]: largest speed at the first and last samples (the robot starts and stops
    at rest).
    """

    workspace_min: tuple = (-0.6, 0.0, -1.2)
    workspace_max: tuple = (0.6, 0.9, -0.7)
    max_speed: float = 1.5
    max_accel: float = 15.0
    start_tolerance: float = 0.001
    end_speed: float = 0.01


def samples_from_msg(msg):
    """Return the samples of a plan: times (T,) [s], positions, velocities, accelerations (T, 3)."""
    def rows(values):
        return np.array([[v.x, v.y, v.z] for v in values], dtype=float).reshape(-1, 3)

    return (np.asarray(msg.time_from_start, dtype=float), rows(msg.positions),
            rows(msg.velocities), rows(msg.accelerations))


def checked_trajectory(msg) -> Trajectory:
    """Return a PlannedTrajectory's samples as a checked Trajectory (make_trajectory; SI)."""
    return make_trajectory(*samples_from_msg(msg))


def make_trajectory(t, p, v, a) -> Trajectory:
    """Check the samples' shapes and order; raise TrajectoryRejected when malformed."""
    t = np.asarray(t, dtype=float)
    arrays = [np.asarray(x, dtype=float).reshape(-1, 3) if len(x) else np.zeros((0, 3))
              for x in (p, v, a)]
    if t.ndim != 1 or len(t) < 2:
        raise TrajectoryRejected(f'need at least 2 samples, got {t.size}')
    if any(len(x) != len(t) for x in arrays):
        raise TrajectoryRejected('time, position, velocity and acceleration lengths differ: '
                                 + ', '.join(str(len(x)) for x in (t, *arrays)))
    if not all(np.all(np.isfinite(x)) for x in (t, *arrays)):
        raise TrajectoryRejected('non-finite sample')
    if abs(t[0]) > 1e-9:
        raise TrajectoryRejected(f'time_from_start starts at {t[0]:.6f} s, not 0')
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise TrajectoryRejected(f'time not strictly increasing at sample {k + 1}')
    return Trajectory(t, *arrays)


def resample(traj: Trajectory, cycle_s: float) -> np.ndarray:
    """Positions (K, 3) [m] at t = 0, cycle_s, 2 cycle_s ... up to and including the end.

    The last cycle holds the final sample (the time is clamped to the duration).
    """
    count = int(np.ceil(traj.duration / cycle_s - 1e-9)) + 1
    times = np.minimum(np.arange(count) * cycle_s, traj.duration)
    k = np.clip(np.searchsorted(traj.t, times, side='right') - 1, 0, len(traj.t) - 2)
    h = (traj.t[k + 1] - traj.t[k])[:, None]
    s = (times - traj.t[k])[:, None] / h
    s2, s3, s4, s5 = s**2, s**3, s**4, s**5
    # Quintic Hermite basis: position, velocity, acceleration at both ends of a segment.
    h0 = 1 - 10 * s3 + 15 * s4 - 6 * s5
    h1 = s - 6 * s3 + 8 * s4 - 3 * s5
    h2 = 0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5
    h3 = 0.5 * s3 - s4 + 0.5 * s5
    h4 = -4 * s3 + 7 * s4 - 3 * s5
    h5 = 10 * s3 - 15 * s4 + 6 * s5
    p, v, a = traj.p, traj.v, traj.a
    return (h0 * p[k] + h1 * h * v[k] + h2 * h**2 * a[k]
            + h3 * h**2 * a[k + 1] + h4 * h * v[k + 1] + h5 * p[k + 1])


def check_stream(positions: np.ndarray, current, limits: MotionLimits, cycle_s: float) -> None:
    """Reject a resampled stream (K, 3) [m] that breaks a limit; `current` = robot position [m].

    Speeds and accelerations are finite differences of the stream itself: they are what
    the controller will see, whatever the plan's own velocity samples say.
    """
    low, high = np.asarray(limits.workspace_min), np.asarray(limits.workspace_max)
    outside = np.any((positions < low) | (positions > high), axis=1)
    if np.any(outside):
        k = int(np.argmax(outside))
        raise TrajectoryRejected(
            f'pose {k} at {np.round(positions[k], 4).tolist()} m is outside the workspace '
            f'{low.tolist()}..{high.tolist()} m')
    gap = float(np.linalg.norm(positions[0] - np.asarray(current, dtype=float)))
    if gap > limits.start_tolerance:
        raise TrajectoryRejected(f'trajectory starts {gap * 1000:.1f} mm from the robot '
                                 f'(tolerance {limits.start_tolerance * 1000:.1f} mm)')
    # The robot is at rest before the first pose: a plan that starts moving breaks the limits.
    velocity = np.diff(np.vstack([positions[:1], positions]), axis=0) / cycle_s
    speed = np.linalg.norm(velocity, axis=1)
    if speed.size and speed.max() > limits.max_speed:
        raise TrajectoryRejected(f'speed {speed.max():.3f} m/s at pose {int(speed.argmax())} '
                                 f'exceeds {limits.max_speed} m/s')
    accel = np.linalg.norm(np.diff(velocity, axis=0), axis=1) / cycle_s
    if accel.size and accel.max() > limits.max_accel:
        raise TrajectoryRejected(f'acceleration {accel.max():.2f} m/s^2 at pose '
                                 f'{int(accel.argmax())} exceeds {limits.max_accel} m/s^2')


def plan_stream(traj: Trajectory, current, limits: MotionLimits, cycle_s: float,
                settle_cycles: int = 3) -> np.ndarray:
    """Validate and resample: positions (K, 3) [m], one per cycle, ending `settle_cycles` at rest.

    The settle cycles repeat the goal so the controller sees the robot stopped before the
    bridge leaves slave mode.
    """
    for name, k in (('starts', 0), ('ends', -1)):
        speed = float(np.linalg.norm(traj.v[k]))
        if speed > limits.end_speed:
            raise TrajectoryRejected(f'trajectory {name} moving at {speed:.3f} m/s')
    positions = resample(traj, cycle_s)
    stream = np.vstack([positions, np.repeat(positions[-1:], settle_cycles, axis=0)])
    check_stream(stream, current, limits, cycle_s)  # the stop at the goal is checked too
    return stream


def braking_stream(positions: np.ndarray, index: int, max_accel: float,
                   cycle_s: float) -> np.ndarray:
    """Plan a controlled stop along the stream after pose `index` was sent: (M, 3) [m].

    The progress along the (already validated) path slows linearly to zero, so the endpoint
    decelerates at about `max_accel` [m/s^2] and never leaves the planned path.
    """
    last = len(positions) - 1
    if index <= 0 or index >= last:
        return positions[min(max(index, 0), last)][None]
    speed = np.linalg.norm(positions[index] - positions[index - 1]) / cycle_s
    steps = max(1, int(np.ceil(speed / (max_accel * cycle_s))))
    rates = 1.0 - np.arange(1, steps + 1) / steps
    progress = np.minimum(index + np.cumsum(rates), last)
    base = np.floor(progress).astype(int)
    upper = np.minimum(base + 1, last)
    frac = (progress - base)[:, None]
    path = positions[base] * (1 - frac) + positions[upper] * frac
    return np.vstack([path, path[-1:]])
