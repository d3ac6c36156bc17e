"""The scene-derived coarse-to-fine search, the naive fallback and the scene checks."""

import numpy as np
import pytest
from test_planner_doubles import SwingPredictor

from obb_fabric.cell_geometry import AT_REST, GOAL, PAPER_CASES, START
from obb_fabric.clearance import BoxObstacle, clearance
from obb_fabric.obb import obb_corners_3d
from obb_fabric.trajectory import NAIVE_DWELL, LiftMoveLower
from obb_fabric_planner.candidates import grid_candidates
from obb_fabric_planner.planner import (
    NAIVE_CLEARANCE,
    NAIVE_SWING_REACH,
    PlannerSettings,
    naive_transport,
    plan_transport,
)
from obb_fabric_planner.scene_check import REST_TOLERANCE, SceneError, check_obstacles
from obb_fabric_planner.search import (
    COARSE_POINTS,
    X_EDGE,
    naive_rider,
    peak_acceleration,
    plan,
    scene_box,
)
from obb_fabric_predictor.baselines import RigidPredictor, at_rest_observation

REST = at_rest_observation(START, 1)[0][-1]
THRESHOLD = 0.0179
#: Scenes the paper's grid cannot plan: mid-path, near the goal, two obstacles, a higher top.
SCENES = {
    'mid-path': [BoxObstacle(-0.05, 0.10, -1.35)],
    'near the goal': [BoxObstacle(-0.13, -0.05, -1.345)],
    'two': [BoxObstacle(0.18, 0.30, -1.345), BoxObstacle(-0.10, 0.0, -1.335)],
    'higher top': [BoxObstacle(0.0, 0.2, -1.325)],
}


class Sagging(RigidPredictor):
    """The rigid fabric 30 mm lower than observed: the naive path too is predicted unsafe."""

    def rollout(self, observed_s, observed_pv, future_pv, stop=None):
        """Return the rigid rollout, 30 mm lower."""
        boxes = super().rollout(observed_s, observed_pv, future_pv)
        boxes[..., 2] -= 0.03
        return boxes


def box_obstacle(case):
    return BoxObstacle(case.x_min, case.x_max, case.z_max, case.z_floor)


def test_the_scene_box_spans_the_path_and_reaches_above_the_naive_height():
    obstacles = SCENES['higher top']
    box = scene_box(START, GOAL, obstacles, REST, THRESHOLD)
    naive = naive_transport(START, GOAL, obstacles, REST, THRESHOLD)
    assert box.x == pytest.approx((GOAL[0] + X_EDGE, START[0] - X_EDGE))
    assert box.z[0] == START[2] and box.z[1] > naive.height
    # A low obstacle still gets at least the paper's lift range.
    low = scene_box(START, GOAL, [BoxObstacle(0.0, 0.1, -1.6)], REST, THRESHOLD)
    assert low.z[1] == pytest.approx(START[2] + 0.08)


@pytest.mark.parametrize('early_stop', [False, True], ids=['every', 'shortest-first'])
@pytest.mark.parametrize('name', sorted(SCENES))
def test_scene_search_is_within_2_mm_of_a_ten_times_finer_grid(name, early_stop):
    obstacles = SCENES[name]
    predictor = RigidPredictor()
    settings = PlannerSettings(clearance_threshold=THRESHOLD, early_stop=early_stop)
    result = plan(predictor, START, GOAL, obstacles, settings=settings)
    assert result.kind == 'candidate' and result.success
    box = scene_box(START, GOAL, obstacles, REST, THRESHOLD)
    fine = box.grid(10 * (COARSE_POINTS - 1) + 1, 10 * (COARSE_POINTS - 1) + 1)
    fine = fine[peak_acceleration(START, fine, GOAL, settings.control_velocity_x)
                <= settings.max_acceleration]
    reference = plan_transport(predictor, START, GOAL, fine, obstacles, settings=settings)
    assert reference.success
    best = reference.path_lengths[reference.chosen]
    assert result.path_length <= best + 0.002
    # ... with far fewer candidates predicted.
    assert len(result.search.candidates) < len(fine) / 10
    assert result.path_length < result.naive.path_length
    if early_stop:  # the reference's settings evaluate every one: the same plan
        assert result.path_length == pytest.approx(plan(
            predictor, START, GOAL, obstacles,
            settings=PlannerSettings(clearance_threshold=THRESHOLD)).path_length)


def _counting(predictor):
    """Return the predictor and the list of its windows' batch sizes, appended per window."""
    windows, step = [], predictor.step
    predictor.step = lambda *args: (windows.append(len(args[2])), step(*args))[1]
    return predictor, windows


def test_the_naive_path_rides_the_first_predictor_call():
    predictor, windows = _counting(SwingPredictor().windowed())
    settings = PlannerSettings(search='paper')
    obstacles = [box_obstacle(PAPER_CASES[0])]
    result = plan(predictor, START, GOAL, obstacles, settings=settings)
    assert result.kind == 'candidate' and result.path_length < result.naive.path_length
    # 25 candidates and the naive path in one call; a shorter candidate is safe, so the naive
    # path stops with them at their 26 steps (6 windows), not 6 + 10 windows in two calls
    steps = result.search.predicted.shape[1] - 1
    assert windows[0] == 26 and len(windows) == -(-steps // predictor.window) == 6
    ridden = len(windows) * predictor.window     # through the candidates' last window
    assert not result.naive_complete
    assert f'over its first {ridden / 13:.1f} s' in result.message
    known = np.isfinite(result.naive_predicted[:, 0])
    assert known.sum() == ridden + 1 and not known[ridden + 1:].any()
    alone = predictor.rollout(*at_rest_observation(START, predictor.window),
                              naive_rider(result.naive, settings)[2].future_pv[None])[0]
    np.testing.assert_allclose(result.naive_predicted[1:ridden + 1], alone[:ridden])
    assert result.naive_d_min == pytest.approx(
        clearance(result.naive_predicted[None, :ridden + 1], obstacles).d_min[0])
    grid = plan_transport(predictor, START, GOAL, grid_candidates(), obstacles,
                          settings=settings)
    np.testing.assert_allclose(result.search.predicted, grid.predicted)
    # No candidate safe: it goes on alone to its end, in that same call.
    windows.clear()
    high = [BoxObstacle(0.0, 0.1, -1.30)]
    fallback = plan(predictor, START, GOAL, high, settings=settings)
    assert fallback.kind == 'naive' and fallback.naive_complete
    naive_steps = len(fallback.naive_prediction_times) - 1
    assert windows[0] == 26 and len(windows) == -(-naive_steps // predictor.window) > 6
    alone = predictor.rollout(*at_rest_observation(START, predictor.window),
                              naive_rider(fallback.naive, settings)[2].future_pv[None])
    assert fallback.naive_d_min == pytest.approx(clearance(np.concatenate(
        [fallback.naive_predicted[None, :1], alone], axis=1), high).d_min[0])


def test_the_naive_path_waits_for_a_later_call_when_the_first_calls_candidates_fail():
    # Shortest first: the first candidates of case 1 are unsafe; the naive path does not go on
    # alone after them (10 windows of batch 1) but rides the call that finds a safe one.
    predictor, windows = _counting(SwingPredictor().windowed())
    settings = PlannerSettings(search='paper', early_stop=True)
    obstacles = [box_obstacle(PAPER_CASES[0])]
    result = plan(predictor, START, GOAL, obstacles, settings=settings)
    evaluated = int(np.isfinite(result.search.clearance.d_min).sum())
    assert result.kind == 'candidate' and evaluated > 1       # several predictor calls
    assert 1 not in windows                  # never the naive path alone
    assert not result.naive_complete         # it stopped with the safe, shorter candidate
    every = plan(predictor, START, GOAL, obstacles, settings=PlannerSettings(search='paper'))
    assert result.path_length == pytest.approx(every.path_length)
    known = np.isfinite(result.naive_predicted[:, 0])
    alone = predictor.rollout(*at_rest_observation(START, predictor.window),
                              naive_rider(result.naive, settings)[2].future_pv[None])[0]
    np.testing.assert_allclose(result.naive_predicted[1:][known[1:]], alone[known[1:]])


@pytest.mark.parametrize('name', ['near the goal', 'two', 'higher top'])
def test_the_paper_grid_finds_no_plan_in_these_scenes_and_falls_back_to_naive(name):
    result = plan(RigidPredictor(), START, GOAL, SCENES[name],
                  settings=PlannerSettings(clearance_threshold=THRESHOLD, search='paper'))
    assert not result.search.success
    if not result.naive.swing_clear:   # a box within the naive path's swing at the goal
        assert result.kind == 'none' and not result.success
        assert 'swing after the lowering reaches an obstacle' in result.message
        # the closest candidate is the result: predicted in full (the node draws its boxes)
        assert np.isfinite(result.predicted).all() and result.search.clearance.complete.all()
        return
    assert result.kind == 'naive' and result.success
    assert isinstance(result.trajectory, LiftMoveLower)
    assert result.path_length == pytest.approx(result.naive.path_length)
    assert np.isfinite(result.naive_d_min) and result.d_min == result.naive_d_min


def test_the_naive_path_keeps_its_own_clearance_and_its_swing_off_boxes_near_the_goal():
    # Its height is geometric (NAIVE_CLEARANCE), whatever the prediction margin.
    for margin in (0.0, 0.05, 0.10):
        result = plan(RigidPredictor(), START, GOAL, SCENES['higher top'],
                      settings=PlannerSettings(clearance_threshold=margin, search='paper'))
        assert result.naive.height == pytest.approx(
            -1.325 + NAIVE_CLEARANCE + START[2] - obb_corners_3d(REST)[:, 2].min())
    # The fabric at rest at the goal spans x -194..-186 mm: a box whose near face is closer
    # than NAIVE_SWING_REACH is in the swing; one as close but below the fabric is not.
    near = GOAL[0] + 0.064 + NAIVE_SWING_REACH
    assert not naive_transport(START, GOAL, [BoxObstacle(near - 0.01, near + 0.1, -1.35)],
                               REST).swing_clear
    assert naive_transport(START, GOAL, [BoxObstacle(near + 0.01, near + 0.1, -1.35)],
                           REST).swing_clear
    assert naive_transport(START, GOAL, [BoxObstacle(near - 0.01, near + 0.1, -1.42)],
                           REST).swing_clear


def test_no_safe_candidate_fallbacks():
    obstacles = [BoxObstacle(0.0, 0.1, -1.30)]      # needs more lift than the search box has
    settings = PlannerSettings(clearance_threshold=THRESHOLD, search='paper')
    naive = plan(RigidPredictor(), START, GOAL, obstacles, settings=settings)
    assert naive.kind == 'naive' and naive.success
    failed = plan(RigidPredictor(), START, GOAL, obstacles,
                  settings=PlannerSettings(clearance_threshold=THRESHOLD, search='paper',
                                           on_no_safe_candidate='fail'))
    assert failed.kind == 'none' and not failed.success
    assert failed.d_min == pytest.approx(np.nanmax(failed.search.clearance.d_min))
    checked = plan(Sagging(), START, GOAL, obstacles,
                   settings=PlannerSettings(clearance_threshold=THRESHOLD, search='paper',
                                            on_no_safe_candidate='naive_checked'))
    assert checked.kind == 'naive' and not checked.success
    assert 'NOT predicted safe' in checked.message
    with pytest.raises(ValueError, match='on_no_safe_candidate'):
        plan(RigidPredictor(), START, GOAL, obstacles,
             settings=PlannerSettings(on_no_safe_candidate='maybe'))


@pytest.mark.parametrize('name', sorted(SCENES))
def test_a_swinging_fabric_gets_a_plan_never_longer_than_naive(name):
    predictor = SwingPredictor().windowed()
    result = plan(predictor, START, GOAL, SCENES[name],
                  settings=PlannerSettings(clearance_threshold=THRESHOLD))
    # no safe candidate and a box within the naive path's swing: nothing is sent
    assert result.success or (result.kind == 'none' and not result.naive.swing_clear)
    assert result.path_length <= result.naive.path_length + 1e-9
    assert result.d_min > THRESHOLD or result.kind in ('naive', 'none')
    assert np.isfinite(result.naive_d_min)


@pytest.mark.parametrize('case', PAPER_CASES[:4], ids=lambda c: c.name)
def test_paper_mode_chooses_what_the_paper_grid_chooses(case):
    predictor = SwingPredictor().windowed()
    settings = PlannerSettings(search='paper')
    result = plan(predictor, START, GOAL, [box_obstacle(case)], settings=settings)
    grid = plan_transport(predictor, START, GOAL, grid_candidates(), [box_obstacle(case)],
                          settings=settings)
    assert result.kind == 'candidate'
    np.testing.assert_allclose(result.trajectory.control, grid.trajectory.control)


def test_lift_move_lower_timing_and_samples():
    naive = naive_transport(START, GOAL, SCENES['higher top'], REST, THRESHOLD)
    trajectory = naive.trajectory()
    times, positions, velocities, accelerations = trajectory.sample_uniform(1000.0)
    np.testing.assert_allclose(positions[[0, -1]], [START, GOAL], atol=1e-12)
    np.testing.assert_allclose(velocities[[0, -1]], 0.0, atol=1e-12)
    assert positions[:, 2].max() == pytest.approx(naive.height)
    # It holds still above the goal before lowering.
    above = np.flatnonzero(np.all(np.abs(positions - naive.waypoints[2]) < 1e-9, axis=1))
    assert times[above[-1]] - times[above[0]] == pytest.approx(NAIVE_DWELL, abs=2e-3)
    assert np.linalg.norm(velocities, axis=1).max() <= 0.8 + 1e-6
    assert np.linalg.norm(accelerations, axis=1).max() <= 2.0 + 1e-3
    np.testing.assert_allclose(np.gradient(positions, times, axis=0), velocities, atol=2e-3)
    polyline = np.linalg.norm(np.diff(positions, axis=0), axis=1).sum()
    assert trajectory.path_length() == pytest.approx(polyline, abs=1e-4)
    assert trajectory.path_length() == pytest.approx(naive.path_length)


def test_scene_checks_name_the_obstacle():
    with pytest.raises(SceneError, match=r'obstacle 1 .*at rest at the goal'):
        check_obstacles([BoxObstacle(0.0, 0.1, -1.35), BoxObstacle(-0.25, -0.1, -1.34)],
                        START, GOAL, REST)
    with pytest.raises(SceneError, match=r'obstacle 0 .*at rest at the start'):
        check_obstacles([BoxObstacle(0.3, 0.5, -1.38)], START, GOAL, REST)
    with pytest.raises(SceneError, match=r'obstacle 0 .* 10\.0 mm from the fabric .* at the goal, '
                                         r'within the perception tolerance 17\.9 mm'):
        check_obstacles([BoxObstacle(-0.176, -0.1, -1.35)], START, GOAL, REST, THRESHOLD)
    with pytest.raises(SceneError, match=r'obstacle 0 \(x 4000\.\.4100 mm.*outside the workspace'):
        check_obstacles([BoxObstacle(4.0, 4.1, -1.35)], START, GOAL, REST)
    with pytest.raises(SceneError, match='outside the workspace'):
        check_obstacles([BoxObstacle(0.0, 0.1, 0.5)], START, GOAL, REST)
    # A box inside another, and a duplicate, are dropped; overlapping ones are kept.
    big, inner = BoxObstacle(0.0, 0.2, -1.35), BoxObstacle(0.05, 0.1, -1.36)
    overlap = BoxObstacle(0.15, 0.25, -1.34)
    assert check_obstacles([big, inner, overlap, big], START, GOAL, REST) == [big, overlap]


def test_scene_check_at_rest_uses_the_perception_tolerance_not_the_margin():
    # Issue 14: a box 25 mm from the fabric at rest at the goal is outside the default
    # tolerance (20 mm) and is planned, whatever d*_min the plan then uses (here it would be
    # 28.9 mm, the size of the v2 fit that refused the paper's case 1); 15 mm is refused.
    near = BoxObstacle(-0.161, -0.1, -1.35)
    distance = clearance(_at_goal(REST)[None, None], [near]).d_min[0]
    assert REST_TOLERANCE < distance < 0.0289
    assert check_obstacles([near], START, GOAL, REST) == [near]
    closer = BoxObstacle(-0.171, -0.1, -1.35)
    assert 0.0 < clearance(_at_goal(REST)[None, None], [closer]).d_min[0] < REST_TOLERANCE
    with pytest.raises(SceneError, match='within the perception tolerance 20.0 mm'):
        check_obstacles([closer], START, GOAL, REST)


def _at_goal(rest):
    box = np.array(rest, dtype=float)
    box[:3] += np.asarray(GOAL) - np.asarray(START)
    return box


def test_overlapping_obstacles_plan_like_their_union():
    # Two overlapping boxes of one height are the same scene as the box they cover.
    union = [BoxObstacle(-0.05, 0.15, -1.35)]
    parts = [BoxObstacle(-0.05, 0.08, -1.35), BoxObstacle(0.02, 0.15, -1.35)]
    settings = PlannerSettings(clearance_threshold=THRESHOLD)
    a = plan(RigidPredictor(), START, GOAL, union, settings=settings)
    b = plan(RigidPredictor(), START, GOAL, check_obstacles(parts, START, GOAL, REST),
             settings=settings)
    np.testing.assert_allclose(a.trajectory.control, b.trajectory.control)
    assert a.d_min == pytest.approx(b.d_min)


def test_at_rest_box_is_the_default_observation():
    assert REST[:3] == pytest.approx(START + AT_REST[:3])
