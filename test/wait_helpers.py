"""Helpers of the DDS tests (no tests here): wait for a condition, never for a time; spin."""

import threading
import time

from rclpy.executors import MultiThreadedExecutor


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


def spin_in_thread(*nodes, threads=4):
    """Spin `nodes` in a MultiThreadedExecutor of `threads` on a daemon thread; return it.

    More nodes can be added later (executor.add_node); the caller shuts it down.
    """
    executor = MultiThreadedExecutor(num_threads=threads)
    for node in nodes:
        executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    return executor
