"""No input kills a node: checks for incoming messages and a guard around every callback.

A node's subscription callbacks validate what they receive with the checks here (they raise
BadMessage naming the field) and are wrapped by `guarded`, which turns BadMessage, and any
other exception a callback raises, into one throttled log line per topic; the node goes on.
No rclpy import: the guard only needs the node's logger and clock.
"""

import math
import time


class BadMessage(ValueError):
    """A message a callback cannot use; the text names the field and the value."""


def finite(value: float, name: str) -> float:
    """Return `value` as a float, or raise BadMessage if it is NaN or infinite."""
    value = float(value)
    if not math.isfinite(value):
        raise BadMessage(f'{name} is {value}')
    return value


def finite_vector(vector, name: str, fields=('x', 'y', 'z')) -> tuple:
    """Return the named fields of a geometry_msgs vector/point as finite floats."""
    return tuple(finite(getattr(vector, f), f'{name}.{f}') for f in fields)


def finite_obb(msg) -> None:
    """Raise BadMessage unless a FabricObb's center, size and theta are finite, size >= 0."""
    finite_vector(msg.center, 'center')
    if min(finite_vector(msg.size, 'size')) < 0.0:
        raise BadMessage(f'size ({msg.size.x}, {msg.size.y}, {msg.size.z}) has a negative side')
    finite(msg.theta, 'theta')


def stamp_of(header, name: str = 'header.stamp') -> float:
    """Return a header's stamp [s], or raise BadMessage for a stamp out of range."""
    stamp = header.stamp
    if stamp.sec < 0 or not 0 <= stamp.nanosec < 1_000_000_000:
        raise BadMessage(f'{name} ({stamp.sec} s, {stamp.nanosec} ns) is not a valid time')
    return stamp.sec + 1e-9 * stamp.nanosec


def check_box(lower, upper, name: str) -> None:
    """Raise BadMessage unless `lower` <= `upper` componentwise, all finite [m]."""
    for axis, lo, hi in zip('xyz', lower, upper, strict=False):
        finite(lo, f'{name} min {axis}')
        finite(hi, f'{name} max {axis}')
        if lo > hi:
            raise BadMessage(f'{name}: min {axis} {lo} > max {axis} {hi}')


class InputLog:
    """One log line per key (topic) and period; repeats are counted into the next line."""

    def __init__(self, logger, period: float = 5.0, clock=time.monotonic):
        """Log through `logger` (rclpy's or logging's), at most once per `period` [s] a key."""
        self.logger = logger
        self.period = period
        self.clock = clock
        self._last: dict = {}
        self._suppressed: dict = {}
        self.counts: dict = {}
        #: Exceptions other than BadMessage that `guarded` caught (a check is missing).
        self.failures = 0

    def report(self, key: str, text: str, level: str = 'warning') -> None:
        """Log `text` under `key`, or count it if that key logged within the period."""
        self.counts[key] = self.counts.get(key, 0) + 1
        now = self.clock()
        if key in self._last and now - self._last[key] < self.period:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        self._last[key] = now
        more = self._suppressed.pop(key, 0)
        suffix = f' ({more} more since the last report)' if more else ''
        getattr(self.logger, level)(text + suffix)


def guarded(node, key: str, callback, log: InputLog | None = None):
    """Return `callback(*args)` wrapped so that no exception escapes it.

    BadMessage is logged as a rejected message; anything else as an internal error with its
    type, both through `log` (the node's own InputLog by default, created on first use as
    `node.input_log`).
    """
    if log is None:
        log = getattr(node, 'input_log', None)
        if log is None:
            log = node.input_log = InputLog(node.get_logger())

    def safe(*args):
        try:
            return callback(*args)
        except BadMessage as error:
            log.report(key, f'{key}: message rejected: {error}')
        except Exception as error:  # noqa: BLE001 (the node must go on; the log says what broke)
            log.failures += 1
            log.report(key, f'{key}: message dropped, the callback failed: '
                            f'{type(error).__name__}: {error}', 'error')
        return None

    safe.__wrapped__ = callback
    return safe
