"""The trials' margin rules on hand-made results (no twin run)."""

import pytest

from obb_fabric.trials import CaseResult, margin_from


def result(predicted, observed):
    return CaseResult('case', 0.0, True, '', [0, 0, 0], 0.6, -1.0, predicted, observed, 0,
                      0.7, -0.9, [])


def test_auto_is_twice_the_largest_spread_and_error_twice_the_rms_error():
    results = [result(0.010, [0.010, 0.014]),        # spread 2 mm, errors 0 and -4 mm
               result(0.020, [0.012, 0.012]),        # spread 0, optimistic by 8 mm
               result(0.0, [])]                      # not executed: ignored
    assert margin_from('auto', results) == pytest.approx(0.004)
    # RMS of (0, -4, 8, 8) mm = sqrt(144 / 4) = 6 mm.
    assert margin_from('error', results) == pytest.approx(0.012)


def test_a_rule_needs_executed_trials_and_a_known_name():
    with pytest.raises(ValueError, match='needs an earlier margin'):
        margin_from('auto', [result(0.0, [])])
    with pytest.raises(ValueError, match='margin rule must be one of'):
        margin_from('median', [result(0.01, [0.01, 0.02])])
