"""Splicing a new tail or a controlled stop into a running 8 ms stream (issue 15).

Pure NumPy, base_link, SI units. The bridge streams one pose per control cycle from a stream
that `trajectory_check.plan_stream` validated. `StreamSplicer` lets another thread replace the
rest of that stream while it runs, from a cycle still in its future:

- a tail: a trajectory (samples with p, v, a; its time 0 at `splice_time` of the running
  one) whose position, velocity and acceleration at its start equal the running trajectory's
  there (within `CONTINUITY`), which ends at rest, and whose whole new stream passes the same
  checks as any stream (workspace, speed, acceleration, `check_stream`);
- a stop: the arm brought to rest along the running path from the splice cycle at a given
  deceleration (at most the limit), `braking_stream`.

The new stream equals the old one up to the splice cycle, so the streaming loop swaps it in at
any cycle before that one and the controller sees one continuous stream. A request waits for
the loop to take it (or to have passed the splice cycle, then it is refused).
"""

import dataclasses
import math
import threading

import numpy as np

from obb_fabric_driver.trajectory_check import (
    MotionLimits,
    Trajectory,
    TrajectoryRejected,
    braking_stream,
    check_stream,
    resample,
)

#: Largest jump at the splice point: position [m], velocity [m/s], acceleration [m/s^2].
CONTINUITY = (1e-4, 0.01, 0.5)


def hermite_state(traj: Trajectory, t: float) -> tuple:
    """Position, velocity, acceleration (3,) each of `traj` at time t [s] (quintic Hermite).

    The same interpolation as `trajectory_check.resample`, differentiated; t is clamped to
    the trajectory's time span.
    """
    t = min(max(float(t), float(traj.t[0])), traj.duration)
    k = int(np.clip(np.searchsorted(traj.t, t, side='right') - 1, 0, len(traj.t) - 2))
    h = float(traj.t[k + 1] - traj.t[k])
    s = (t - float(traj.t[k])) / h
    # Quintic Hermite basis (p0, v0, a0, a1, v1, p1) and its first two derivatives in s.
    basis = np.array([
        [1 - 10 * s**3 + 15 * s**4 - 6 * s**5, s - 6 * s**3 + 8 * s**4 - 3 * s**5,
         0.5 * s**2 - 1.5 * s**3 + 1.5 * s**4 - 0.5 * s**5, 0.5 * s**3 - s**4 + 0.5 * s**5,
         -4 * s**3 + 7 * s**4 - 3 * s**5, 10 * s**3 - 15 * s**4 + 6 * s**5],
        [-30 * s**2 + 60 * s**3 - 30 * s**4, 1 - 18 * s**2 + 32 * s**3 - 15 * s**4,
         s - 4.5 * s**2 + 6 * s**3 - 2.5 * s**4, 1.5 * s**2 - 4 * s**3 + 2.5 * s**4,
         -12 * s**2 + 28 * s**3 - 15 * s**4, 30 * s**2 - 60 * s**3 + 30 * s**4],
        [-60 * s + 180 * s**2 - 120 * s**3, -36 * s + 96 * s**2 - 60 * s**3,
         1 - 9 * s + 18 * s**2 - 10 * s**3, 3 * s - 12 * s**2 + 10 * s**3,
         -24 * s + 84 * s**2 - 60 * s**3, 60 * s - 180 * s**2 + 120 * s**3]])
    terms = np.stack([traj.p[k], h * traj.v[k], h**2 * traj.a[k], h**2 * traj.a[k + 1],
                      h * traj.v[k + 1], traj.p[k + 1]])
    p, v, a = basis @ terms
    return p, v / h, a / h**2


@dataclasses.dataclass
class SpliceResult:
    """What became of a splice request.

    accepted, message (why); splice_time: the cycle's time used and duration: the new
    stream's end [s since the running trajectory's start].
    """

    accepted: bool
    message: str
    splice_time: float = float('nan')
    duration: float = float('nan')


class StreamSplicer:
    """Between the streaming loop (`begin`, `poll`, `end`) and a requester (`request_*`).

    min_lead_cycles: how many cycles after the next pose to send the splice cycle must lie at
    least (the request's own latency to the loop); settle_cycles: the goal held at the end of
    a new stream, as in `plan_stream`.
    """

    def __init__(self, limits: MotionLimits, cycle_s: float, settle_cycles: int = 3,
                 min_lead_cycles: int = 2):
        self.limits, self.cycle_s = limits, float(cycle_s)
        self.settle_cycles, self.min_lead_cycles = int(settle_cycles), int(min_lead_cycles)
        self._lock = threading.Lock()
        self._active = False
        self._segments = []      # (start time [s], Trajectory) of the running trajectory
        self._stream = None
        self._next = 0
        self._stopping = False
        self._pending = None     # (cycle, stream, segments, stopping, result, event)

    # --- the streaming loop ----------------------------------------------------------------
    def begin(self, traj: Trajectory, stream: np.ndarray) -> None:
        """Start a validated stream (K, 3) [m] of `traj`."""
        with self._lock:
            self._active, self._segments, self._stream = True, [(0.0, traj)], stream
            self._next, self._stopping, self._pending = 0, False, None

    def poll(self, k: int, stream: np.ndarray) -> np.ndarray:
        """Return the stream to send pose k from: a spliced one, else `stream` itself."""
        with self._lock:
            self._next = k
            pending = self._pending
            if pending is None:
                return stream
            self._pending = None
            cycle, new, segments, stopping, result, event = pending
            if k > cycle:
                result.accepted = False
                result.message = (f'splice cycle {cycle} already sent (next pose {k})')
            else:
                self._stream, self._segments, self._stopping = new, segments, stopping
                stream = new
            event.set()
            return stream

    def end(self) -> None:
        """End the stream (or it brakes for a cancel): refuse what is pending."""
        with self._lock:
            self._active = False
            if self._pending is not None:
                result, event = self._pending[4], self._pending[5]
                result.accepted, result.message = False, 'the stream ended before the splice'
                self._pending = None
                event.set()

    # --- requests ---------------------------------------------------------------------------
    def request_tail(self, splice_time: float, tail: Trajectory,
                     timeout_s: float = 0.5) -> SpliceResult:
        """Replace the running trajectory from `splice_time` [s] by `tail` (its time 0 there)."""
        return self._request(splice_time, timeout_s, tail=tail)

    def request_stop(self, splice_time: float, deceleration: float,
                     timeout_s: float = 0.5) -> SpliceResult:
        """Stop along the running path from `splice_time` [s] at `deceleration` [m/s^2]."""
        return self._request(splice_time, timeout_s, deceleration=deceleration)

    def _request(self, splice_time, timeout_s, tail=None, deceleration=None) -> SpliceResult:
        if not math.isfinite(splice_time) or splice_time < 0:
            return SpliceResult(False, f'splice_time {splice_time} s must be finite and >= 0')
        event = threading.Event()
        with self._lock:
            if not self._active:
                return SpliceResult(False, 'nothing is streaming')
            if self._stopping:
                return SpliceResult(False, 'the arm is already stopping')
            if self._pending is not None:
                return SpliceResult(False, 'another splice is pending')
            cycle = int(math.ceil(splice_time / self.cycle_s - 1e-6))
            if cycle < self._next + self.min_lead_cycles:
                return SpliceResult(False, f"splice cycle {cycle} is not in the stream's "
                                    f'future (next pose {self._next}, lead '
                                    f'{self.min_lead_cycles} cycles)')
            if cycle >= len(self._stream) - self.settle_cycles:
                return SpliceResult(False, f'splice time {splice_time:.3f} s is after the '
                                    'running trajectory ends')
            try:
                if tail is not None:
                    new, segments = self._tail_stream(splice_time, cycle, tail)
                else:
                    new, segments = self._stop_stream(cycle, deceleration), self._segments
            except TrajectoryRejected as exc:
                return SpliceResult(False, f'splice rejected: {exc}')
            result = SpliceResult(True, 'spliced' if tail is not None else 'stopping',
                                  cycle * self.cycle_s,
                                  (len(new) - 1 - self.settle_cycles) * self.cycle_s)
            self._pending = (cycle, new, segments, tail is None, result, event)
        if not event.wait(timeout_s):
            with self._lock:
                if self._pending is not None and self._pending[5] is event:
                    self._pending = None
                    return SpliceResult(False, 'the stream did not take the splice in time')
        return result

    def _state_at(self, t: float) -> tuple:
        start, traj = [s for s in self._segments if s[0] <= t + 1e-12][-1]
        return hermite_state(traj, t - start)

    def _tail_stream(self, splice_time, cycle, tail: Trajectory):
        """Return the stream with `tail` from `cycle`, checked (continuity, rest, limits)."""
        if abs(tail.t[0]) > 1e-9:
            raise TrajectoryRejected(f'tail time_from_start starts at {tail.t[0]:.6f} s, not 0')
        old = self._state_at(splice_time)
        new = (tail.p[0], tail.v[0], tail.a[0])
        for name, a, b, tolerance in zip(('position', 'velocity', 'acceleration'), old, new,
                                         CONTINUITY, strict=True):
            jump = float(np.linalg.norm(np.asarray(a) - np.asarray(b)))
            if jump > tolerance:
                raise TrajectoryRejected(f'tail not continuous: {name} jumps by {jump:.4g} '
                                         f'(tolerance {tolerance}) at {splice_time:.3f} s')
        speed = float(np.linalg.norm(tail.v[-1]))
        if speed > self.limits.end_speed:
            raise TrajectoryRejected(f'tail ends moving at {speed:.3f} m/s')
        offset = cycle * self.cycle_s - splice_time   # the tail's time of the splice cycle
        shifted = Trajectory(tail.t - offset, tail.p, tail.v, tail.a)
        positions = resample(shifted, self.cycle_s)
        stream = np.vstack([self._stream[:cycle], positions,
                            np.repeat(positions[-1:], self.settle_cycles, axis=0)])
        check_stream(stream, stream[0], self.limits, self.cycle_s)
        return stream, [*self._segments, (splice_time, tail)]

    def _stop_stream(self, cycle, deceleration):
        """Return the stream braking along the path from `cycle`, checked."""
        decel = self.limits.max_accel if not deceleration > 0 else min(
            float(deceleration), self.limits.max_accel)
        braking = braking_stream(self._stream, cycle - 1, decel, self.cycle_s)
        stream = np.vstack([self._stream[:cycle], braking,
                            np.repeat(braking[-1:], self.settle_cycles, axis=0)])
        check_stream(stream, stream[0], self.limits, self.cycle_s)
        return stream
