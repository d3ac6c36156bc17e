"""Quintic transport trajectories: boundary conditions (eqs 7-8), constraints (eq. 9), length."""

import numpy as np
import pytest
from builtin_interfaces.msg import Time

from obb_fabric.cell_geometry import CONTROL_VELOCITY_X, GOAL, PAPER_CASES, START
from obb_fabric.trajectory import TrajectoryConstraintError, TransportTrajectory
from obb_fabric_driver.trajectory_check import samples_from_msg
from obb_fabric_planner.trajectory_msg import (
    predicted_from_msg,
    trajectory_from_msg,
    trajectory_to_msg,
)

CASE2_CONTROL = np.array([-0.150, 0.450, -0.940])
V_C = np.array([CONTROL_VELOCITY_X, 0.0, 0.0])


def test_times_follow_eqs_7c_8c():
    trajectory = TransportTrajectory(START, CASE2_CONTROL, GOAL)
    assert trajectory.control_time == pytest.approx(1.25)
    assert trajectory.duration == pytest.approx(1.5)


@pytest.mark.parametrize('control', [case.paper_control for case in PAPER_CASES[:4]])
def test_boundary_conditions_at_ts_tc_tg(control):
    trajectory = TransportTrajectory(START, control, GOAL)
    t_c = float(trajectory.control_time)
    positions, velocities, accelerations = trajectory.sample([0.0, t_c, trajectory.duration])
    np.testing.assert_allclose(positions, [START, control, GOAL], atol=1e-12)
    np.testing.assert_allclose(velocities, [np.zeros(3), V_C, np.zeros(3)], atol=1e-12)
    np.testing.assert_allclose(accelerations, np.zeros((3, 3)), atol=1e-10)


def test_continuous_across_the_control_point():
    trajectory = TransportTrajectory(START, CASE2_CONTROL, GOAL)
    t_c = float(trajectory.control_time)
    before = trajectory.sample([t_c - 1e-7])
    after = trajectory.sample([t_c + 1e-7])
    for a, b, tolerance in zip(before, after, (1e-6, 1e-6, 1e-3), strict=True):
        np.testing.assert_allclose(a, b, atol=tolerance)


def test_velocity_and_acceleration_are_derivatives():
    trajectory = TransportTrajectory(START, CASE2_CONTROL, GOAL)
    times = np.concatenate([np.linspace(0.01, 1.24, 50), np.linspace(1.26, 1.49, 20)])
    h = 1e-5
    p_minus, v_minus, _ = trajectory.sample(times - h)
    p_plus, v_plus, _ = trajectory.sample(times + h)
    _, velocities, accelerations = trajectory.sample(times)
    np.testing.assert_allclose((p_plus - p_minus) / (2 * h), velocities, atol=1e-7)
    np.testing.assert_allclose((v_plus - v_minus) / (2 * h), accelerations, atol=1e-5)


def test_path_length_case2_matches_the_paper():
    length = TransportTrajectory(START, CASE2_CONTROL, GOAL).path_length()
    assert length * 1000 == pytest.approx(632.26, abs=0.05)    # the paper: 632.0 mm


def test_straight_path_length_is_the_distance():
    trajectory = TransportTrajectory(START, [0.05, START[1], START[2]], GOAL)
    assert trajectory.path_length() == pytest.approx(0.600, abs=1e-9)


def test_path_length_matches_dense_polyline():
    trajectory = TransportTrajectory(START, [0.150, 0.450, -0.920], GOAL)
    _, positions, _, _ = trajectory.sample_uniform(200_000)
    polyline = np.linalg.norm(np.diff(positions, axis=0), axis=1).sum()
    assert trajectory.path_length() == pytest.approx(polyline, abs=1e-7)


def test_batch_equals_single():
    controls = np.array([case.paper_control for case in PAPER_CASES[:4]])
    batch = TransportTrajectory(START, controls, GOAL)
    times, positions, velocities, accelerations = batch.sample_uniform(13.0)
    assert positions.shape == (4, len(times), 3)
    lengths = batch.path_length()
    for i, control in enumerate(controls):
        single = TransportTrajectory(START, control, GOAL)
        _, p, v, a = single.sample_uniform(13.0)
        np.testing.assert_allclose(positions[i], p, atol=1e-12)
        np.testing.assert_allclose(velocities[i], v, atol=1e-12)
        np.testing.assert_allclose(accelerations[i], a, atol=1e-12)
        assert lengths[i] == pytest.approx(single.path_length(), abs=1e-12)
        np.testing.assert_allclose(batch[i].control, control)


def test_sample_uniform_includes_the_goal_and_holds_outside():
    trajectory = TransportTrajectory(START, CASE2_CONTROL, GOAL)
    times, positions, velocities, _ = trajectory.sample_uniform(13.0)
    np.testing.assert_allclose(np.diff(times[:-1]), 1 / 13.0)
    assert times[-1] == pytest.approx(1.5)
    np.testing.assert_allclose(positions[-1], GOAL, atol=1e-12)
    later, v_later, _ = trajectory.sample([2.0, -1.0])
    np.testing.assert_allclose(later, [GOAL, START], atol=1e-12)
    np.testing.assert_allclose(v_later, 0.0, atol=1e-12)


@pytest.mark.parametrize(('control', 'constraint'), [
    ([0.400, 0.450, -0.940], 'eq9a'),
    ([-0.300, 0.450, -0.940], 'eq9a'),
    ([0.050, 0.500, -0.940], 'eq9b'),
    ([0.050, 0.450, -1.100], 'eq9c'),
])
def test_constraint_violations_name_the_equation(control, constraint):
    with pytest.raises(TrajectoryConstraintError, match=constraint) as error:
        TransportTrajectory(START, control, GOAL)
    assert error.value.constraint == constraint
    assert isinstance(error.value, ValueError)


def test_batch_violation_names_the_candidate():
    controls = [[0.050, 0.450, -0.940], [0.050, 0.450, -1.100]]
    with pytest.raises(TrajectoryConstraintError, match='candidate 1') as error:
        TransportTrajectory(START, controls, GOAL)
    assert error.value.index == 1


def test_positive_control_velocity_is_rejected():
    with pytest.raises(TrajectoryConstraintError, match='eq7c'):
        TransportTrajectory(START, CASE2_CONTROL, GOAL, control_velocity_x=0.8)


def test_3d_trajectory_meets_its_boundary_conditions():
    start, control, goal = [0.450, 0.250, -0.880], [0.200, 0.350, -0.760], [-0.150, 0.450, -0.880]
    with pytest.raises(TrajectoryConstraintError, match='eq9b'):
        TransportTrajectory(start, control, goal)
    trajectory = TransportTrajectory(start, control, goal, planar=False)
    positions, velocities, _ = trajectory.sample([0.0, float(trajectory.control_time),
                                                  trajectory.duration])
    np.testing.assert_allclose(positions, [start, control, goal], atol=1e-12)
    np.testing.assert_allclose(velocities[1], V_C, atol=1e-12)


def test_message_round_trip():
    trajectory = TransportTrajectory(START, CASE2_CONTROL, GOAL)
    predicted_times = np.array([1 / 13, 2 / 13])
    predicted = np.tile([0.1, 0.45, -1.2, 0.4, 0.28, 0.005, np.pi / 2], (2, 1))
    msg = trajectory_to_msg(trajectory, Time(sec=10, nanosec=900_000_000), 125.0,
                            predicted=predicted, predicted_times=predicted_times,
                            min_distance=0.03, clearance_threshold=0.0156)
    times, positions, velocities, accelerations = samples_from_msg(msg)
    assert len(times) == len(positions) == len(velocities) == len(accelerations) == 189
    np.testing.assert_allclose(positions[-1], GOAL, atol=1e-12)
    assert msg.path_length == pytest.approx(0.63226, abs=1e-5)
    assert msg.predicted.boxes[1].header.stamp.sec == 11
    np.testing.assert_allclose(predicted_from_msg(msg), predicted)
    rebuilt = trajectory_from_msg(msg)
    np.testing.assert_allclose(rebuilt.control, CASE2_CONTROL)
    assert rebuilt.duration == pytest.approx(trajectory.duration)
