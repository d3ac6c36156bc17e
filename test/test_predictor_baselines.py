import numpy as np
import pytest

from obb_fabric.cell_geometry import AT_REST
from obb_fabric_predictor.baselines import RigidPredictor, at_rest_observation
from obb_fabric_predictor.registry import load_predictor
from obb_fabric_predictor.rollout import WINDOW, WindowedPredictor


def test_at_rest_observation_hangs_under_endpoint():
    s, pv = at_rest_observation([0.35, 0.45, -1.0])
    assert s.shape == (WINDOW, 7) and pv.shape == (WINDOW, 6)
    np.testing.assert_allclose(s[:, :3], np.tile([0.35, 0.45, -1.0] + AT_REST[:3], (WINDOW, 1)))
    np.testing.assert_allclose(s[:, 6], np.pi / 2)
    np.testing.assert_allclose(pv[:, 3:], 0.0)


def test_rigid_translates_last_box_with_endpoint():
    s, pv = at_rest_observation([0.35, 0.45, -1.0])
    s[-1, 6] = 1.0  # the last box wins, whatever it is
    future = np.zeros((2, 3, 6))
    future[0, :, 0] = [0.3, 0.2, 0.1]
    future[1, :, :3] = [0.35, 0.45, -0.9]
    future[..., 1] = 0.45
    future[0, :, 2] = -1.0
    out = load_predictor('rigid').rollout(s, pv, future)
    assert out.shape == (2, 3, 7)
    np.testing.assert_allclose(out[0, :, 0], np.array([0.3, 0.2, 0.1]) + AT_REST[0])
    np.testing.assert_allclose(out[1, :, 2], -0.9 + AT_REST[2])
    np.testing.assert_allclose(out[..., 3:6], np.tile(AT_REST[3:6], (2, 3, 1)))
    np.testing.assert_allclose(out[..., 6], 1.0)


def test_rollout_rejects_bad_shapes():
    s, pv = at_rest_observation([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='future_pv'):
        RigidPredictor().rollout(s, pv, np.zeros((2, 3, 5)))
    with pytest.raises(ValueError, match='observed_pv'):
        RigidPredictor().rollout(s, pv[:2], np.zeros((2, 3, 6)))
    with pytest.raises(ValueError, match='non-finite'):
        RigidPredictor().rollout(s, pv, np.full((1, 3, 6), np.nan))


def test_windowed_rollout_feeds_predictions_forward_and_ends_with_a_short_window():
    calls = []

    def step(past_s, past_pv, next_pv):
        calls.append(len(next_pv[0]))
        return past_s[:, -1:].repeat(len(next_pv[0]), 1) + 1.0  # one more per window

    s, pv = at_rest_observation([0.0, 0.0, 0.0])
    out = WindowedPredictor(step).rollout(s, pv, np.zeros((4, 2 * WINDOW + 1, 6)))
    assert out.shape == (4, 2 * WINDOW + 1, 7)
    np.testing.assert_allclose(out[:, :WINDOW, 0], AT_REST[0] + 1)
    np.testing.assert_allclose(out[:, -1, 0], AT_REST[0] + 3)
    assert calls == [WINDOW, WINDOW, 1]               # the last window is one step long


def test_physics_starts_at_the_observed_box_and_swings_back_against_the_motion():
    from obb_fabric_predictor.bench import candidate_futures
    s, pv = at_rest_observation([0.35, 0.45, -1.0])
    future = candidate_futures(1)
    still = np.concatenate([np.tile(pv[-1], (1, 3, 1))], axis=0)
    out = load_predictor('physics').rollout(s, pv, np.concatenate([future[:, :3], still]))
    # Held still, the settled fabric stays where it was observed.
    np.testing.assert_allclose(out[1], np.tile(s[-1], (3, 1)), atol=2e-3)
    # Moving along -x, its lower edge trails towards +x: theta grows past pi/2.
    moving = load_predictor('physics').rollout(s, pv, future)[0]
    assert np.degrees(moving[:, 6].max() - np.pi / 2) > 10
