"""Clearance of hand-built OBB sequences against box obstacles: clear, touching, crossing."""

import numpy as np
import pytest

from obb_fabric.clearance import BoxObstacle, clearance

#: A thin box hanging straight down (theta = pi/2): 0.4 m tall, 0.28 m wide, 0.01 m thick.
HANGING = np.array([0.0, 0.45, -1.2, 0.4, 0.28, 0.01, np.pi / 2])
OBSTACLE = BoxObstacle(x_min=0.1, x_max=0.3, z_max=-1.35)


def moving(xs, z_center=-1.2, theta=np.pi / 2):
    """Return one sequence (1, T, 7) of the hanging box with its center at (x, z_center)."""
    states = np.tile(HANGING, (len(xs), 1))
    states[:, 0] = xs
    states[:, 2] = z_center
    states[:, 6] = theta
    return states[None]


def test_clear_box_reports_its_distance():
    # Bottom at -1.40, 0.05 m below the top; the box stays at x <= 0.05 + 0.005: 0.045 m gap.
    result = clearance(moving([-0.2, -0.1, 0.0, 0.05]), [OBSTACLE])
    assert not result.collides[0]
    assert result.d_min[0] == pytest.approx(0.045)
    assert result.closest_step[0] == 2


def test_box_passing_above_is_clear_by_its_height():
    # Bottom at -1.30: 0.05 m above the top, over the whole obstacle.
    result = clearance(moving(np.linspace(0.4, 0.0, 9), z_center=-1.1), [OBSTACLE])
    assert result.d_min[0] == pytest.approx(0.05)


def test_touching_is_not_clear():
    # Bottom exactly on the top surface (numbers exact in binary floating point).
    top = BoxObstacle(x_min=0.1, x_max=0.3, z_max=-1.2)
    result = clearance(moving([0.2, 0.15], z_center=-1.0), [top])
    assert result.collides[0]
    assert result.d_min[0] == pytest.approx(0.0, abs=1e-12)


def test_crossing_reports_the_depth():
    result = clearance(moving([0.5, 0.2, -0.1]), [OBSTACLE])
    assert result.collides[0]
    assert result.d_min[0] == pytest.approx(-0.05)


def test_crossing_between_frames_is_caught():
    # Frames at x = 0.35 and 0.05 both miss the obstacle (0.1 .. 0.3); the sweep between does not.
    result = clearance(moving([0.36, 0.04]), [OBSTACLE])
    assert result.collides[0]


def test_tilted_box_clears_by_geometry():
    # Tilted 30 deg from vertical: bottom corner rises; the lowest corner is at
    # z_c - (0.2 cos 30 + 0.005 sin 30).
    theta = np.pi / 2 + np.pi / 6
    lowest = -1.15 - (0.2 * np.cos(np.pi / 6) + 0.005 * np.sin(np.pi / 6))
    result = clearance(moving([0.2, 0.2], z_center=-1.15, theta=theta), [OBSTACLE])
    assert not result.collides[0]
    assert result.d_min[0] == pytest.approx(lowest - OBSTACLE.z_max)


def test_batch_and_several_obstacles():
    states = np.concatenate([moving([-0.2, -0.1, 0.0]), moving([0.5, 0.2, -0.1])])
    low = BoxObstacle(x_min=-0.3, x_max=-0.15, z_max=-1.42)
    result = clearance(states, [OBSTACLE, low])
    np.testing.assert_array_equal(result.collides, [False, True])
    assert result.d_min[0] == pytest.approx(0.02)          # above `low`: bottom -1.40 vs -1.42
    assert result.closest_obstacle[0] == 1


def test_3d_box_beside_the_obstacle_is_clear_by_the_y_gap():
    # The box spans y 0.31 .. 0.59; the obstacle starts at y = 0.65: 0.06 m gap.
    beside = BoxObstacle.from_corners((0.1, 0.65, -1.8), (0.3, 0.9, -1.35))
    result = clearance(moving([0.5, 0.2, -0.1]), [beside])
    assert not result.collides[0]
    assert result.d_min[0] == pytest.approx(0.06)
    diagonal = BoxObstacle.from_corners((0.1, 0.62, -1.8), (0.3, 0.9, -1.44))
    result = clearance(moving([0.2]), [diagonal])
    assert result.d_min[0] == pytest.approx(np.hypot(0.03, 0.04))


def test_no_obstacle_is_infinitely_clear():
    result = clearance(moving([0.0, 0.1]), [])
    assert np.isinf(result.d_min[0]) and not result.collides[0]


def test_running_clearance_over_chunks_equals_the_whole_and_flags_the_unsafe():
    from obb_fabric.clearance import RunningClearance
    clear = moving(np.linspace(-0.3, 0.05, 9))                     # stays 45 mm away
    crossing = moving(np.linspace(-0.3, 0.5, 9), z_center=-1.2)    # dips 50 mm into it
    states = np.concatenate([clear, crossing])
    running = RunningClearance(states[0, 0], 2, [OBSTACLE], threshold=0.0156)
    flags = [running.update(np.arange(2), states[:, 1:5]).tolist()]
    flags.append(running.update(np.array([0]), states[:1, 5:]).tolist())
    boxes = states[:, 1:].copy()
    boxes[1, 4:] = np.nan                                           # as a rollout leaves them
    result = running.result(boxes)
    assert flags == [[False, True], [False]]
    whole = clearance(states, [OBSTACLE])
    assert result.complete.tolist() == [True, False]
    assert result.d_min[0] == pytest.approx(whole.d_min[0])
    assert result.closest_step[0] == whole.closest_step[0]
    assert result.collides[1] and whole.d_min[1] <= result.d_min[1] <= 0


def test_running_clearance_checks_what_a_predictor_that_ignores_stop_predicted():
    from obb_fabric.clearance import RunningClearance
    states = np.concatenate([moving(np.linspace(-0.3, 0.05, 9)),
                             moving(np.linspace(-0.3, 0.5, 9))])
    running = RunningClearance(states[0, 0], 2, [OBSTACLE], threshold=0.0156)
    result = running.result(states[:, 1:])
    whole = clearance(states, [OBSTACLE])
    np.testing.assert_allclose(result.d_min, whole.d_min)
    assert result.complete.all() and result.collides.tolist() == whole.collides.tolist()
