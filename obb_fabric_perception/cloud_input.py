"""From a sensor_msgs/PointCloud2 to the array and pose the pure pipelines take (no rclpy).

Shared by the nodes and the offline CLI, so a bag replayed offline and through the nodes meets
exactly the same checks.
"""

import numpy as np

from obb_fabric.cell_geometry import BASE_FRAME  # the frame of every OBB and obstacle
from obb_fabric.pointcloud import MalformedCloudError, read_points
from obb_fabric.tf_buffer import TransformError


class CloudInputError(ValueError):
    """A cloud the pipelines cannot use; the message says why."""


def stamp_seconds(stamp) -> float:
    """Return a builtin_interfaces/Time as seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def cloud_pose(frame: str, stamp: float, camera_frame: str, camera_pose: np.ndarray,
               tf=None) -> np.ndarray:
    """Return T_base_frame (4x4) for a cloud in `frame` captured at `stamp` [s].

    base_link is the identity; a frame TF relates to base_link (`tf.lookup(target, source,
    stamp)`, see obb_fabric.tf_io) takes that transform; otherwise `camera_frame` falls back to
    `camera_pose` (the camera pose parameters). Raises CloudInputError for any other frame.
    """
    if frame == BASE_FRAME:
        return np.eye(4)
    reason = 'no TF listener'
    if tf is not None:
        try:
            return tf.lookup(BASE_FRAME, frame, stamp)
        except TransformError as error:
            reason = str(error)
    if frame == camera_frame:
        return camera_pose
    raise CloudInputError(f'cloud in unknown frame {frame!r}: TF does not relate it to '
                          f'{BASE_FRAME!r} ({reason}) and it is not the fallback '
                          f'camera_frame {camera_frame!r}; dropped')


def cloud_points(msg, camera_frame: str, camera_pose: np.ndarray, tf=None):
    """Return (points, pose): (H, W, 3) or (N, 3) float32 [m] and T_base_cloud (4x4).

    The pose comes from `cloud_pose` (TF, else the camera pose parameters for
    `camera_frame`). Raises CloudInputError naming the problem: unknown frame, missing
    fields, bad layout.
    """
    pose = cloud_pose(msg.header.frame_id, stamp_seconds(msg.header.stamp), camera_frame,
                      camera_pose, tf)
    try:
        points = read_points(msg, organized=True)
    except MalformedCloudError as error:
        raise CloudInputError(f'unreadable cloud: {error}; dropped') from None
    if points.shape[0] == 1:
        points = points[0]
    return points, pose
