"""The candidate-set figures on known data: the score, and the planner's d_min per candidate."""

import numpy as np
import pytest

from obb_fabric.cell_geometry import AT_REST, START
from obb_fabric_app import candidate_set
from obb_fabric_planner.candidates import grid_candidates
from obb_fabric_predictor.baselines import at_rest_observation
from obb_fabric_predictor.registry import load_predictor


def test_score_of_known_errors():
    predicted = np.array([0.030, 0.010, -0.005, 0.020, 0.200])
    observed = np.array([0.020, 0.000, -0.004, 0.000, 0.100])  # the last is far: left out
    contact = np.array([False, True, True, True, False])
    out = candidate_set.score(predicted, observed, contact, threshold=0.0156, near=0.06)
    errors = np.array([0.010, 0.010, 0.0, 0.020])              # negative values count as 0
    assert out['near'] == 4 and out['contacts'] == 3
    np.testing.assert_allclose(out['rms_mm'], 1000 * np.sqrt(np.mean(errors**2)))
    np.testing.assert_allclose(out['bias_mm'], 1000 * errors.mean())
    assert out['unsafe_cleared'] == 1                           # touched, predicted 20 mm
    with pytest.raises(ValueError, match='no candidate'):
        candidate_set.score(predicted, observed + 1.0, contact, 0.0156)


def test_planner_d_min_of_a_rigid_box_over_a_low_obstacle():
    # An obstacle under the whole transport, its top 1.5 m down: the rigid box's lowest
    # point is its bottom edge at the start and goal heights (every candidate rises between).
    observed_s, observed_pv = at_rest_observation(START)
    z_max = -1.5
    data = {'seed': np.array([0]), 'controls': grid_candidates(),
            'detected': np.array([[-0.5, 0.6, z_max]]),
            'observed_s': observed_s[None], 'observed_pv': observed_pv[None]}
    predicted = candidate_set.predicted_d_min(load_predictor('rigid'), data, 0.0156)
    assert predicted.shape == (1, 25)
    bottom = START[2] + AT_REST[2] - 0.5 * AT_REST[3]
    np.testing.assert_allclose(predicted, bottom - z_max, atol=1e-9)


def test_scenes_are_seeded_and_in_range():
    assert candidate_set.draw_scene(7) == candidate_set.draw_scene(7)
    assert candidate_set.draw_scene(7) != candidate_set.draw_scene(8)
    x_min, x_max, z_max = map(float, candidate_set.draw_scene(7).split(','))
    assert candidate_set.SCENE_X_MIN[0] <= x_min <= candidate_set.SCENE_X_MIN[1]
    assert candidate_set.SCENE_WIDTH[0] <= x_max - x_min <= candidate_set.SCENE_WIDTH[1]
    assert candidate_set.SCENE_Z_MAX[0] <= z_max <= candidate_set.SCENE_Z_MAX[1]
    (x_range, width, tops) = candidate_set.SCENE_RANGES['v2']
    x_min, x_max, z_max = map(float, candidate_set.draw_scene(7, 'v2').split(','))
    assert x_range[0] <= x_min <= x_range[1] and width[0] <= x_max - x_min <= width[1]
    assert tops[0] <= z_max <= tops[1]
    with pytest.raises(ValueError, match='scene ranges'):
        candidate_set.draw_scene(7, 'v3')


def _scene_set(seed, physics='v2'):
    return {'seed': np.array([seed]), 'obstacle': np.zeros((1, 3)), 'detected': np.zeros((1, 3)),
            'observed_s': np.zeros((1, 5, 7)), 'observed_pv': np.zeros((1, 5, 6)),
            'd_min': np.full((1, 25), 0.01 * seed), 'contact': np.zeros((1, 25), bool),
            'controls': grid_candidates(), 'fabric': np.asarray('A'),
            'physics': np.asarray(physics)}


def test_sets_built_alike_load_as_one(tmp_path):
    paths = [candidate_set.save(tmp_path / f'{s}.npz', _scene_set(s)) for s in (1, 2)]
    data = candidate_set.load(*paths)
    assert data['seed'].tolist() == [1, 2] and data['d_min'].shape == (2, 25)
    np.testing.assert_allclose(data['d_min'][:, 0], [0.01, 0.02])
    assert str(data['physics']) == 'v2'
    other = candidate_set.save(tmp_path / 'v1.npz', _scene_set(3, physics='v1'))
    with pytest.raises(ValueError, match='physics'):
        candidate_set.load(paths[0], other)
    with pytest.raises(ValueError, match='twice'):
        candidate_set.load(paths[0], paths[0])
    assert str(data['ranges']) == 'paper'               # sets written before 'ranges' was kept
    taller = candidate_set.save(tmp_path / 'v2.npz', {**_scene_set(4), 'ranges': np.asarray('v2')})
    with pytest.raises(ValueError, match='ranges'):
        candidate_set.load(paths[0], taller)
