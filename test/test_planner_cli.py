"""`obb-fabric plan` and `obb-fabric bench planner` in-process, with the rigid baseline."""

import json

import pytest
from test_planner_doubles import rigid_low_top

from obb_fabric_app.cli import main

LOW_TOP = rigid_low_top()


def run_json(capsys, *args):
    code = main(['plan', '--model', 'rigid', '--json', *args])
    return code, json.loads(capsys.readouterr().out)


def test_plan_json_reports_the_chosen_and_the_naive_path(capsys):
    code, out = run_json(capsys, '--obstacle', f'0.0,0.2,{LOW_TOP}', '--search', 'paper')
    assert code == 0 and out['success'] and out['kind'] == 'candidate'
    assert out['candidates_total'] == 25 and len(out['candidates']) == 25
    chosen = out['candidates'][out['chosen']['index']]
    assert chosen['safe'] and chosen['control'] == out['chosen']['control']
    assert out['chosen']['d_min'] > out['clearance_threshold']
    safe_lengths = [c['path_length'] for c in out['candidates'] if c['safe']]
    assert out['chosen']['path_length'] == min(safe_lengths)
    assert out['chosen']['path_length'] < out['naive']['path_length']


def test_impossible_obstacle_exits_1_with_the_closest(capsys):
    code, out = run_json(capsys, '--obstacle', '0.0,0.1,-1.05', '--clearance', '0.02',
                         '--on-no-safe-candidate', 'fail')
    assert code == 1 and not out['success'] and out['kind'] == 'none'
    assert out['clearance_threshold'] == 0.02
    assert out['chosen']['d_min'] == max(c['d_min'] for c in out['candidates'])


def test_early_stop_json_leaves_the_rest_empty(capsys):
    code, out = run_json(capsys, '--obstacle', f'0.0,0.2,{LOW_TOP}', '--early-stop', '--search',
                         'paper')
    _, full = run_json(capsys, '--obstacle', f'0.0,0.2,{LOW_TOP}', '--search', 'paper')
    assert code == 0 and out['chosen'] == full['chosen']
    assert 0 < sum(c['d_min'] is None for c in out['candidates']) < 25


def test_text_table_and_plot(capsys, tmp_path):
    figure = tmp_path / 'plan.png'
    code = main(['plan', '--model', 'rigid', '--obstacle', f'0.0,0.2,{LOW_TOP}',
                 '--dx', '0.05', '--search', 'paper', '--plot', str(figure)])
    text = capsys.readouterr().out
    assert code == 0
    assert 'naive: lift to z =' in text and 'chosen: p_c =' in text
    assert len([line for line in text.splitlines() if line.strip().endswith(('yes', 'no'))]) \
        == 9 * 5
    assert figure.stat().st_size > 10_000


def test_negative_coordinates_and_several_obstacles_parse(capsys):
    code, out = run_json(capsys, '--obstacle', '-0.05,0.1,-1.35', '--obstacle',
                         '0.18,0.30,-1.345')
    assert code == 0 and out['success'] and out['search'] == 'scene'
    assert out['chosen']['path_length'] <= out['naive']['path_length']
    assert out['naive']['d_min'] is not None


def test_an_obstacle_under_the_fabric_at_the_goal_is_a_one_line_error(capsys):
    code = main(['plan', '--model', 'rigid', '--obstacle', '-0.2,-0.1,-1.34'])
    error = capsys.readouterr().err
    assert code == 1 and 'obstacle 0 (x -200..-100 mm' in error and 'at the goal' in error


def test_3d_tshirt_plan_with_two_boxes(capsys):
    # The sewing machine and a second box near the goal, given as 3D corners.
    code, out = run_json(capsys, '--3d', '--box', '0.05,0.25,-1.65,0.30,0.65,-1.30',
                         '--box', '-0.10,0.30,-1.60,0.0,0.60,-1.37')
    assert code == 0 and out['success'] and out['kind'] == 'candidate'
    assert out['chosen']['d_min'] > out['clearance_threshold']
    assert out['chosen']['path_length'] < out['naive']['path_length']


def test_3d_tshirt_plan(capsys, tmp_path):
    code, out = run_json(capsys, '--3d')
    assert code == 0 and out['candidates_total'] == 225
    assert out['chosen']['path_length'] < out['naive']['path_length']


def test_bench_prints_both_grids(capsys):
    from obb_fabric_planner.bench import bench_planner
    from obb_fabric_predictor.baselines import RigidPredictor
    rows = bench_planner(RigidPredictor(), repeats=1)
    assert [row['candidates'] for row in rows] == [25, 1681]
    assert all(row['batched_s'] > 0 and row['loop_s'] > 0 and row['unpruned_s'] > 0
               for row in rows)


def test_bench_search_prints_every_variant_and_the_fine_reference(capsys):
    from obb_fabric_planner.bench import (
        BENCH_SCENES,
        SEARCH_VARIANTS,
        bench_search,
        print_search_verdict,
    )
    from obb_fabric_predictor.baselines import RigidPredictor
    rows = bench_search(RigidPredictor(), repeats=1)
    assert len(rows) == len(BENCH_SCENES) * len(SEARCH_VARIANTS)
    by = {(row['scene'], row['search']): row for row in rows}
    for scene, _ in BENCH_SCENES:
        every, first = by[scene, 'scene'], by[scene, 'scene-sf']
        # shortest first: the same path from no more candidates evaluated
        assert first['path_length'] == pytest.approx(every['path_length'])
        assert first['evaluated'] <= every['evaluated']
        fine = by[scene, SEARCH_VARIANTS[-1][0]]['fine_path_length']
        if first['kind'] == 'candidate':
            assert first['path_length'] <= fine + 0.002
    print_search_verdict(rows)
    out = capsys.readouterr().out
    assert 'whole plan, scene-sf: median' in out and 'within 2 mm' in out


def test_bench_search_runs_the_variants_asked_for_at_the_margin_given(capsys):
    from obb_fabric_planner.bench import BENCH_SCENES, bench_search, print_search_verdict
    from obb_fabric_predictor.baselines import RigidPredictor
    rows = bench_search(RigidPredictor(), repeats=1, clearance_threshold=0.0,
                        variants=['paper', 'scene-sf'])
    assert [row['search'] for row in rows] == ['paper', 'scene-sf'] * len(BENCH_SCENES)
    assert all(row['cpu_s'] > 0 and row['wall_s'] > 0 for row in rows)
    assert all(row['fine_path_length'] is not None for row in rows[1::2])
    print_search_verdict(rows)
    out = capsys.readouterr().out
    assert 'scene-sf / paper wall time' in out and 'scene / paper' not in out
    with pytest.raises(ValueError, match='unknown variants'):
        bench_search(RigidPredictor(), repeats=1, variants=['fast'])
