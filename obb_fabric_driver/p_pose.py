"""The mapping between base_link positions and the RC8's Cartesian P-type pose.

A P pose is 7 numbers: X, Y, Z [mm] in the robot base frame, RX, RY, RZ [deg] and the figure
(arm configuration, an integer carried as a float). The robot base frame is base_link, so
X, Y, Z = 1000 * (x, y, z) of base_link [m]. The endpoint orientation is fixed during transport
(paper II-A): the bridge keeps the RX, RY, RZ and figure the controller reports at the start.
"""

import numpy as np

#: Millimetres per metre: P-pose X, Y, Z [mm] = base_link position [m] * MM_PER_M.
MM_PER_M = 1000.0
#: Number of values of a P pose.
P_POSE_SIZE = 7


def p_pose(position_m, orientation) -> list:
    """P pose [mm, deg, fig] of a base_link position [m] with `orientation` = (RX, RY, RZ, FIG)."""
    xyz = np.asarray(position_m, dtype=float) * MM_PER_M
    return [*map(float, xyz), *map(float, orientation)]


def position_m(pose) -> np.ndarray:
    """base_link position [m] of a P pose (or any sequence starting with X, Y, Z in mm)."""
    return np.asarray(pose[:3], dtype=float) / MM_PER_M


def orientation(pose) -> tuple:
    """(RX, RY, RZ, FIG) of a P pose."""
    if len(pose) != P_POSE_SIZE:
        raise ValueError(f'a P pose has {P_POSE_SIZE} values, got {len(pose)}')
    return tuple(float(x) for x in pose[3:])
