"""Shared pytest set-up: the venv is the ament prefix; each DDS test file picks its domain.

The polling helpers (wait_until, future_result) live in wait_helpers.py, imported by the
tests by name (a conftest is not meant to be imported).
"""

import os
import sys

os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')


def pytest_configure(config):
    """Register the markers the suite uses."""
    config.addinivalue_line('markers', 'slow: long-running; skipped by the README test command')
