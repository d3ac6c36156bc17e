"""Stopping child processes (a graph, a node, a bench's helper): signal, wait, kill. No rclpy."""

import signal
import subprocess


def stop_processes(processes, sig=signal.SIGTERM, timeout: float = 10.0) -> None:
    """Send `sig` to each process still running, then wait for each; kill what outlives it.

    processes: subprocess.Popen objects (None entries are skipped); timeout: how long each may
    take to exit after the signal [s]. A killed process is reaped.
    """
    processes = [p for p in processes if p is not None]
    for process in processes:
        if process.poll() is None:
            process.send_signal(sig)
    for process in processes:
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
