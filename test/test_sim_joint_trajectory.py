"""The twin's joint trajectory player (no ROS): interpolation through the points, a stop."""

import numpy as np
import pytest

from obb_fabric_sim.joint_trajectory import JointTrajectoryPlayer


def _ramp():
    times = np.linspace(0.0, 2.0, 21)
    q = np.stack([np.sin(times), 0.5 * times**2], axis=1)
    qd = np.stack([np.cos(times), times], axis=1)
    return times, q, qd


def test_the_player_passes_through_every_point_and_interpolates_between_them():
    times, q, qd = _ramp()
    player = JointTrajectoryPlayer(times, q, qd)
    for t, position, velocity in zip(times, q, qd, strict=True):
        got_q, got_qd = player.state(t)
        np.testing.assert_allclose(got_q, position, atol=1e-12)
        if 0.0 < t < times[-1]:
            np.testing.assert_allclose(got_qd, velocity, atol=1e-12)
    middle = 0.55   # between two points: cubic Hermite is close to the smooth curve
    np.testing.assert_allclose(player.state(middle)[0], [np.sin(middle), 0.5 * middle**2],
                               atol=1e-5)
    np.testing.assert_allclose(player.state(5.0)[0], q[-1])          # held after the end
    np.testing.assert_allclose(player.state(5.0)[1], [0.0, 0.0])
    assert player.at_rest(2.0) and not player.at_rest(1.9)


def test_a_stop_decelerates_to_rest_and_holds():
    times, q, qd = _ramp()
    player = JointTrajectoryPlayer(times, q, qd, deceleration=2.0)
    q0, qd0 = player.state(1.0)
    rest = player.stop(1.0)
    assert rest == pytest.approx(1.0 + np.abs(qd0).max() / 2.0)
    speeds = [np.abs(player.state(t)[1]).max() for t in np.linspace(1.0, rest, 9)]
    assert all(a >= b for a, b in zip(speeds, speeds[1:], strict=False)) and speeds[-1] == 0
    held = player.state(rest)[0]
    np.testing.assert_allclose(player.state(rest + 3.0)[0], held)
    # It stops short of the goal, continuing the way it went: the distance a linear ramp takes.
    np.testing.assert_allclose(held, q0 + 0.5 * qd0 * (rest - 1.0), atol=1e-12)
    assert player.at_rest(rest) and player.stop(rest + 1.0) == rest   # a second stop: no-op


def test_bad_trajectories_are_refused_with_a_reason():
    with pytest.raises(ValueError, match='increase'):
        JointTrajectoryPlayer([0.0, 1.0, 1.0], np.zeros((3, 2)))
    with pytest.raises(ValueError, match='finite'):
        JointTrajectoryPlayer([0.0, 1.0], [[0.0, np.nan], [0.0, 0.0]])
    with pytest.raises(ValueError, match='positions must be'):
        JointTrajectoryPlayer([0.0, 1.0], np.zeros((3, 2)))
