"""End to end over DDS, the whole node graph in one process.

A shipped bag through the running nodes gives a published plan, and a short closed loop in
the twin runs through denso_bridge -> b-CAP -> fake RC8.
"""

import os
import pathlib

import pytest

os.environ['ROS_DOMAIN_ID'] = '43'

from obb_fabric_app.main_job import run_demo  # noqa: E402

BAGS = pathlib.Path(__file__).resolve().parent.parent / 'bags'


def test_shipped_bag_through_the_nodes_yields_a_plan(tmp_path):
    # Obstacle B is hidden behind the fabric at the start: the looping replay finds it after
    # the fabric has passed, and plans from the rest frames of the next pass.
    report = run_demo(bag=str(BAGS / 'twin_B_case3_s3_0000.mcap'), model='rigid',
                      plot=str(tmp_path / 'bag.png'), timeout=120, say=lambda line: None)
    assert report.success, report.message
    assert report.contact is None                      # a bag is planned, never executed
    (x_min, x_max, z_max), = report.obstacles
    assert abs(x_min - 0.1981) < 0.01 and abs(x_max - 0.2989) < 0.01 and abs(z_max + 1.348) < 0.005
    assert report.predicted_d_min > 0.0156
    assert report.path_length < report.naive_path_length
    assert (tmp_path / 'bag.png').stat().st_size > 10_000


def test_closed_loop_in_the_twin_completes_through_bcap(tmp_path):
    report = run_demo(obstacle='0.17,0.38,-1.45', model='rigid', plot=str(tmp_path / 'sim.png'),
                      timeout=150, say=lambda line: None)
    assert report.success, report.message
    assert report.contact is False                     # the plan ran and touched nothing
    assert 0.0156 < report.observed_d_min < 0.2        # measured by the twin along the motion
    assert report.path_length < report.naive_path_length


def test_a_missing_model_stops_the_job_with_a_clear_error():
    with pytest.raises(SystemExit, match='checkpoint not found: nonexistent.pt'):
        run_demo(obstacle='case1', model='nonexistent.pt', plot=None, timeout=20,
                 say=lambda line: None)


def test_the_main_job_with_two_obstacles_given_on_the_command_line(tmp_path):
    import json

    from obb_fabric_app.cli import main
    report_path = tmp_path / 'demo.json'
    # The shipped model: a box near the start and one mid-path, which no candidate of the
    # family clears by the calibrated margin (docs/planner.md): the naive path goes, and touches
    # nothing (the mid-path box 186 mm from the goal's fabric, beyond the naive path's swing;
    # at -0.05 m it would be within it and nothing would be sent: planner.NAIVE_SWING_REACH).
    code = main(['demo', '--obstacle', '0.17,0.38,-1.40', '--obstacle', '0.0,0.12,-1.35',
                 '--plot', str(tmp_path / 'two.png'), '--json', str(report_path),
                 '--timeout', '200'])
    report = json.loads(report_path.read_text())
    assert code == 0, report['message']
    assert len(report['obstacles']) == 2                # both detected from the camera
    assert sorted(round(o[0], 2) for o in report['obstacles']) == [0.0, 0.17]
    # each box its own extent: the lower box's face once widened the mid-path top to 375 mm
    assert sorted(round(o[1], 2) for o in report['obstacles']) == [0.12, 0.38]
    assert report['success'] and report['contact'] is False
    assert report['kind'] in ('candidate', 'naive')
    # the node's default margin: the shipped model's calibration (issue 14), or the configured
    # d*_min when the calibration file was fitted for another checkpoint (issue 19)
    from obb_fabric.cell_geometry import CLEARANCE_THRESHOLD
    from obb_fabric.paths import models_dir
    from obb_fabric_planner.risk import resolve_margin
    _, source = resolve_margin(models_dir() / 'obb_transformer.pt', 'calibrated',
                               CLEARANCE_THRESHOLD)
    expected = 'calibrated: obb_transformer.calibration.json' if source.startswith(
        'calibrated') else 'configured (no calibration: calibration obb_transformer.calibration'
    assert report['margin_source'].startswith(expected)
    assert report['path_length'] <= report['naive_path_length'] + 1e-9
