"""A node that dies is started again: `bringup --processes` and the launch file.

The bring-up test runs real console-script processes over DDS and kills one with SIGKILL.
"""

import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time
import types

from wait_helpers import wait_until

os.environ['ROS_DOMAIN_ID'] = '118'

ROOT = pathlib.Path(__file__).resolve().parents[1]

BRINGUP = textwrap.dedent("""
    import sys
    from obb_fabric_app.bringup import run_processes
    sys.exit(run_processes(['obstacle_detector'], duration=float(sys.argv[1]),
                           respawn_delay=0.2, max_respawns=int(sys.argv[2])))
""")


def _children(pid: int) -> list[int]:
    path = pathlib.Path(f'/proc/{pid}/task/{pid}/children')
    return [int(c) for c in path.read_text().split()] if path.exists() else []


def _wait_child(pid: int, not_in=(), timeout=30.0) -> int:
    new = wait_until(lambda: [c for c in _children(pid) if c not in not_in], timeout, period=0.1)
    assert new, 'no child process'
    return new[0]


def _bringup(duration, max_respawns):
    return subprocess.Popen([sys.executable, '-c', BRINGUP, str(duration), str(max_respawns)],
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)


def test_bringup_processes_respawns_a_killed_node_and_logs_it():
    proc = _bringup(60, 5)
    try:
        first = _wait_child(proc.pid)
        time.sleep(1.0)
        os.kill(first, signal.SIGKILL)
        second = _wait_child(proc.pid, not_in=[first])
        assert second != first
        time.sleep(0.5)
        assert proc.poll() is None, 'the bring-up must keep running'
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    assert 'obstacle_detector exited with code -9; respawning in 0.2 s (1 of 5)' in err, err


def test_bringup_gives_up_after_max_respawns():
    proc = _bringup(60, 1)
    try:
        first = _wait_child(proc.pid)
        os.kill(first, signal.SIGKILL)
        second = _wait_child(proc.pid, not_in=[first])
        os.kill(second, signal.SIGKILL)
        code = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    err = proc.stderr.read()
    assert code == 1 and 'giving up' in err, err


def test_the_launch_file_respawns_every_node(monkeypatch):
    """Run the launch file's node list with stand-ins for launch and launch_ros."""
    made = []

    def module(name, **attrs):
        mod = types.ModuleType(name)
        mod.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, mod)

    class Configuration:
        values = {'mode': 'sim', 'use_sim_time': 'auto', 'namespace': '', 'remappings': '',
                  'bag': ''}

        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return self.values[self.name]

    module('launch', LaunchDescription=list)
    module('launch.actions', DeclareLaunchArgument=lambda *a, **k: None,
           OpaqueFunction=lambda function: function)
    module('launch.substitutions', LaunchConfiguration=Configuration)
    module('launch_ros')
    module('launch_ros.actions', Node=lambda **kwargs: made.append(kwargs) or kwargs)
    module('ament_index_python.packages', get_package_share_directory=lambda _: str(ROOT))
    namespace = {}
    exec(compile((ROOT / 'launch' / 'obb_fabric.launch.py').read_text(), 'launch', 'exec'),
         namespace)
    opaque = namespace['generate_launch_description']()[-1]
    opaque(None)
    from obb_fabric_app.bringup import MODES
    assert [n['name'] for n in made] == MODES['sim']
    assert all(n['respawn'] is True and n['respawn_delay'] > 0 for n in made)
