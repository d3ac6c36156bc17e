"""The transport planner's policy without DDS: request.plan_request and the node's parameters."""

import dataclasses

import numpy as np
import pytest

from obb_fabric.cell_geometry import AT_REST, GOAL, PAPER_CASES, START
from obb_fabric.clearance import BoxObstacle
from obb_fabric_planner import request
from obb_fabric_planner.planner import PlannerSettings
from obb_fabric_planner.search import paper_controls
from obb_fabric_planner.search import plan as plan_scene
from obb_fabric_planner.transport_planner_params import TransportPlannerParams
from obb_fabric_predictor.baselines import RigidPredictor, at_rest_observation

PARAMS = TransportPlannerParams()
CASE = PAPER_CASES[0]
OBSTACLE = BoxObstacle(CASE.x_min, CASE.x_max, CASE.z_max, CASE.z_floor)
NOTHING = request.Observed([], None, 0.0)
MARGIN = (0.0156, 'configured')
#: A 3D request: start and goal at different y.
START3, GOAL3 = np.array([0.35, 0.40, -1.0]), np.array([-0.25, 0.50, -1.0])


def test_a_bad_parameter_is_refused_by_name():
    with pytest.raises(ValueError, match='parameter search: one of scene, paper'):
        TransportPlannerParams(search='grid')
    with pytest.raises(ValueError, match='parameter control_velocity_x'):
        TransportPlannerParams(control_velocity_x=0.8)


def test_zero_start_and_goal_are_the_papers():
    start, goal = request.endpoints(np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(start, START)
    np.testing.assert_array_equal(goal, GOAL)
    start, goal = request.endpoints([0.3, 0.4, -1.0], [0.0, 0.0, 0.0])
    assert start.tolist() == [0.3, 0.4, -1.0] and not goal.any()


def test_the_goals_margin_wins_else_the_default():
    assert request.margin(0.02, 0.0209, 'calibrated') == (0.02, 'explicit (goal)')
    assert request.margin(0.0, 0.0209, 'calibrated') == (0.0209, 'calibrated')


def test_observations_fresh_stale_and_too_few():
    start, endpoint = np.array(START), np.array(START) + [0.01, 0.0, 0.02]
    boxes = [(float(t), AT_REST + [*endpoint, 0, 0, 0, 0]) for t in range(6)]
    (states, pv), source = request.observation(request.Observed(boxes, endpoint, 6.0),
                                               start, 5, 2.0)
    assert source == 'the last 5 observed boxes' and states.shape == (5, 7)
    np.testing.assert_allclose(states[:, :3], np.tile(start + AT_REST[:3], (5, 1)))
    np.testing.assert_allclose(pv, np.tile([*start, 0, 0, 0], (5, 1)))
    at_rest = at_rest_observation(start, 5)
    for observed in (request.Observed(boxes, endpoint, 9.0),       # newest 4 s old
                     request.Observed(boxes[:3], endpoint, 3.0)):  # fewer than L
        (states, pv), source = request.observation(observed, start, 5, 2.0)
        assert source == 'the fabric at rest'
        np.testing.assert_array_equal(states, at_rest[0])
    assert request.observation(request.Observed(boxes, endpoint, 99.0), start, 5, 0.0)[1] == \
        'the last 5 observed boxes'                                  # 0: any age


def test_control_points_paper_grid_and_3d_box():
    grid = request.control_points(PARAMS, START, GOAL, planar=True)
    np.testing.assert_allclose(grid, paper_controls(START, GOAL))
    assert len(grid) == 25
    box = request.control_points(PARAMS, START3, GOAL3, planar=False)
    assert len(box) == 5 * 3 * 5                      # x, y between p_s^y and p_g^y, z
    assert box[:, 1].min() == pytest.approx(0.40) and box[:, 1].max() == pytest.approx(0.50)


def test_refusals_say_why():
    low, high = (-0.5, -0.5, -1.5), (0.5, 0.5, -0.5)
    out = request.plan_request(RigidPredictor(), PARAMS, [0.9, 0.45, -1.0], GOAL, [OBSTACLE],
                               NOTHING, MARGIN, workspace=(low, high))
    assert out.plan is None and out.message.startswith("refused: start [0.9, 0.45, -1.0] m is "
                                                       "outside the bridge's workspace")
    out = request.plan_request(RigidPredictor(), PARAMS, START, GOAL, [], NOTHING, MARGIN)
    assert out.plan is None and 'no obstacles' in out.message
    on_the_fabric = BoxObstacle(0.3, 0.4, -1.1, -2.0)
    out = request.plan_request(RigidPredictor(), PARAMS, START, GOAL, [on_the_fabric], NOTHING,
                               MARGIN)
    assert out.plan is None and out.message.startswith('refused: ')


def test_the_plan_is_the_searchs_with_the_nodes_settings():
    params = dataclasses.replace(PARAMS, search='paper')
    progress = []
    out = request.plan_request(RigidPredictor(), params, np.zeros(3), np.zeros(3), [OBSTACLE],
                               NOTHING, MARGIN, goal_threshold=0.02,
                               report=lambda stage, done=0, total=0:
                               progress.append((stage, done, total)))
    assert (out.threshold, out.clearance_source) == (0.02, 'explicit (goal)')
    expected = plan_scene(RigidPredictor(), START, GOAL, [OBSTACLE], at_rest_observation(START),
                          PlannerSettings(clearance_threshold=0.02, search='paper'),
                          paper_controls(START, GOAL))
    assert out.plan.success == expected.success and out.message == expected.message
    np.testing.assert_allclose(out.plan.trajectory.control, expected.trajectory.control)
    assert progress[0] == ('predicting from the fabric at rest', 0, 25)
    assert progress[-1][0] == 'predicting'


def test_a_cancel_raised_by_report_goes_through():
    class Cancelled(Exception):
        pass

    def report(stage, done=0, total=0):
        raise Cancelled

    with pytest.raises(Cancelled):
        request.plan_request(RigidPredictor(), PARAMS, START, GOAL, [OBSTACLE], NOTHING, MARGIN,
                             report=report)


def test_3d_requests_plan_over_the_box():
    box = BoxObstacle.from_corners((CASE.x_min, 0.2, CASE.z_floor), (CASE.x_max, 0.7, CASE.z_max))
    out = request.plan_request(RigidPredictor(), PARAMS, START3, GOAL3, [box], NOTHING, MARGIN)
    assert out.plan is not None, out.message
    assert len(out.plan.search.candidates) == 5 * 3 * 5
