"""The motion monitor in the main job over DDS (issue 15): a gust the plan does not know.

The whole graph in one process (obb-fabric demo --gust): the twin's fabric meets a 1.0 m/s gust
along the motion 0.2 s after the start; the motion monitor re-predicts from the boxes it sees,
and splices a replanned tail into the bridge's stream. Slow (the shipped model in the loop).
On twin 'v2' the paper's case 2 clears such gusts (45-51 mm at 0.6 m/s), and with the
truth-trained model (3620558a) session 4's box m1 plans the naive path, so the box is
results.md's x1, mid-path, whose straight path the gust makes touch (design seed 1001: open
loop -0.6 mm, the monitor's lift 2.7 mm).
"""

import os

import pytest

os.environ['ROS_DOMAIN_ID'] = '152'

from obb_fabric_app.main_job import run_demo  # noqa: E402


@pytest.mark.slow
def test_the_monitor_intervenes_against_a_gust_in_the_main_job():
    report = run_demo(obstacle='0.0000,0.1000,-1.2700', plot=None, timeout=300, gust=(1.0, 0.2),
                      say=lambda line: None)
    assert report.success, report.message
    assert report.monitor_decisions >= 5
    actions = [a[1] for a in report.monitor_actions]
    assert 'replan' in actions or 'stop' in actions
    for _t, _action, d_min, chosen, latency in report.monitor_actions:
        assert chosen > d_min and latency > 0
