"""The paper's geometry in the twin (DESIGN.md "Paper geometry") with the chosen offsets."""

import numpy as np
import pytest

from obb_fabric.cell_geometry import (
    CLEARANCE_THRESHOLD,
    GOAL,
    PAPER_CASES,
    SEARCH_DX,
    SEARCH_DZ,
    SEARCH_X,
    SEARCH_Z,
    START,
)
from obb_fabric.trajectory import TransportTrajectory
from obb_fabric_planner.planner import naive_transport
from obb_fabric_sim.cell import SimCell, run_trial
from obb_fabric_sim.waypoints import WaypointTrajectory

TABLE3 = PAPER_CASES[:4]


#: The cloth model of the claims that the problem is the paper's (some candidates clear, the
#: straight path does not). The cell's offsets were chosen on 'v1' (docs/digital-twin.md "The
#: twin's choices of the cell geometry"); on 'v2' fabric A swings twice as far and its lower
#: edge rises over Table III's obstacles: the straight path clears all four cases (by 28, 52,
#: 111 and 154 mm, nominal factors), so those tests pin 'v1'.
PAPER_PROBLEM_PHYSICS = 'v1'


def _nominal(control, case, physics=None):
    trajectory = TransportTrajectory(START, control, GOAL)
    return run_trial(trajectory, case, seed=0, variation=0.0, camera=None, render=False,
                     physics=physics)


@pytest.mark.parametrize('case', TABLE3, ids=lambda c: c.name)
def test_start_and_goal_are_collision_free(case):
    for endpoint in (START, GOAL):
        cell = SimCell('A', case, seed=0, variation=0.0, camera=None, endpoint=endpoint)
        assert cell.min_distance_to_obstacles() > 0.02


@pytest.mark.parametrize('case', TABLE3, ids=lambda c: c.name)
def test_straight_path_is_unsafe(case):
    # The straight path through the middle of ABCD touches obstacle A (cases 1, 2) and the
    # nearer obstacle B (case 3); obstacle B of case 4 stands farther from the start, where
    # the swing has lifted the fabric: it clears by less than d*_min (docs/digital-twin.md).
    result = _nominal((0.05, START[1], START[2]), case, PAPER_PROBLEM_PHYSICS)
    assert result.min_distance < CLEARANCE_THRESHOLD
    assert result.contact or case.name == 'case4'


@pytest.mark.parametrize('case', TABLE3, ids=lambda c: c.name)
def test_naive_lift_move_lower_clears(case):
    cell = SimCell('A', None, seed=0, variation=0.0, camera=None)
    naive = naive_transport(START, GOAL, [case], cell.true_obb())
    result = run_trial(WaypointTrajectory(naive.waypoints), case, seed=0, variation=0.0,
                       camera=None, render=False)
    assert not result.contact
    assert result.min_distance > 0.5 * CLEARANCE_THRESHOLD


def test_some_but_not_all_candidates_clear_case1_quick():
    physics = PAPER_PROBLEM_PHYSICS
    assert _nominal((0.25, START[1], SEARCH_Z[1]), TABLE3[0], physics).min_distance > (
        CLEARANCE_THRESHOLD)
    assert _nominal((-0.15, START[1], -0.98), TABLE3[0], physics).contact


@pytest.mark.slow
@pytest.mark.parametrize('case', TABLE3, ids=lambda c: c.name)
def test_some_but_not_all_of_the_25_candidates_clear(case):
    xs = np.arange(SEARCH_X[0], SEARCH_X[1] + 1e-9, SEARCH_DX)
    zs = np.arange(SEARCH_Z[0], SEARCH_Z[1] + 1e-9, SEARCH_DZ)
    clear = [_nominal((x, START[1], z), case, PAPER_PROBLEM_PHYSICS).min_distance
             > CLEARANCE_THRESHOLD for x in xs for z in zs]
    assert len(clear) == 25
    assert 0 < sum(clear) < 25
