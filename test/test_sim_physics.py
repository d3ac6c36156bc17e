"""Digital twin physics: rest shape, swing along a paper trajectory, contact ground truth."""

import numpy as np
import pytest

from obb_fabric.cell_geometry import FABRIC_ATTACH_OFFSET, GOAL, PAPER_CASES, START
from obb_fabric.obb import obb_from_points
from obb_fabric.trajectory import TransportTrajectory
from obb_fabric_sim.cell import SimCell, run_trial
from obb_fabric_sim.cloth import Box

CASE1 = PAPER_CASES[0]


def test_obb_of_a_tilted_sheet_follows_eqs_1_to_6():
    # A 0.4 x 0.28 m sheet tilted 30 deg from vertical (top towards -x), in a vertical x-z plane.
    tilt = np.radians(30)
    down = np.array([np.sin(tilt), 0, -np.cos(tilt)])
    u, w = np.meshgrid(np.linspace(0, 0.4, 21), np.linspace(-0.14, 0.14, 15))
    points = np.array([0.1, 0.45, -1.0]) + u.reshape(-1, 1) * down + w.reshape(-1, 1) * [0, 1, 0]
    state = obb_from_points(points)
    np.testing.assert_allclose(state[6], np.pi / 2 + tilt, atol=1e-9)
    np.testing.assert_allclose(state[3:6], [0.4, 0.28, 0.0], atol=1e-9)
    np.testing.assert_allclose(state[:3], [0.1 + 0.2 * down[0], 0.45, -1.0 + 0.2 * down[2]],
                               atol=1e-9)


@pytest.mark.parametrize('fabric', ['A', 'B'])
def test_fabric_at_rest_hangs_flat_and_vertical(fabric):
    cell = SimCell(fabric, None, seed=3, camera=None)
    cell.step_to(0.5, START)
    state = cell.true_obb()
    assert abs(np.degrees(state[6]) - 90.0) < 3.0
    assert state[5] < 0.01                              # flat: thin across its face
    spec = cell.fabric
    hang = spec.height - cell.sheet.hy                  # below the clamp's lip
    assert state[3] == pytest.approx(hang, rel=0.03)    # barely stretched
    assert state[4] == pytest.approx(spec.width, rel=0.03)
    top = START + FABRIC_ATTACH_OFFSET
    assert state[0] == pytest.approx(top[0], abs=0.01)
    assert state[2] == pytest.approx(top[2] - hang / 2, abs=0.01)


def test_fabric_a_swings_like_the_sanity_anchor_along_case1():
    # DESIGN.md: along Table III case 1 the tilt peaks at about 30-40 deg and the lowest point
    # rises about 50 mm relative to the endpoint; the heavier fabric B swings less. That anchor
    # is the cloth model 'v1''s (no added mass of the air); 'v2' swings about twice as far, as
    # the rigid hinged plate with the added mass does (test_sim_textbook).
    trajectory = TransportTrajectory(START, CASE1.paper_control, GOAL)
    peaks = {}
    for fabric in ('A', 'B'):
        result = run_trial(trajectory, None, seed=0, fabric=fabric, variation=0.0,
                           camera=None, render=False, physics='v1')
        tilt = np.degrees(np.array([f.obb[6] for f in result.frames])) - 90.0
        lowest = np.array([f.mesh[..., 2].min() - f.endpoint[2] for f in result.frames])
        peaks[fabric] = tilt.max(), (lowest - lowest[0]).max()
    tilt_a, rise_a = peaks['A']
    assert 28.0 < tilt_a < 42.0
    assert 0.035 < rise_a < 0.09
    assert peaks['B'][0] < tilt_a - 8.0


def test_trajectory_through_obstacle_registers_contact_and_far_above_does_not():
    trajectory = TransportTrajectory(START, (0.05, START[1], -1.0), GOAL)
    # Case 1's obstacle raised to 50 mm below the clamp's lip: no swing lifts the fabric over
    # it (with 'v2' the straight path clears case 1 itself, docs/digital-twin.md).
    tall = Box((CASE1.x_min, 0.35, -2.3), (CASE1.x_max, 0.55, -1.05))
    through = run_trial(trajectory, [tall], seed=1, camera=None, render=False)
    assert through.contact
    assert through.min_distance < 0.001
    assert any(f.contact for f in through.frames)
    # The same path over an obstacle 0.3 m lower: far below the fabric all the way.
    low = Box((CASE1.x_min, 0.35, -2.3), (CASE1.x_max, 0.55, CASE1.z_max - 0.3))
    above = run_trial(trajectory, [low], seed=1, camera=None, render=False)
    assert not above.contact
    assert not any(f.contact for f in above.frames)
    assert above.min_distance > 0.2


def test_obstacle_pushes_the_fabric_out():
    trajectory = TransportTrajectory(START, (0.05, START[1], -1.0), GOAL)
    tall = Box((CASE1.x_min, 0.35, -2.3), (CASE1.x_max, 0.55, -1.05))
    result = run_trial(trajectory, [tall], seed=1, camera=None, render=False)
    # Nodes are pushed out; between nodes the box's sharp edge may poke a few mm into a cell.
    assert result.contact and result.min_distance > -0.006


def test_fabric_moved_edge_first_barely_swings():
    # The other reading of the paper: the face in the x-z plane, moving edge-first.
    trajectory = TransportTrajectory(START, CASE1.paper_control, GOAL)
    result = run_trial(trajectory, None, seed=0, variation=0.0, orientation='along',
                       camera=None, render=False)
    theta = np.array([f.obb[6] for f in result.frames])
    assert np.degrees(np.abs(theta - np.pi / 2).max()) < 10.0
    assert result.frames[0].obb[3] == pytest.approx(0.394, abs=0.01)   # still hangs 394 mm
    assert result.frames[0].obb[4] < 0.01                             # thin along y now


def test_nominal_rollout_batch_equals_one_by_one():
    from obb_fabric_sim.cell import nominal_rollout
    times = np.arange(0.0, 0.4, 1 / 125)
    controls = np.array([[0.25, START[1], -0.92], [-0.15, START[1], -1.0]])
    positions = TransportTrajectory(START, controls, GOAL).sample(times)[0]
    batch = nominal_rollout(times, positions)
    assert batch.shape == (2, len(times), 7)
    for b in range(2):
        np.testing.assert_allclose(batch[b], nominal_rollout(times, positions[b]), atol=1e-12)
    assert abs(batch[0, 0, 6] - np.pi / 2) < np.radians(1)      # starts at rest
    assert batch[0, -1, 6] > batch[0, 0, 6] + np.radians(3)      # swings as it moves off
