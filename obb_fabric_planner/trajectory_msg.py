"""TransportTrajectory <-> obb_fabric_msgs/PlannedTrajectory (no rclpy; messages only).

Stamps are builtin_interfaces/Time; positions in m, velocities in m/s, accelerations in m/s^2,
all in base_link.
"""

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Vector3
from obb_fabric_msgs.msg import PlannedTrajectory

from obb_fabric.obb import obb_from_msg, obb_to_msg
from obb_fabric.trajectory import TransportTrajectory

#: Default sample rate of a plan message [Hz]: the RC8's b-CAP slave-mode cycle of 8 ms.
COMMAND_RATE_HZ = 125.0


def add_seconds(stamp: Time, seconds: float) -> Time:
    """Return `stamp` + `seconds` as builtin_interfaces/Time."""
    total = stamp.sec * 1_000_000_000 + stamp.nanosec + round(seconds * 1e9)
    return Time(sec=total // 1_000_000_000, nanosec=total % 1_000_000_000)


def trajectory_to_msg(trajectory: TransportTrajectory, stamp: Time,
                      rate_hz: float = COMMAND_RATE_HZ, *, predicted=None, predicted_times=None,
                      min_distance: float = math.inf, clearance_threshold: float = 0.0,
                      frame_id: str = 'base_link') -> PlannedTrajectory:
    """Return the PlannedTrajectory of one trajectory sampled at `rate_hz` [Hz] (t_g included).

    predicted: optional OBB states (T, 7) at `predicted_times` (T,) [s from the start];
    min_distance: predicted d_min [m]; clearance_threshold: d*_min it was selected with [m].
    """
    if trajectory.batch_shape:
        raise ValueError('trajectory_to_msg takes one trajectory, not a batch')
    times, positions, velocities, accelerations = trajectory.sample_uniform(rate_hz)
    msg = PlannedTrajectory()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.start = Point(x=float(trajectory.start[0]), y=float(trajectory.start[1]),
                      z=float(trajectory.start[2]))
    msg.control = Point(x=float(trajectory.control[0]), y=float(trajectory.control[1]),
                        z=float(trajectory.control[2]))
    msg.goal = Point(x=float(trajectory.goal[0]), y=float(trajectory.goal[1]),
                     z=float(trajectory.goal[2]))
    msg.control_velocity = Vector3(x=trajectory.control_velocity_x, y=0.0, z=0.0)
    msg.time_from_start = times.tolist()
    msg.positions = [Point(x=x, y=y, z=z) for x, y, z in positions.tolist()]
    msg.velocities = [Vector3(x=x, y=y, z=z) for x, y, z in velocities.tolist()]
    msg.accelerations = [Vector3(x=x, y=y, z=z) for x, y, z in accelerations.tolist()]
    msg.path_length = trajectory.path_length()
    msg.predicted_min_distance = float(min_distance)
    msg.clearance_threshold = float(clearance_threshold)
    msg.predicted.header = msg.header
    if predicted is not None:
        msg.predicted.boxes = [obb_to_msg(state, add_seconds(stamp, float(t)), frame_id)
                               for state, t in zip(predicted, predicted_times, strict=True)]
    return msg


def trajectory_from_msg(msg: PlannedTrajectory, planar: bool = False) -> TransportTrajectory:
    """Rebuild the TransportTrajectory of a plan from its start, control point, goal and v_c^x.

    planar=False accepts 3D plans too; raises TrajectoryConstraintError for an invalid plan.
    """
    def point(p):
        return [p.x, p.y, p.z]

    return TransportTrajectory(point(msg.start), point(msg.control), point(msg.goal),
                               msg.control_velocity.x, planar=planar)


def predicted_from_msg(msg: PlannedTrajectory) -> np.ndarray:
    """Return the predicted OBB states (T, 7) of a plan."""
    return np.array([obb_from_msg(box) for box in msg.predicted.boxes]).reshape(-1, 7)
