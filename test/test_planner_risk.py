"""The risk margin: split-conformal quantile, Clopper-Pearson bound, calibration file, fallback."""

import json
import math

import numpy as np
import pytest

from obb_fabric_planner import risk


def test_rank_is_the_finite_sample_ceiling():
    assert risk.conformal_rank(19, 0.1) == 18          # ceil(20 * 0.9)
    assert risk.conformal_rank(100, 0.05) == 96        # ceil(101 * 0.95) = ceil(95.95)
    assert risk.conformal_rank(999, 0.001) == 999      # the smallest n for alpha = 0.001


def test_too_few_pairs_for_alpha_is_a_clear_error():
    with pytest.raises(risk.CalibrationError, match='998 pairs are too few.*at least 999'):
        risk.conformal_rank(998, 0.001)
    with pytest.raises(risk.CalibrationError, match='alpha'):
        risk.conformal_rank(100, 0.0)
    with pytest.raises(risk.CalibrationError, match='no calibration pairs'):
        risk.conformal_rank(0, 0.1)


def test_margin_is_the_rank_th_smallest_score():
    values = np.random.default_rng(0).permutation(np.arange(1, 101)) * 1e-3
    q, rank = risk.conformal_margin(values, 0.05)
    assert rank == 96 and q == pytest.approx(0.096)


def test_scores_clip_the_observed_penetration():
    s = risk.scores([0.010, 0.020], [-0.004, 0.025])
    np.testing.assert_allclose(s, [0.010, -0.005])
    with pytest.raises(ValueError, match='differ'):
        risk.scores([0.0, 1.0], [0.0])
    with pytest.raises(ValueError, match='finite'):
        risk.scores([np.nan], [0.0])


def test_conformal_coverage_holds_where_the_plain_quantile_does_not():
    # n = 19, alpha = 0.1: rank 18, expected coverage 18/20 = 0.90 for continuous scores; the
    # plain 90% sample quantile covers about 0.86.
    rng = np.random.default_rng(1)
    conformal, plain = [], []
    for _ in range(4000):
        calibration, fresh = rng.normal(size=19), rng.normal()
        conformal.append(fresh <= risk.conformal_margin(calibration, 0.1)[0])
        plain.append(fresh <= np.quantile(calibration, 0.9))
    assert np.mean(conformal) >= 0.885
    assert np.mean(plain) < 0.88


def test_clopper_pearson_known_values():
    assert risk.clopper_pearson_upper(0, 1000) == pytest.approx(0.0029912, abs=1e-7)  # 0.00299
    assert risk.clopper_pearson_upper(0, 20) == pytest.approx(1 - 0.05 ** (1 / 20))
    assert risk.clopper_pearson_upper(1, 100) == pytest.approx(0.04656, abs=1e-5)
    assert risk.clopper_pearson_upper(3, 3) == 1.0
    for n in (1, 7, 240):      # k = 0 in closed form
        assert risk.clopper_pearson_upper(0, n) == pytest.approx(1 - 0.05 ** (1 / n))
    with pytest.raises(ValueError):
        risk.clopper_pearson_upper(5, 3)


def test_calibration_beside_the_model_and_its_fallback(tmp_path):
    model = tmp_path / 'net.pt'
    model.write_bytes(b'')
    warnings = []
    margin, source = risk.resolve_margin(model, 'calibrated', 0.0156, warnings.append)
    assert margin == 0.0156 and source.startswith('configured (no calibration')
    assert 'net.calibration.json' in warnings[0] and '15.6 mm' in warnings[0]

    rng = np.random.default_rng(2)
    predicted = rng.uniform(0, 0.04, 200)
    observed = predicted - rng.normal(0.002, 0.004, 200)
    data = risk.fit(predicted, observed, alpha=0.01, card={'command': 'test'},
                    model_sha256=risk.checkpoint_digest(model))
    assert data['rank'] == 199 and data['n'] == 200
    assert data['margin'] == pytest.approx(np.sort(risk.scores(predicted, observed))[198])
    risk.save_calibration(risk.calibration_path(model), data)
    assert risk.calibration_path(model).name == 'net.calibration.json'
    margin, source = risk.resolve_margin(model, 'calibrated', 0.0156, warnings.append)
    assert margin == pytest.approx(data['margin']) and 'alpha 0.01, n 200' in source
    assert len(warnings) == 1
    assert risk.resolve_margin(model, 0.02, 0.0156) == (0.02, 'explicit')

    risk.calibration_path(model).write_text(json.dumps({'version': 1, 'margin': -1.0,
                                                        'alpha': 0.01, 'n': 1, 'rank': 1}))
    margin, source = risk.resolve_margin(model, 'calibrated', 0.0156, warnings.append)
    assert margin == 0.0156 and 'not >= 0' in warnings[-1]
    margin, _ = risk.resolve_margin('rigid', 'calibrated', 0.0156, warnings.append)
    assert margin == 0.0156 and 'not a checkpoint' in warnings[-1]
    with pytest.raises(ValueError):
        risk.resolve_margin(model, math.inf, 0.0156)


def test_a_pessimistic_model_gets_no_negative_margin():
    data = risk.fit([0.0, 0.01, 0.02], [0.01, 0.02, 0.03], alpha=0.25)
    assert data['quantile'] < 0 and data['margin'] == 0.0


def test_a_calibration_of_another_checkpoint_is_not_used(tmp_path):
    model = tmp_path / 'net.pt'
    model.write_bytes(b'the checkpoint the pairs came from')
    rng = np.random.default_rng(3)
    predicted = rng.uniform(0, 0.04, 200)
    observed = predicted - rng.normal(0.002, 0.004, 200)
    data = risk.fit(predicted, observed, alpha=0.01, model_sha256=risk.checkpoint_digest(model))
    risk.save_calibration(risk.calibration_path(model), data)
    warnings = []
    assert risk.resolve_margin(model, 'calibrated', 0.0156, warnings.append)[0] == (
        pytest.approx(data['margin']))
    assert not warnings

    model.write_bytes(b'a retrained checkpoint')  # the same name, other weights
    margin, source = risk.resolve_margin(model, 'calibrated', 0.0156, warnings.append)
    assert margin == 0.0156 and source.startswith('configured (no calibration')
    assert 'fitted for another checkpoint' in warnings[-1] and '15.6 mm' in warnings[-1]

    unbound = {k: v for k, v in data.items() if k != 'model_sha256'}
    risk.save_calibration(risk.calibration_path(model), unbound)
    margin, _ = risk.resolve_margin(model, 'calibrated', 0.0156, warnings.append)
    assert margin == 0.0156 and 'names no checkpoint' in warnings[-1]



def test_ltt_p_value_is_the_binomial_tail():
    assert risk.ltt_p_value(0, 2995, 0.001) == pytest.approx(0.999 ** 2995)
    assert risk.ltt_p_value(0, 2995, 0.001) < 0.05 < risk.ltt_p_value(0, 2994, 0.001) + 1e-4
    assert risk.ltt_p_value(1, 10, 0.1) == pytest.approx(0.9 ** 10 + 10 * 0.1 * 0.9 ** 9)
    assert risk.ltt_p_value(10, 10, 0.5) == 1.0
    with pytest.raises(ValueError):
        risk.ltt_p_value(3, 2, 0.1)


def test_decision_margin_is_the_smallest_of_the_certified_run():
    # 40 scenes; scores of the plans chosen at each margin [m] (NaN: the naive path, loss 0).
    # alpha 0.1, delta 0.05: k = 0 of 40 gives p = 0.9^40 = 0.015 (certified), k = 1 gives
    # 0.9^40 + 40 * 0.1 * 0.9^39 = 0.080 (not).
    n = 40
    scores = {0.10: np.full(n, np.nan), 0.05: np.full(n, 0.01), 0.03: np.full(n, 0.02),
              0.02: np.r_[0.025, np.full(n - 1, 0.0)], 0.01: np.full(n, 0.0)}
    margin, rows = risk.decision_margin(risk.score_losses(scores), alpha=0.1, delta=0.05)
    assert margin == 0.03
    assert [r['margin'] for r in rows] == [0.10, 0.05, 0.03, 0.02, 0.01]
    assert [r['losses'] for r in rows] == [0, 0, 0, 1, 0]
    assert rows[0]['p_value'] == pytest.approx(0.9 ** 40)
    # 0.01 would pass alone, but the sequence stopped at 0.02: it is not certified
    assert [r['certified'] for r in rows] == [True, True, True, False, False]
    # a score equal to the margin is no loss (a contact needs score >= predicted > margin)
    assert risk.decision_margin(risk.score_losses({0.02: np.full(n, 0.02)}), 0.1)[0] == 0.02
    # the naive path's contact counts where it was sent (NaN score), nowhere else
    losses = risk.score_losses({0.02: np.array([np.nan, np.nan, 0.0])},
                               {0.02: np.array([True, False, True])})
    np.testing.assert_array_equal(losses[0.02], [True, False, False])
    # contacts as the loss: 0 of 40 at 20 mm certified, 2 of 40 at 10 mm not
    contacts = {0.02: np.zeros(n, bool), 0.01: np.r_[True, True, np.zeros(n - 2, bool)]}
    assert risk.decision_margin(contacts, 0.1)[0] == 0.02
    # too few scenes for the risk: nothing is certified
    assert risk.decision_margin({0.05: np.zeros(20, bool)}, 0.1)[0] is None
    with pytest.raises(risk.CalibrationError, match='no calibration scene'):
        risk.decision_margin({0.05: []}, 0.1)
