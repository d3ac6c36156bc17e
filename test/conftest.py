"""Shared pytest set-up: the venv is the ament prefix; each DDS test file picks its domain.

The polling helpers (wait_until, future_result, spin_in_thread) live in wait_helpers.py,
imported by the tests by name (a conftest is not meant to be imported); the fixtures here.
"""

import os
import sys

import pytest

os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')


def pytest_configure(config):
    """Register the markers the suite uses."""
    config.addinivalue_line('markers', 'slow: long-running; skipped by the README test command')


@pytest.fixture()
def ros_client(request):
    """Yield a plain rclpy node named after the test file, in an rclpy context shut down after.

    The test file sets ROS_DOMAIN_ID before the fixture runs (rclpy reads it at init).
    """
    import rclpy  # deferred: most test files run without ROS
    rclpy.init()
    node = rclpy.create_node(request.module.__name__.rpartition('.')[2] + '_client')
    yield node
    node.destroy_node()
    rclpy.shutdown()
