"""A namespaced bring-up leaves no parameter file behind, stopped by its duration or SIGTERM.

`bringup --namespace` writes the graph's parameters keyed by full node name into a temporary
file (bringup.namespaced_parameters); it must exist while the graph runs (a respawned node
reads it again) and be gone once the bring-up has stopped. With one process per node (the
default), SIGTERM stops the node processes too.
"""

import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
from wait_helpers import wait_until

from obb_fabric.paths import bags_dir

BAG = bags_dir() / 'twin_A_none_s1_0000.mcap'


def _bringup(tmp_path, *extra):
    env = dict(os.environ, TMPDIR=str(tmp_path), ROS_DOMAIN_ID='139')
    exe = pathlib.Path(sys.executable).parent / 'obb-fabric'
    return subprocess.Popen(
        [str(exe), 'bringup', '--bag', str(BAG), '--namespace', 'cleanup_cell',
         '-p', 'fabric_predictor:model:=rigid', '-p', 'transport_planner:model:=rigid', *extra],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _files(tmp_path):
    return sorted(tmp_path.glob('obb_fabric_params_*'))


def _children(pid: int) -> list[int]:
    out = subprocess.run(['ps', '-o', 'pid=', '--ppid', str(pid)], capture_output=True,
                         text=True).stdout
    return [int(p) for p in out.split()]


@pytest.mark.parametrize('how', ['duration_in_process', 'sigterm_processes'])
def test_the_parameter_file_lives_as_long_as_the_graph(tmp_path, how):
    extra = ['--duration', '6', '--in-process'] if how == 'duration_in_process' else []
    graph = _bringup(tmp_path, *extra)
    try:
        assert wait_until(lambda: _files(tmp_path), 30.0), 'no parameter file written'
        (written,) = _files(tmp_path)
        assert wait_until(lambda: '/cleanup_cell/fabric_perception' in written.read_text(), 10.0)
        children = []
        if how == 'sigterm_processes':
            assert wait_until(lambda: len(_children(graph.pid)) >= 5, 30.0)
            children = _children(graph.pid)
            time.sleep(1.0)
            assert written.exists()
            graph.send_signal(signal.SIGTERM)
        graph.wait(timeout=60)
    finally:
        if graph.poll() is None:
            graph.kill()
    assert graph.returncode == 0, graph.stderr.read()[-2000:]
    assert _files(tmp_path) == []
    for pid in children:   # every node process stopped with the graph
        assert not pathlib.Path(f'/proc/{pid}').exists() or \
            'Z' in pathlib.Path(f'/proc/{pid}/stat').read_text().split()[2]
