"""Ground-truth fabric OBB of the twin: the paper's eqs 1-6 applied to the true mesh.

Kept apart from the perception package on purpose: the ground truth is an independent
implementation of the same equations, so perception's accuracy is measured against it.
"""

import numpy as np


def obb_from_points(points: np.ndarray) -> np.ndarray:
    """OBB state S = (cx, cy, cz, lx, ly, lz, theta) (7,) of points (N, 3) [m, rad, base_link].

    Eq. 1: theta = atan2(z, x) of the first principal axis signed so that z > 0; eqs 2-5: the
    extents along e_f^x = (cos, 0, sin), e_f^y = (0, -1, 0), e_f^z = (sin, 0, -cos) and the
    centre of the extents, expressed back in base_link.
    """
    points = np.asarray(points, dtype=float)
    centred = points - points.mean(axis=0)
    _, vectors = np.linalg.eigh(centred.T @ centred)
    first = vectors[:, -1]
    if first[2] < 0:
        first = -first
    theta = float(np.arctan2(first[2], first[0]))
    c, s = np.cos(theta), np.sin(theta)
    axes = np.array([[c, 0.0, s], [0.0, -1.0, 0.0], [s, 0.0, -c]])
    projected = points @ axes.T
    low, high = projected.min(axis=0), projected.max(axis=0)
    centre = axes.T @ (0.5 * (low + high))
    return np.concatenate([centre, high - low, [theta]])
