"""Trajectory validation, 8 ms resampling, the braking stop, the P-pose mapping, the pacers."""

import numpy as np
import pytest

from obb_fabric_driver.cycle_clock import DeadlinePacer
from obb_fabric_driver.demo_trajectory import out_and_back, rest_to_rest
from obb_fabric_driver.p_pose import orientation, p_pose, position_m
from obb_fabric_driver.trajectory_check import (
    MotionLimits,
    TrajectoryRejected,
    braking_stream,
    check_stream,
    make_trajectory,
    plan_stream,
    resample,
)

CYCLE = 0.008
START = np.array([0.35, 0.45, -1.0])
GOAL = np.array([-0.25, 0.45, -0.95])
LIMITS = MotionLimits()


def test_resampling_reproduces_a_sparsely_sampled_quintic_exactly():
    sparse = rest_to_rest(START, GOAL, 1.5, samples=4)  # 0.5 s between samples
    dense = rest_to_rest(START, GOAL, 1.5, samples=1000)
    positions = resample(sparse, CYCLE)
    assert len(positions) == int(np.ceil(1.5 / CYCLE)) + 1
    t = np.minimum(np.arange(len(positions)) * CYCLE, 1.5)
    expected = np.stack([np.interp(t, dense.t, dense.p[:, i]) for i in range(3)], axis=1)
    np.testing.assert_allclose(positions, expected, atol=2e-6)
    np.testing.assert_allclose(positions[-1], GOAL, atol=1e-12)


def test_p_pose_mapping_is_millimetres_of_base_link():
    pose = p_pose([0.35, 0.45, -1.0], (180.0, 0.0, 180.0, 5.0))
    assert pose == [350.0, 450.0, -1000.0, 180.0, 0.0, 180.0, 5.0]
    np.testing.assert_allclose(position_m(pose), [0.35, 0.45, -1.0])
    assert orientation(pose) == (180.0, 0.0, 180.0, 5.0)


def test_a_valid_plan_streams_and_ends_at_rest():
    traj = rest_to_rest(START, GOAL, 1.5)
    planned = plan_stream(traj, START, LIMITS, CYCLE, settle_cycles=3)
    np.testing.assert_allclose(planned[-4:], np.repeat(GOAL[None], 4, axis=0))


@pytest.mark.parametrize('change, reason', [
    (lambda t, p, v, a: (t[:-1], p, v, a), 'lengths differ'),
    (lambda t, p, v, a: (t[:1], p[:1], v[:1], a[:1]), 'at least 2'),
    (lambda t, p, v, a: (t + 0.1, p, v, a), 'starts at'),
    (lambda t, p, v, a: (np.r_[t[:5], t[4], t[6:]], p, v, a), 'strictly increasing'),
    (lambda t, p, v, a: (t, np.where(np.arange(len(p))[:, None] == 3, np.nan, p), v, a),
     'non-finite'),
])
def test_malformed_samples_are_rejected(change, reason):
    traj = rest_to_rest(START, GOAL, 1.0, samples=20)
    with pytest.raises(TrajectoryRejected, match=reason):
        make_trajectory(*change(traj.t, traj.p, traj.v, traj.a))


@pytest.mark.parametrize('goal, duration, current, reason', [
    (START + [0, 0, 0.4], 2.0, START, 'outside the workspace'),
    (GOAL, 0.5, START, 'speed'),             # 0.6 m in 0.5 s: peak 2.3 m/s
    (START + [-0.05, 0, 0], 0.12, START, 'acceleration'),  # speed fine, 0.05 m in 0.12 s
    (GOAL, 1.5, START + [0, 0.005, 0], 'starts 5.0 mm from the robot'),
])
def test_unsafe_streams_are_rejected(goal, duration, current, reason):
    traj = rest_to_rest(START, goal, duration)
    with pytest.raises(TrajectoryRejected, match=reason):
        plan_stream(traj, current, LIMITS, CYCLE)


def test_a_plan_that_ends_or_starts_moving_is_rejected():
    traj = rest_to_rest(START, GOAL, 1.5)
    cut = make_trajectory(traj.t[:25], traj.p[:25], traj.v[:25], traj.a[:25])
    with pytest.raises(TrajectoryRejected, match='ends moving'):
        plan_stream(cut, START, LIMITS, CYCLE)
    moving = resample(traj, CYCLE)[40:]  # starts at speed: the first step breaks accel
    with pytest.raises(TrajectoryRejected, match='acceleration'):
        check_stream(moving, moving[0], LIMITS, CYCLE)


def test_braking_decelerates_within_the_limit_along_the_path():
    traj = out_and_back(START, GOAL, 3.0)
    planned = resample(traj, CYCLE)
    k = 90  # near peak speed
    stop = braking_stream(planned, k, max_accel=5.0, cycle_s=CYCLE)
    path = np.vstack([planned[k - 1:k + 1], stop])
    velocity = np.diff(path, axis=0) / CYCLE
    speed = np.linalg.norm(velocity, axis=1)
    assert speed[0] > 0.5 and speed[-1] == 0.0
    accel = np.linalg.norm(np.diff(velocity, axis=0), axis=1) / CYCLE
    assert accel.max() <= 5.0 * 1.15
    # Every braking pose lies on the planned polyline (between consecutive planned poses).
    distances = [np.min(np.linalg.norm(planned - q, axis=1)) for q in stop]
    step = np.max(np.linalg.norm(np.diff(planned, axis=0), axis=1))
    assert max(distances) <= step
    assert np.all(np.diff(stop[:, 0]) <= 1e-12)  # keeps going the planned way, then stops


def test_deadline_pacer_skips_and_counts_missed_deadlines():
    now = [0.0]
    pacer = DeadlinePacer(0.008, spin_s=0.0, clock=lambda: now[0])
    now[0] = 0.008
    assert pacer.wait() == pytest.approx(0.008)
    now[0] = 0.0405  # 3 deadlines late (0.016, 0.024, 0.032 passed)
    assert pacer.wait() == pytest.approx(0.040)
    assert pacer.missed == 3
