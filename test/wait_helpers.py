"""Polling helpers of the DDS tests (no tests here): wait for a condition, never for a time."""

import time


def wait_until(predicate, timeout=10.0, every=None, period=0.02):
    """Poll `predicate` until it is true or `timeout` [s] passes; return its last value.

    every: called between polls (e.g. republish a best-effort message, or spin a node);
    period: sleep between polls [s].
    """
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        if every is not None:
            every()
        time.sleep(period)
    return predicate()


def future_result(future, timeout):
    """Return the rclpy future's result, or None when it is not done within `timeout` [s]."""
    return future.result() if wait_until(future.done, timeout, period=0.01) else None
