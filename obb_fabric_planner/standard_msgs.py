"""A plan in the standard robot interfaces (no rclpy; messages only).

- `multi_dof_trajectory`: trajectory_msgs/MultiDOFJointTrajectory of the endpoint (one
  multi-DOF joint, the tool frame): Cartesian poses, velocities and accelerations in base_link
  with the plan's real time_from_start;
- `joint_trajectory`: trajectory_msgs/JointTrajectory of the VS-087's six joints through its
  inverse kinematics (obb_fabric_driver.vs087_kinematics), for a FollowJointTrajectory
  controller (ros2_control's joint_trajectory_controller, as DENSO's ROS 2 driver uses).
Both take an obb_fabric_msgs/PlannedTrajectory, whose samples they keep one for one.
The endpoint orientation is fixed during transport (paper II-A): the tool pointing down
(`TOOL_ORIENTATION`, cell_geometry.TOOL_QUATERNION).
"""

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Quaternion, Transform, Twist, Vector3
from trajectory_msgs.msg import (
    JointTrajectory,
    JointTrajectoryPoint,
    MultiDOFJointTrajectory,
    MultiDOFJointTrajectoryPoint,
)

from obb_fabric.cell_geometry import TOOL_FRAME, TOOL_QUATERNION
from obb_fabric.geometry import pose_matrix
from obb_fabric.tf_buffer import matrix_quaternion
from obb_fabric_driver import vs087_kinematics as kinematics
from obb_fabric_driver.fake_rc8 import DEFAULT_ORIENTATION
from obb_fabric_driver.trajectory_check import samples_from_msg

#: The endpoint's orientation during transport in base_link (3x3, paper II-A: tool down).
TOOL_ORIENTATION = pose_matrix((0.0, 0.0, 0.0), TOOL_QUATERNION)[:3, :3]
#: The arm configuration (RC8 figure, the fake RC8's) in which the cell's poses are reachable.
TOOL_FIGURE = int(DEFAULT_ORIENTATION[3])


def duration(seconds: float) -> Duration:
    """builtin_interfaces/Duration of `seconds` >= 0."""
    ns = int(round(seconds * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _vector(v) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def multi_dof_trajectory(plan, tool_frame: str = TOOL_FRAME,
                         orientation=TOOL_ORIENTATION) -> MultiDOFJointTrajectory:
    """Return the plan as the motion of one multi-DOF joint `tool_frame` in the plan's frame.

    Each point: the endpoint pose [m], its twist (linear m/s, angular 0) and acceleration
    (linear m/s^2), at the sample's time from the plan's stamp [s].
    """
    times, positions, velocities, accelerations = samples_from_msg(plan)
    x, y, z, w = matrix_quaternion(orientation)
    rotation = Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))
    msg = MultiDOFJointTrajectory()
    msg.header = plan.header
    msg.joint_names = [tool_frame]
    for t, p, v, a in zip(times, positions, velocities, accelerations, strict=True):
        point = MultiDOFJointTrajectoryPoint()
        point.transforms = [Transform(translation=_vector(p), rotation=rotation)]
        point.velocities = [Twist(linear=_vector(v))]
        point.accelerations = [Twist(linear=_vector(a))]
        point.time_from_start = duration(float(t))
        msg.points.append(point)
    return msg


def joint_positions(positions, q_seed=None, orientation=TOOL_ORIENTATION,
                    fig: int | None = TOOL_FIGURE) -> np.ndarray:
    """Joint angles (T, 6) [rad] that put the flange at each position (T, 3) [m, base_link].

    The first in figure `fig` (None: any) nearest `q_seed`, each next one nearest the one
    before, so the arm never switches configuration along the path. Raises
    vs087_kinematics.KinematicsError for a pose out of reach or out of the joint limits.
    """
    pose = np.eye(4)
    pose[:3, :3] = orientation
    seed = np.zeros(6) if q_seed is None else np.asarray(q_seed, dtype=float)
    joints = []
    for k, p in enumerate(np.asarray(positions, dtype=float)):
        pose[:3, 3] = p
        seed = kinematics.inverse(pose, seed, fig=fig if k == 0 else None)
        joints.append(seed)
    return np.array(joints).reshape(-1, 6)


def joint_trajectory(plan, q_seed=None, joint_names=kinematics.JOINT_NAMES,
                     orientation=TOOL_ORIENTATION, fig: int | None = TOOL_FIGURE):
    """Return the plan as a JointTrajectory of the VS-087 (positions [rad], velocities [rad/s]).

    Velocities are the time derivative of the joint path (central differences on the plan's
    samples; zero at both ends, where the plan starts and ends at rest). Raises
    KinematicsError when a sample is unreachable.
    """
    times, positions, _, _ = samples_from_msg(plan)
    q = joint_positions(positions, q_seed, orientation, fig)
    qd = np.gradient(q, times, axis=0) if len(times) > 1 else np.zeros_like(q)
    qd[0] = qd[-1] = 0.0
    msg = JointTrajectory()
    msg.header = plan.header
    msg.joint_names = list(joint_names)
    for t, position, velocity in zip(times, q, qd, strict=True):
        msg.points.append(JointTrajectoryPoint(positions=position.tolist(),
                                               velocities=velocity.tolist(),
                                               time_from_start=duration(float(t))))
    return msg
