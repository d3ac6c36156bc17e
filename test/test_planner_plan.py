"""Candidate grids, planning over Table III's obstacles, clean failure, naive baseline, 3D."""

import numpy as np
import pytest
from test_planner_doubles import SwingPredictor

from obb_fabric.cell_geometry import (
    AT_REST,
    CLEARANCE_THRESHOLD,
    FABRIC_ATTACH_OFFSET,
    GOAL,
    PAPER_CASES,
    START,
    TSHIRT_SCENARIO,
)
from obb_fabric.clearance import BoxObstacle
from obb_fabric.obb import obb_corners_3d
from obb_fabric_planner.candidates import (
    SearchAreaError,
    box_candidates,
    grid_candidates,
)
from obb_fabric_planner.planner import PlannerSettings, naive_transport, plan_transport
from obb_fabric_predictor.baselines import RigidPredictor, at_rest_observation


def case_obstacle(case):
    return BoxObstacle(case.x_min, case.x_max, case.z_max, case.z_floor)


def rest_box_at_start():
    box = AT_REST.copy()
    box[:3] += START
    return box


def test_paper_grid_has_25_candidates_over_abcd():
    controls = grid_candidates()
    assert controls.shape == (25, 3)
    np.testing.assert_allclose(np.unique(controls[:, 0]), [-0.15, -0.05, 0.05, 0.15, 0.25])
    np.testing.assert_allclose(np.unique(controls[:, 2]), [-1.0, -0.98, -0.96, -0.94, -0.92])
    np.testing.assert_allclose(controls[:, 1], START[1])


def test_ten_times_finer_grid():
    assert grid_candidates(dx=0.01, dz=0.002).shape == (41 * 41, 3)


@pytest.mark.parametrize(('kwargs', 'constraint'), [
    ({'x_range': (-0.15, 0.40)}, 'eq10a'),
    ({'x_range': (-0.30, 0.25)}, 'eq10a'),
    ({'z_max': -1.02}, 'eq10b'),
])
def test_search_area_violations(kwargs, constraint):
    with pytest.raises(SearchAreaError, match=constraint):
        grid_candidates(**kwargs)


@pytest.mark.parametrize('case', PAPER_CASES, ids=lambda case: case.name)
def test_plan_over_table_iii_is_safe_and_shorter_than_naive(case):
    obstacles = [case_obstacle(case)]
    plan = plan_transport(SwingPredictor(), START, GOAL, grid_candidates(), obstacles)
    assert plan.success, plan.message
    assert plan.d_min > CLEARANCE_THRESHOLD
    # The problem is the paper's: the straight candidates (p_c^z = p_s^z) are unsafe, and some
    # but not all candidates are safe.
    straight = plan.candidates.control[:, 2] == START[2]
    assert not np.any(plan.safe[straight])
    assert 0 < plan.safe.sum() < 25
    assert plan.path_lengths[plan.chosen] == pytest.approx(plan.path_lengths[plan.safe].min())
    naive = naive_transport(START, GOAL, obstacles, rest_box_at_start())
    assert plan.path_lengths[plan.chosen] < naive.path_length
    assert plan.max_heights[plan.chosen] < naive.height


def test_impossible_obstacle_fails_cleanly_with_the_closest_candidate():
    wall = [BoxObstacle(x_min=0.0, x_max=0.1, z_max=-1.05)]
    plan = plan_transport(SwingPredictor(), START, GOAL, grid_candidates(), wall)
    assert not plan.success
    assert 'no candidate' in plan.message
    assert not plan.safe.any()
    assert plan.chosen == int(np.argmax(plan.clearance.d_min))
    assert plan.d_min <= CLEARANCE_THRESHOLD


def hang_below_endpoint():
    """Depth of the at-rest fabric's lowest corner below the endpoint [m]."""
    return START[2] - obb_corners_3d(rest_box_at_start())[:, 2].min()


def test_rigid_baseline_depth_of_the_straight_path():
    # The rigid fabric hangs still: the straight path dips 15 mm into an obstacle whose top is
    # 15 mm above the fabric's lowest corner.
    low = [BoxObstacle(x_min=0.1746, x_max=0.3821, z_max=START[2] - hang_below_endpoint() + 0.015)]
    plan = plan_transport(RigidPredictor(), START, GOAL, [[0.05, START[1], START[2]]], low)
    assert plan.clearance.d_min[0] == pytest.approx(-0.015, abs=1e-9)
    assert not plan.success


def test_per_candidate_loop_equals_batch_and_reports_progress():
    obstacles = [case_obstacle(PAPER_CASES[0])]
    calls = []
    batch = plan_transport(SwingPredictor(), START, GOAL, grid_candidates(), obstacles)
    loop = plan_transport(SwingPredictor(), START, GOAL, grid_candidates(), obstacles,
                          settings=PlannerSettings(batch_size=1),
                          progress=lambda done, total: calls.append((done, total)))
    np.testing.assert_allclose(loop.clearance.d_min, batch.clearance.d_min)
    assert loop.chosen == batch.chosen
    assert calls[0] == (1, 25) and calls[-1] == (25, 25) and len(calls) == 25


def test_prediction_covers_the_trajectory_and_the_settle_time():
    plan = plan_transport(RigidPredictor(), START, GOAL, grid_candidates(), [])
    assert plan.success and np.isinf(plan.d_min)
    assert plan.prediction_times[0] == 0.0
    assert plan.prediction_times[-1] >= plan.candidates.duration + plan.settings.settle_time
    np.testing.assert_allclose(np.diff(plan.prediction_times), 1 / 13)
    assert plan.predicted.shape == (25, len(plan.prediction_times), 7)
    # Without obstacles the shortest path is the straight line.
    assert plan.path_lengths[plan.chosen] == pytest.approx(0.6)


def test_naive_baseline_height_and_length():
    fig10 = [case_obstacle(PAPER_CASES[4])]
    naive = naive_transport(START, GOAL, fig10, rest_box_at_start())
    assert naive.height == pytest.approx(-1.3481 + CLEARANCE_THRESHOLD + hang_below_endpoint())
    assert naive.path_length == pytest.approx(2 * (naive.height - START[2]) + 0.6)


def test_3d_tshirt_scenario_plans_with_a_pluggable_predictor():
    scenario = TSHIRT_SCENARIO
    controls = box_candidates(scenario.start, scenario.goal, scenario.search, scenario.steps)
    assert controls.shape == (5 * 5 * 9, 3)
    rest = scenario.rest_box()
    assert rest[3] == 0.45
    assert rest[2] == pytest.approx(-0.88 + FABRIC_ATTACH_OFFSET[2] - 0.225)
    observed = at_rest_observation(scenario.start, 1, rest - np.r_[scenario.start, np.zeros(4)])
    obstacles = [BoxObstacle.from_corners(b.min_corner, b.max_corner) for b in scenario.obstacles]
    plan = plan_transport(RigidPredictor(), scenario.start, scenario.goal, controls, obstacles,
                          observed=observed, settings=PlannerSettings(planar=False))
    assert plan.success, plan.message
    lowest = plan.candidates.control[:, 2] == scenario.start[2]
    assert np.all(plan.clearance.collides[lowest])
    assert plan.d_min > CLEARANCE_THRESHOLD
    naive = naive_transport(scenario.start, scenario.goal, obstacles, observed[0][-1])
    assert plan.path_lengths[plan.chosen] < naive.path_length
    # The shortest safe path turns in y halfway, like the paper's p_c^y = 0.35 m.
    assert plan.trajectory.control[1] == pytest.approx(0.35)


@pytest.mark.parametrize('case', PAPER_CASES, ids=lambda case: case.name)
def test_early_stop_gives_the_same_plan_with_fewer_predictions(case):
    obstacles = [case_obstacle(case)]
    full = plan_transport(SwingPredictor(), START, GOAL, grid_candidates(), obstacles)
    calls = []
    lazy = plan_transport(SwingPredictor(), START, GOAL, grid_candidates(), obstacles,
                          settings=PlannerSettings(early_stop=True),
                          progress=lambda done, total: calls.append(done))
    assert lazy.success and lazy.chosen == full.chosen
    assert lazy.d_min == full.d_min
    evaluated = ~np.isnan(lazy.clearance.d_min)
    assert evaluated.sum() == calls[-1] < 25
    np.testing.assert_array_equal(lazy.clearance.d_min[evaluated], full.clearance.d_min[evaluated])
    assert all(row['d_min'] is None for row in lazy.table() if not evaluated[row['index']])


def test_early_stop_without_a_safe_candidate_evaluates_all():
    wall = [BoxObstacle(x_min=0.0, x_max=0.1, z_max=-1.05)]
    plan = plan_transport(SwingPredictor(), START, GOAL, grid_candidates(), wall,
                          settings=PlannerSettings(early_stop=True))
    assert not plan.success and not np.isnan(plan.clearance.d_min).any()


@pytest.mark.parametrize('case', PAPER_CASES, ids=lambda case: case.name)
def test_pruning_gives_the_same_plan_with_fewer_predictions(case):
    obstacles = [case_obstacle(case)]
    swing = SwingPredictor()
    full = plan_transport(swing, START, GOAL, grid_candidates(), obstacles,
                          settings=PlannerSettings(prune=False))
    windowed = plan_transport(swing.windowed(), START, GOAL, grid_candidates(), obstacles,
                              settings=PlannerSettings(prune=False))
    np.testing.assert_allclose(windowed.predicted, full.predicted, atol=1e-12)
    pruned = plan_transport(swing.windowed(), START, GOAL, grid_candidates(), obstacles)
    assert pruned.success and pruned.chosen == full.chosen
    assert pruned.d_min == pytest.approx(full.d_min, abs=1e-12)
    stopped = ~pruned.clearance.complete
    assert 0 < stopped.sum() < 25 and not pruned.safe[stopped].any()
    assert np.isnan(pruned.predicted[stopped, -1]).all()
    assert not np.isnan(pruned.predicted[~stopped]).any()
    # A stopped candidate's d_min is that of its first steps: no lower than the full one.
    assert np.all(pruned.clearance.d_min[stopped] >= full.clearance.d_min[stopped] - 1e-12)
    assert np.all(pruned.clearance.d_min[stopped] <= CLEARANCE_THRESHOLD)
    np.testing.assert_allclose(pruned.clearance.d_min[~stopped],
                               full.clearance.d_min[~stopped], atol=1e-12)
    assert [row['d_min_complete'] for row in pruned.table()] == (~stopped).tolist()


def test_pruning_without_a_safe_candidate_predicts_all_again_in_full():
    wall = [BoxObstacle(x_min=0.0, x_max=0.1, z_max=-1.05)]
    swing = SwingPredictor()
    full = plan_transport(swing, START, GOAL, grid_candidates(), wall)
    pruned = plan_transport(swing.windowed(), START, GOAL, grid_candidates(), wall)
    assert not pruned.success and pruned.clearance.complete.all()
    assert pruned.chosen == full.chosen
    np.testing.assert_allclose(pruned.clearance.d_min, full.clearance.d_min, atol=1e-12)
