"""The fabric OBB state S = (p_obb, l_obb, theta_obb) in R^7 (paper eqs 1-6), as NumPy.

S[..., 0:3] center [m, base_link], S[..., 3:6] extents along e_f^x, e_f^y, e_f^z [m],
S[..., 6] theta [rad]. The box axes (eq. 2): e_f^x = (cos t, 0, sin t), e_f^y = (0, -1, 0),
e_f^z = (sin t, 0, -cos t).
"""

import numpy as np

from obb_fabric.geometry import rotate

#: Dimensions of the state S and of an endpoint state (p, v) = (px, py, pz, vx, vy, vz).
STATE_DIM = 7
PV_DIM = 6

# Unit-box corner signs along (e_f^x, e_f^z), counter-clockwise in the x-z plane.
_SIGNS_XZ = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
_SIGNS_3D = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                     dtype=float)


def obb_axes(theta) -> np.ndarray:
    """Return the box axes as rows (..., 3, 3): e_f^x, e_f^y, e_f^z in base_link (eq. 2)."""
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    zero, one = np.zeros_like(c), np.ones_like(c)
    return np.stack([np.stack([c, zero, s], -1),
                     np.stack([zero, -one, zero], -1),
                     np.stack([s, zero, -c], -1)], -2)


def obb_corners_xz(state) -> np.ndarray:
    """Return the box's rectangle in the x-z plane as corners (..., 4, 2) [m], CCW."""
    state = np.asarray(state, dtype=float)
    theta = state[..., 6]
    ex = np.stack([np.cos(theta), np.sin(theta)], -1)[..., None, :]
    ez = np.stack([np.sin(theta), -np.cos(theta)], -1)[..., None, :]
    half_x = 0.5 * state[..., 3, None, None]
    half_z = 0.5 * state[..., 5, None, None]
    center = state[..., None, [0, 2]]
    return center + _SIGNS_XZ[:, :1] * half_x * ex + _SIGNS_XZ[:, 1:] * half_z * ez


def obb_corners_3d(state) -> np.ndarray:
    """Return the box's 8 corners (..., 8, 3) [m, base_link]."""
    state = np.asarray(state, dtype=float)
    axes = obb_axes(state[..., 6])                      # (..., 3, 3) rows = axes
    half = 0.5 * state[..., 3:6]                        # (..., 3)
    offsets = (_SIGNS_3D * half[..., None, :]) @ axes   # (..., 8, 3)
    return state[..., None, 0:3] + offsets


def obb_from_points(points: np.ndarray) -> np.ndarray:
    """Return S = (p_obb, l_obb, theta_obb) (7,) of the fabric points (N, 3) [m, base_link].

    Eq. 1: theta = atan2(z, x) of PCA's first eigenvector, signed so that z > 0 (a horizontal
    one, z = 0, signed so that x > 0: theta = 0, not pi); eq. 2: the box axes; eqs 3 and 5:
    extents and mid-points of the projections on each axis; eq. 4: the center. The one
    implementation: perception, the twin's ground truth and the baselines all use it.
    """
    points = np.asarray(points, dtype=np.float64)
    centered = points - points.mean(axis=0)
    # The scatter matrix by its six sums (no BLAS: see obb_fabric.geometry.rotate).
    scatter = np.array([[np.dot(centered[:, i], centered[:, j]) for j in range(3)]
                        for i in range(3)])
    _, vectors = np.linalg.eigh(scatter)
    first = vectors[:, -1]
    if first[2] < 0 or (first[2] == 0 and first[0] < 0):
        first = -first
    theta = np.arctan2(first[2], first[0])
    axes = obb_axes(theta)                       # rows e_f^x, e_f^y, e_f^z
    projections = rotate(axes, points)
    low, high = projections.min(axis=0), projections.max(axis=0)
    center = axes.T.dot(0.5 * (low + high))      # eq. 4: sum of d_i e_f^i
    return np.concatenate([center, high - low, [theta]])


def obb_to_msg(state, stamp, frame_id: str = 'base_link', point_count: int = 0,
               partial: bool = False):
    """Return an obb_fabric_msgs/FabricObb for the state (7,) at `stamp` (builtin Time)."""
    from obb_fabric_msgs.msg import FabricObb
    s = [float(v) for v in state]
    msg = FabricObb()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.center.x, msg.center.y, msg.center.z = s[0:3]
    msg.size.x, msg.size.y, msg.size.z = s[3:6]
    msg.theta = s[6]
    msg.point_count = int(point_count)
    msg.partial = bool(partial)
    return msg


def obb_from_msg(msg) -> np.ndarray:
    """Return the state (7,) of an obb_fabric_msgs/FabricObb."""
    return np.array([msg.center.x, msg.center.y, msg.center.z,
                     msg.size.x, msg.size.y, msg.size.z, msg.theta])
