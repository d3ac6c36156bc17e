"""A short history of robot endpoint states, to know where the endpoint was at a capture time."""

import bisect
from collections import deque

import numpy as np


class EndpointBuffer:
    """Endpoint positions [m, base_link] and velocities [m/s] by time [s], the last `horizon` s.

    `at(t)` interpolates linearly between the states either side of t; past the newest state
    (a cloud that arrives before the endpoint state of its capture time) it extrapolates with
    the newest velocity, by at most `tolerance` s; it returns None outside that.
    """

    def __init__(self, horizon: float = 2.0, tolerance: float = 0.1):
        self.horizon = horizon
        self.tolerance = tolerance
        self._times: deque = deque()
        self._states: deque = deque()

    def __len__(self) -> int:
        return len(self._times)

    def newest(self) -> float | None:
        """Return the stamp [s] of the newest state, or None when empty."""
        return self._times[-1] if self._times else None

    def add(self, stamp: float, position, velocity=(0.0, 0.0, 0.0)) -> None:
        """Record the state at `stamp` [s]; an out-of-order state is inserted in place.

        A state older than the whole history is a jump back in time (a bag that loops, a
        restarted simulation): the history is cleared, as tf2 buffers do.
        """
        state = (np.asarray(position, float), np.asarray(velocity, float))
        if self._times and stamp < self._times[-1] - self.horizon:
            self._times.clear()
            self._states.clear()
        if self._times and stamp < self._times[-1]:
            index = bisect.bisect(self._times, stamp)
            self._times.insert(index, stamp)
            self._states.insert(index, state)
        else:
            self._times.append(stamp)
            self._states.append(state)
        while self._times[-1] - self._times[0] > self.horizon:
            self._times.popleft()
            self._states.popleft()

    def at(self, stamp: float) -> np.ndarray | None:
        """Return the endpoint position [m, base_link] at `stamp` [s], or None if unknown."""
        if not self._times:
            return None
        index = bisect.bisect_left(self._times, stamp)
        if index < len(self._times) and self._times[index] == stamp:
            return self._states[index][0].copy()
        if 0 < index < len(self._times):
            t0, t1 = self._times[index - 1], self._times[index]
            w = (stamp - t0) / (t1 - t0)
            return (1.0 - w) * self._states[index - 1][0] + w * self._states[index][0]
        nearest = 0 if index == 0 else len(self._times) - 1
        dt = stamp - self._times[nearest]
        if abs(dt) > self.tolerance:
            return None
        position, velocity = self._states[nearest]
        return position + velocity * dt


class WaitingClouds:
    """Clouds that wait for the endpoint state of their capture time, oldest first.

    A cloud waits while the newest endpoint state is older than its capture stamp, at most
    `wait` [s] on the caller's clock; at most `capacity` wait, and one more releases the
    oldest. Each method returns the clouds to process now, in order.
    """

    def __init__(self, wait: float, capacity: int):
        """Hold clouds up to `wait` [s] (0: never) and `capacity` at once."""
        self.wait = wait
        self._queue = deque(maxlen=capacity)   # (cloud, capture stamp [s], arrival time [s])

    def __len__(self) -> int:
        """Return how many clouds wait."""
        return len(self._queue)

    def must_wait(self, stamp: float, newest: float | None) -> bool:
        """Whether a cloud captured at `stamp` [s] waits, the newest state being at `newest`."""
        return self.wait > 0.0 and newest is not None and newest < stamp

    def add(self, cloud, stamp: float, now: float) -> list:
        """Queue `cloud` (captured at `stamp`, arrived at `now` [s]); return the released one."""
        released = [self._queue.popleft()[0]] if len(self._queue) == self._queue.maxlen else []
        self._queue.append((cloud, stamp, now))
        return released

    def reached(self, endpoint_stamp: float) -> list:
        """Return (and drop) the clouds captured at or before an endpoint state's stamp [s]."""
        out = []
        while self._queue and endpoint_stamp >= self._queue[0][1]:
            out.append(self._queue.popleft()[0])
        return out

    def expired(self, now: float) -> list:
        """Return (and drop) the clouds that have waited `wait` [s] or longer by `now`."""
        out = []
        while self._queue and now - self._queue[0][2] >= self.wait:
            out.append(self._queue.popleft()[0])
        return out
