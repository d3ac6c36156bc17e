"""Calibration pairs from the twin: scenes, candidate picking, resumable output, the fit."""

import hashlib
import json

import numpy as np
import pytest

from obb_fabric.cell_geometry import START
from obb_fabric_app import calibration
from obb_fabric_app.cli import main
from obb_fabric_planner import risk


def test_scenes_cover_fabrics_placements_and_the_whole_path():
    scenes = [calibration.draw_scene(s) for s in range(200)]
    assert {s['fabric'] for s in scenes} == set(calibration.FABRICS)
    placements = [str(c) for c in calibration._placements()]
    assert sum(str(s['case']) in placements for s in scenes) > 20
    boxes = [s['case'] for s in scenes if str(s['case']) not in placements]
    two = [b for b in boxes if isinstance(b, list)]
    assert two and all(len(b) == 2 for b in two)
    x_min = [float(b.split(',')[0]) for c in boxes for b in ([c] if isinstance(c, str) else c)]
    assert min(x_min) < -0.1 and max(x_min) > 0.2
    assert calibration.draw_scene(7) == calibration.draw_scene(7)


def test_candidates_are_the_chosen_plans_then_spread_over_the_predicted_d_min():
    predicted = np.array([-0.02, 0.0, 0.001, 0.002, 0.003, 0.01, 0.02, 0.03, 0.12, np.nan])
    # the plans first (any predicted d_min, duplicates once), then spread over d_min >= 0
    assert calibration.pick_candidates(predicted, [8, 3, 8], 2) == [8, 3]
    picked = calibration.pick_candidates(predicted, [8], 4)
    assert picked[0] == 8 and len(picked) == 4 and len(set(picked)) == 4
    assert all(predicted[i] >= 0 for i in picked)
    assert calibration.pick_candidates(predicted, [], 3) == [1, 5, 8]
    # a high predicted clearance is executed too (the straight path's error, issue 14)
    assert 8 in calibration.pick_candidates(predicted, [], 3)
    assert calibration.pick_candidates(np.array([-0.1, np.nan]), [], 3) == []
    assert calibration.pick_candidates(predicted, [2], 0) == []


def test_collect_is_resumable_and_fit_writes_the_calibration(tmp_path, capsys):
    out = tmp_path / 'pairs.jsonl'
    seed = next(s for s in range(100) if calibration.draw_scene(s)['fabric'] == 'A'
                and isinstance(calibration.draw_scene(s)['case'], str))
    out.write_text('{"seed": 99999, "pairs": [')            # a line cut by an interrupt
    assert calibration.done_seeds(out) == set()
    # the cheaper 'v1' twin: what is checked here does not depend on the physics
    calibration.collect(out, [seed], 'rigid', per_scene=2, workers=1, progress=False,
                        physics='v1')
    lines = out.read_text().splitlines()
    record = json.loads(lines[-1])
    assert record['seed'] == seed and calibration.done_seeds(out) == {seed}
    assert record['physics'] == 'v1' and record['model_sha256'] is None
    assert calibration.collect(out, [seed], 'rigid', per_scene=2, workers=1,
                               progress=False, physics='v1') == 0
    assert out.read_text().splitlines() == lines
    with pytest.raises(ValueError, match="physics \\['v1'\\], not v2"):
        calibration.collect(out, [seed + 1], 'rigid', workers=1, progress=False, physics='v2')
    assert out.read_text().splitlines() == lines
    assert record['margins'] == list(calibration.MARGINS)
    for pair in record['pairs']:
        assert pair['predicted'] >= 0 and np.isfinite(pair['observed'])
        assert pair['chosen'] == bool(pair['chosen_at'])
        assert set(pair['chosen_at']) <= set(calibration.MARGINS)
        assert pair['straight'] == (abs(pair['control'][2] - START[2]) < 1e-3)
        assert 0.0 < pair['t_min'] <= 3.0
    assert any(pair['chosen'] for pair in record['pairs'])
    # every margin sent either an executed candidate or an executed naive path, not both
    candidate_margins = {m for pair in record['pairs'] for m in pair['chosen_at']}
    naive_margins = [m for naive in record['naive'] for m in naive['chosen_at']]
    assert candidate_margins.isdisjoint(naive_margins)
    assert candidate_margins | set(naive_margins) == set(calibration.MARGINS)
    assert len(naive_margins) == len(set(naive_margins))
    for naive in record['naive']:
        assert np.isfinite(naive['observed']) and naive['path_length'] > 0.6

    # the fit on known pairs: scores 0, 1, ..., 19 mm, alpha 0.1 -> rank 19 -> 18 mm
    with open(out, 'a') as f:
        f.write(json.dumps({'seed': 1, 'fabric': 'B', 'margin': 0.0, 'pairs': [
            {'predicted': 0.02 + k * 1e-3, 'observed': 0.02, 'contact': False,
             'chosen': False} for k in range(19)]}) + '\n')
    model = tmp_path / 'm.pt'
    model.write_bytes(b'')
    record_pairs = [p for p in record['pairs'] if p['predicted'] >= 0]
    n = 19 + len(record_pairs)
    alpha = 0.1
    assert main(['calibrate', 'fit', str(out), '--rule', 'pairs', '--alpha', str(alpha),
                 '--model', str(model)]) == 0
    data = risk.load_calibration(risk.calibration_path(model))
    assert data['n'] == n and data['rank'] == risk.conformal_rank(n, alpha)
    assert data['card']['command'].startswith('obb-fabric ') and data['card']['pairs'] == n
    assert 'fabric B' in data['card']['groups']
    assert main(['calibrate', 'fit', str(out), '--rule', 'pairs', '--model', str(model)]) == 1
    assert 'too few' in capsys.readouterr().err
    # conditioned on fabric B: its 19 pairs only, rank 18 of 19 at alpha 0.1 -> 17 mm
    assert main(['calibrate', 'fit', str(out), '--rule', 'pairs', '--alpha', '0.1', '--fabric',
                 'B', '--model', str(model)]) == 0
    data = risk.load_calibration(risk.calibration_path(model))
    assert data['n'] == 19 and data['margin'] == pytest.approx(0.017)
    assert data['card']['fabric'] == 'B' and 'fabric B' in data['card']['groups']


def _pairs_file(path, records):
    path.write_text(''.join(json.dumps({'fabric': 'A', 'margin': 0.0, 'pairs': [
        {'predicted': 0.02, 'observed': 0.01, 'contact': False, 'chosen': False}] * 10, **r})
        + '\n' for r in records))
    return path


def test_fit_refuses_pairs_of_two_twins_or_of_another_checkpoint(tmp_path, capsys):
    model = tmp_path / 'm.pt'
    model.write_bytes(b'the checkpoint')
    digest = risk.checkpoint_digest(model)
    fit = ['calibrate', 'fit', '--rule', 'pairs', '--alpha', '0.1', '--model', str(model)]
    mixed = _pairs_file(tmp_path / 'mixed.jsonl', [
        {'seed': 1, 'physics': 'v1', 'model_sha256': digest},
        {'seed': 2, 'physics': 'v2', 'model_sha256': digest}])
    assert main([*fit, str(mixed)]) == 1
    assert 'several twin physics' in capsys.readouterr().err
    other = _pairs_file(tmp_path / 'other.jsonl', [
        {'seed': 1, 'physics': 'v2', 'model_sha256': digest},
        {'seed': 2, 'physics': 'v2', 'model_sha256': 'f' * 64}])
    assert main([*fit, str(other)]) == 1
    assert 'another checkpoint (sha256 ffffffffffff' in capsys.readouterr().err
    good = _pairs_file(tmp_path / 'good.jsonl', [
        {'seed': 1, 'physics': 'v2', 'model_sha256': digest},
        {'seed': 2, 'physics': 'v2', 'model_sha256': digest}])
    assert main([*fit, str(good)]) == 0
    data = risk.load_calibration(risk.calibration_path(model))
    assert data['model_sha256'] == digest and data['card']['physics'] == 'v2'
    assert data['margin'] == pytest.approx(0.01)


def test_collision_summary_counts_and_bounds():
    from obb_fabric_app.trials import collision_summary
    rows = [{'margin': 0.01, 'trials': 500, 'collisions': 0, 'planned': True,
             'path_length': 0.6, 'kind': 'candidate'},
            {'margin': 0.01, 'trials': 500, 'collisions': 0, 'planned': True,
             'path_length': 0.8, 'kind': 'naive'},
            {'margin': 0.02, 'trials': 100, 'collisions': 1, 'planned': True,
             'path_length': 0.7, 'kind': 'candidate'}]
    a, b = collision_summary(rows, [0.01, 0.02], ['calibrated', 'auto'])
    assert a['executions'] == 1000 and a['upper_95'] == pytest.approx(0.0029912, abs=1e-7)
    assert a['mean_path_length'] == pytest.approx(0.7) and a['naive'] == 1
    assert b['rate'] == 0.01 and b['upper_95'] == pytest.approx(0.04656, abs=1e-5)


DIGEST = hashlib.sha256(b'net').hexdigest()


def _scene(seed, plans):
    """Return a collected scene whose plan per margin has the (predicted, observed) [m]."""
    pairs = [{'predicted': pred, 'observed': obs, 'contact': obs <= 0, 'chosen': True,
              'chosen_at': [m], 'straight': True} for m, (pred, obs) in plans.items()]
    return {'seed': seed, 'fabric': 'A', 'physics': 'v2', 'model_sha256': DIGEST,
            'margins': [0.0, 0.02, 0.05], 'pairs': pairs}


def test_decision_fit_on_known_scenes(tmp_path, capsys):
    # 40 scenes; at 50 mm every scene sends the naive path, at 20 mm the plans score 10 mm
    # (pred 30, obs 20), at 0 mm one plan touches (pred 5, obs -1: score 5 mm > 0).
    out = tmp_path / 'pairs.jsonl'
    scenes = [_scene(k, {0.02: (0.03, 0.02), 0.0: (0.005, -0.001 if k == 0 else 0.004)})
              for k in range(40)]
    out.write_text(''.join(json.dumps(s) + '\n' for s in scenes)
                   + json.dumps({'seed': 99, 'fabric': 'A', 'skipped': 'refused'}) + '\n')
    chosen, touched, seeds = calibration.decision_scores([out])
    assert touched[0.0].sum() == 1 and not touched[0.02].any() and not touched[0.05].any()
    # a naive path sent at 50 mm that touched is a loss there (the same scenes, one naive
    # contact): 50 mm is then not certified at alpha 0.1 (p = 0.080), so nothing is
    scenes[5]['naive'] = [{'chosen_at': [0.05], 'predicted': -0.01, 'observed': -0.002,
                           'contact': True}]
    touching = tmp_path / 'naive.jsonl'
    touching.write_text(''.join(json.dumps(s) + '\n' for s in scenes))
    assert calibration.decision_scores([touching])[1][0.05].sum() == 1
    with pytest.raises(risk.CalibrationError, match='no margin certified'):
        calibration.fit_decision([touching], 0.1, {})
    assert sorted(chosen) == [0.0, 0.02, 0.05] and len(seeds) == 40
    assert np.isnan(chosen[0.05]).all()
    np.testing.assert_allclose(chosen[0.02], 0.01)
    model = tmp_path / 'm.pt'
    model.write_bytes(b'net')
    assert main(['calibrate', 'fit', str(out), '--alpha', '0.1', '--model', str(model)]) == 0
    data = risk.load_calibration(risk.calibration_path(model))
    assert data['rule'] == 'learn-then-test' and data['n'] == 40
    assert data['margin'] == pytest.approx(0.02)       # 0 mm fails: 1 loss in 40, p = 0.080
    assert [r['certified'] for r in data['table']] == [True, True, False]
    assert data['model_sha256'] == risk.checkpoint_digest(model)
    margin, source = risk.resolve_margin(model, 'calibrated', 0.0156)
    assert margin == pytest.approx(0.02)
    assert source == ('calibrated: m.calibration.json (learn-then-test, alpha 0.1, delta 0.05, '
                      '40 scenes)')
    assert data['loss'] == 'contact' and data['table'][-1]['losses'] == 1
    # the stricter loss: every plan at 0 mm was optimistic (score > 0), none at 20 mm by 20 mm
    assert main(['calibrate', 'fit', str(out), '--alpha', '0.1', '--loss', 'score', '--model',
                 str(model)]) == 0
    data = risk.load_calibration(risk.calibration_path(model))
    assert data['margin'] == pytest.approx(0.02) and data['table'][-1]['losses'] == 40
    # alpha 0.01 needs 299 loss-free scenes: a clear error, no file written over
    assert main(['calibrate', 'fit', str(out), '--alpha', '0.01', '--model', str(model),
                 '--out', str(tmp_path / 'x.json')]) == 1
    assert 'needs no loss in at least 299 scenes' in capsys.readouterr().err
    assert not (tmp_path / 'x.json').exists()
    # scenes predicted by another checkpoint than the model's are refused
    other = tmp_path / 'other.pt'
    other.write_bytes(b'another net')
    assert main(['calibrate', 'fit', str(out), '--alpha', '0.1', '--model', str(other),
                 '--out', str(tmp_path / 'x.json')]) == 1
    assert 'another checkpoint' in capsys.readouterr().err
    assert not (tmp_path / 'x.json').exists()
