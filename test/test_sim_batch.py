"""Batched executions (cell.run_trials): many seeds, one vectorized sheet."""

import numpy as np
import pytest

from obb_fabric.cell_geometry import START
from obb_fabric_sim.cell import SimCell, run_trial, run_trials
from obb_fabric_sim.cloth import Box
from obb_fabric_sim.waypoints import WaypointTrajectory

#: A short move of 150 mm over a box whose top lies about a millimetre below the hanging
#: fabric: with the factors at three times their size, some seeds touch it and some do not.
TRAJECTORY = WaypointTrajectory([START, START + [0.15, 0.0, 0.0]], peak_speed=0.8)
#: A longer one (0.2 m, then 0.05 m back up), for a batch of trajectories of two durations.
LONGER = WaypointTrajectory([START, START + [0.2, 0.0, 0.0], START + [0.2, 0.0, 0.05]])
BOX = Box((START[0] - 0.05, START[1] - 0.3, -2.3), (START[0] + 0.35, START[1] + 0.3, -1.3952))
SEEDS = (0, 1, 5)
KWARGS = {'rest': 0.1, 'settle': 0.1, 'variation': 3.0}


def _assert_same(member, single):
    assert member.seed == single.seed
    assert member.min_distance == pytest.approx(single.min_distance, abs=1e-9)
    assert member.obb_min_distance == pytest.approx(single.obb_min_distance, abs=1e-9)
    assert member.contact == single.contact
    assert member.variation == single.variation
    assert [f.contact for f in member.frames] == [f.contact for f in single.frames]
    np.testing.assert_array_equal(member.endpoint_positions, single.endpoint_positions)
    for mine, theirs in zip(member.frames, single.frames, strict=True):
        np.testing.assert_allclose(mine.mesh, theirs.mesh, rtol=0, atol=1e-9)
        np.testing.assert_allclose(mine.obb, theirs.obb, rtol=0, atol=1e-9)
        assert mine.min_distance == pytest.approx(theirs.min_distance, abs=1e-9)


@pytest.mark.parametrize('physics', ['v1', 'v2'])
def test_a_batch_matches_its_seeds_executed_one_by_one(physics):
    batch = run_trials(TRAJECTORY, SEEDS, [BOX], physics=physics, **KWARGS)
    for seed, member in zip(SEEDS, batch, strict=True):
        _assert_same(member, run_trial(TRAJECTORY, [BOX], seed, camera=None, render=False,
                                       physics=physics, **KWARGS))
    if physics == 'v2':  # the case tells contact from none per member
        assert [r.contact for r in batch] == [False, True, False]


def test_a_batch_of_trajectories_of_two_durations_matches_one_by_one():
    trajectories = [TRAJECTORY, LONGER, TRAJECTORY]
    batch = run_trials(trajectories, SEEDS, [BOX], physics='v2', **KWARGS)
    assert len(batch[1].frames) > len(batch[0].frames)
    for seed, trajectory, member in zip(SEEDS, trajectories, batch, strict=True):
        _assert_same(member, run_trial(trajectory, [BOX], seed, camera=None, render=False,
                                       physics='v2', **KWARGS))


def test_a_batch_runs_without_camera_and_needs_a_seed_per_trajectory():
    with pytest.raises(ValueError, match='without camera'):
        SimCell('A', None, [1, 2])
    with pytest.raises(ValueError, match='at least one seed'):
        SimCell('A', None, [], camera=None)
    with pytest.raises(ValueError, match='2 trajectories for 3 seeds'):
        run_trials([TRAJECTORY, LONGER], SEEDS)
