"""The VS-087 kinematic model: forward/inverse round trips, limits, the cell's poses, P poses."""

import numpy as np
import pytest

from obb_fabric.cell_geometry import GOAL, PAPER_CASES, START
from obb_fabric_driver import vs087_kinematics as kin

TOOL_DOWN = (180.0, 0.0, 0.0)  # cell_geometry.TOOL_QUATERNION: a half turn about x


def test_zero_pose_points_straight_down_from_the_ceiling():
    pose = kin.forward(np.zeros(6))
    # Arm straight along the robot's z axis, which points down in base_link (hanging robot).
    assert pose[:3, 3] == pytest.approx([0.030 - 0.020, 0.0, -(0.395 + 0.445 + 0.430 + 0.080)])
    assert pose[:3, 2] == pytest.approx([0.0, 0.0, -1.0])
    upright = kin.forward(np.zeros(6), mount=np.eye(4))
    assert upright[2, 3] == pytest.approx(1.35)


@pytest.mark.parametrize('seed', [0, 1])
def test_inverse_returns_the_joints_forward_came_from(seed):
    rng = np.random.default_rng(seed)  # seed 1: draws not looked at while writing the solver
    low, high = kin.JOINT_LIMITS[:, 0], kin.JOINT_LIMITS[:, 1]
    for _ in range(300):
        q = rng.uniform(low, high)
        pose = kin.forward(q)
        back = kin.inverse(pose, q_seed=q)
        assert kin.forward(back) == pytest.approx(pose, abs=1e-9)
        assert back == pytest.approx(q, abs=1e-6)      # the solution nearest the seed
        by_figure = kin.inverse(pose, q_seed=np.zeros(6), fig=kin.figure(q))
        assert kin.figure(by_figure) == kin.figure(q)
        assert kin.forward(by_figure) == pytest.approx(pose, abs=1e-9)


def test_every_solution_reaches_the_pose_and_respects_the_limits():
    pose = kin.pose_from_p([*START * 1000, *TOOL_DOWN])
    found = kin.solutions(pose)
    assert len(found) == 8                               # 2 shoulders x 2 elbows x 2 wrists
    assert len({kin.figure(q) for q in found}) == 8
    for q in found:
        assert kin.within_limits(q)
        assert kin.forward(q) == pytest.approx(pose, abs=1e-9)


def test_the_cells_poses_are_reachable_with_the_tool_down_in_figure_5():
    points = [START, GOAL] + [np.array(c.paper_control) for c in PAPER_CASES if c.paper_control]
    for point in points:
        q = kin.inverse(kin.pose_from_p([*point * 1000, *TOOL_DOWN]), np.zeros(6), fig=5)
        assert kin.forward(q)[:3, 3] == pytest.approx(point, abs=1e-9)


def test_out_of_reach_and_out_of_limits_raise_a_clear_error():
    far = kin.pose_from_p([0.0, 0.0, -2500.0, *TOOL_DOWN])
    with pytest.raises(kin.KinematicsError, match='reach or joint limits'):
        kin.inverse(far, np.zeros(6))
    # Reachable with the tool down, but never with the tool pointing back at the ceiling
    # from this close to the base.
    near_up = kin.pose_from_p([0.0, 0.0, -300.0, 0.0, 0.0, 0.0])
    with pytest.raises(kin.KinematicsError):
        kin.inverse(near_up, np.zeros(6))
    with pytest.raises(ValueError, match='6 finite'):
        kin.forward([0.0] * 5)
    assert not kin.within_limits([3.0, 0, 0, 0, 0, 0])     # J1 beyond 170 deg
    assert kin.within_limits(np.zeros(6))


def test_p_pose_round_trip():
    rng = np.random.default_rng(2)
    for _ in range(200):
        p = [*rng.uniform(-900, 900, 3), *rng.uniform(-180, 180, 1), *rng.uniform(-89, 89, 1),
             *rng.uniform(-180, 180, 1)]
        pose = kin.pose_from_p(p)
        back = kin.p_from_pose(pose, fig=5)
        assert back[6] == 5.0
        assert kin.pose_from_p(back) == pytest.approx(pose, abs=1e-9)
    assert kin.rotation_angle(kin.pose_from_p([0, 0, 0, 0, 0, 0]),
                              kin.pose_from_p([0, 0, 0, 0, 0, 90])) == pytest.approx(np.pi / 2)
