"""From a sensor_msgs/PointCloud2 to the array and pose the pure pipelines take (no rclpy).

Shared by the nodes and the offline CLI, so a bag replayed offline and through the nodes meets
exactly the same checks.
"""

import numpy as np

from obb_fabric.pointcloud import MalformedCloudError, read_points

#: The frame every OBB and obstacle is expressed in.
BASE_FRAME = 'base_link'


class CloudInputError(ValueError):
    """A cloud the pipelines cannot use; the message says why."""


def stamp_seconds(stamp) -> float:
    """Return a builtin_interfaces/Time as seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def cloud_points(msg, camera_frame: str, camera_pose: np.ndarray):
    """Return (points, pose): (H, W, 3) or (N, 3) float32 [m] and T_base_cloud (4x4).

    Accepts clouds in `camera_frame` (pose = camera_pose) or in base_link (identity). Raises
    CloudInputError naming the problem: unknown frame, missing fields, bad layout.
    """
    frame = msg.header.frame_id
    if frame == camera_frame:
        pose = camera_pose
    elif frame == BASE_FRAME:
        pose = np.eye(4)
    else:
        raise CloudInputError(f'cloud in unknown frame {frame!r} (expected {camera_frame!r} '
                              f'or {BASE_FRAME!r}); dropped')
    try:
        points = read_points(msg, organized=True)
    except MalformedCloudError as error:
        raise CloudInputError(f'unreadable cloud: {error}; dropped') from None
    if points.shape[0] == 1:
        points = points[0]
    return points, pose
