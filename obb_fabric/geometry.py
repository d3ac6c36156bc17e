"""Rigid transforms of points and boxes, as NumPy (no rclpy): the geometry every layer shares.

A pose is a 4x4 homogeneous matrix T_parent_child [m]; points are arrays (..., 3) [m].
"""

import numpy as np
from scipy.spatial.transform import Rotation


def pose_matrix(position, quaternion_xyzw) -> np.ndarray:
    """Return the 4x4 pose from a position [m] and a quaternion (x, y, z, w)."""
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat(np.asarray(quaternion_xyzw, dtype=float)).as_matrix()
    pose[:3, 3] = np.asarray(position, dtype=float)
    return pose


def rotate(matrix: np.ndarray, points: np.ndarray, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Return matrix @ p + offset for points (..., 3), in the points' float dtype.

    Written out per column: a (N, 3) @ (3, 3) product goes through multi-threaded BLAS,
    which on a loaded 2-core machine costs 5-50 times more than these nine multiply-adds.
    """
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    dtype = points.dtype if np.issubdtype(points.dtype, np.floating) else np.float64
    m = np.asarray(matrix, dtype=dtype)
    o = np.asarray(offset, dtype=dtype)
    return np.stack([m[i, 0] * x + m[i, 1] * y + m[i, 2] * z + o[i] for i in range(3)], axis=-1)


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply the 4x4 `pose` to points (..., 3); returns float64 [m]."""
    return rotate(pose[:3, :3], np.asarray(points, dtype=np.float64), pose[:3, 3])


def box_corners(lower, upper) -> np.ndarray:
    """Return the 8 corners (8, 3) of the axis-aligned box [lower, upper]."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    return np.array([[(lower, upper)[i][0], (lower, upper)[j][1], (lower, upper)[k][2]]
                     for i in (0, 1) for j in (0, 1) for k in (0, 1)])
