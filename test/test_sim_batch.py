"""Batched executions (cell.run_trials): one trajectory, many seeds, one vectorized sheet."""

import numpy as np
import pytest

from obb_fabric.cell_geometry import START
from obb_fabric_sim.cell import SimCell, run_trial, run_trials
from obb_fabric_sim.cloth import Box
from obb_fabric_sim.waypoints import WaypointTrajectory

#: A short move of 150 mm over a box whose top lies about a millimetre below the hanging
#: fabric: with the factors at three times their size, some seeds touch it and some do not.
TRAJECTORY = WaypointTrajectory([START, START + [0.15, 0.0, 0.0]], peak_speed=0.8)
BOX = Box((START[0] - 0.05, START[1] - 0.3, -2.3), (START[0] + 0.35, START[1] + 0.3, -1.3952))
SEEDS = (0, 1, 5)


@pytest.mark.parametrize('physics', ['v1', 'v2'])
def test_a_batch_matches_its_seeds_executed_one_by_one(physics):
    kwargs = {'rest': 0.1, 'settle': 0.1, 'variation': 3.0, 'physics': physics}
    batch = run_trials(TRAJECTORY, SEEDS, [BOX], **kwargs)
    assert [r.seed for r in batch] == list(SEEDS)
    for seed, member in zip(SEEDS, batch, strict=True):
        single = run_trial(TRAJECTORY, [BOX], seed, camera=None, render=False, **kwargs)
        assert member.min_distance == pytest.approx(single.min_distance, abs=1e-9)
        assert member.obb_min_distance == pytest.approx(single.obb_min_distance, abs=1e-9)
        assert member.contact == single.contact
        assert member.variation == single.variation
        assert [f.contact for f in member.frames] == [f.contact for f in single.frames]
        for mine, theirs in zip(member.frames, single.frames, strict=True):
            np.testing.assert_allclose(mine.mesh, theirs.mesh, rtol=0, atol=1e-9)
            np.testing.assert_allclose(mine.obb, theirs.obb, rtol=0, atol=1e-9)
    if physics == 'v2':  # the case tells contact from none per member
        assert [r.contact for r in batch] == [False, True, False]


def test_a_batch_runs_without_camera_and_needs_a_seed():
    with pytest.raises(ValueError, match='without camera'):
        SimCell('A', None, [1, 2])
    with pytest.raises(ValueError, match='at least one seed'):
        SimCell('A', None, [], camera=None)
