"""Kinematic model of the DENSO VS-087 (6 axes), hanging from the cell's ceiling at base_link.

Source of the geometry and limits: DENSO's robot description of the VS-087 in the ROS 1 driver,
DENSORobot/denso_robot_ros, `denso_robot_descriptions/vs087_description/vs087_original.urdf`
(commit f48766a), the file DENSO's description generator writes from the controller's
parameters: every joint origin has rpy = 0, so the URDF's joint angles are the RC8's J1..J6
(denso_robot_control converts degrees to radians and nothing else). Joint origins [m] in the
parent joint's frame and axes:

    J1  (0, 0, 0.1975)      z     -170 .. 170 deg
    J2  (0.030, 0, 0.1975)  y     -100 .. 135 deg
    J3  (0, 0, 0.445)       y     -136 .. 153 deg
    J4  (-0.020, 0, 0.287)  z     -270 .. 270 deg
    J5  (0, 0, 0.143)       y     -120 .. 120 deg
    J6  (0, 0, 0.080)       z     -360 .. 360 deg   (its frame is the flange: tool0)

At J = 0 the arm points straight up along the robot's z axis.

Mounting (the project's decision, docs/driver.md): the paper's endpoint poses lie about 1 m
*below* base_link (z = -1.0 m at the start), beyond the VS-087's reach above a floor mount, so
the robot hangs from the ceiling with its mounting flange at the base_link origin: the robot's
own base frame is base_link turned 180 deg about x (`MOUNT`). The RC8 is set up with that base
transform, so the P poses it reports and takes are in base_link, X, Y, Z [mm] = 1000 x base_link
[m]; `forward` and `inverse` work in base_link [m] as well.

Orientation of a P pose: RX, RY, RZ [deg] are rotations about the fixed base axes X, then Y,
then Z (R = Rz(RZ) Ry(RY) Rx(RX)). Figure: bit 0 Righty (wrist centre in front of the J1 axis),
bit 1 Below (elbow below the shoulder-wrist line), bit 2 Flip (J5 < 0); the J4/J6 range bits of
the RC8 are not modelled. The Euler convention and the figure bits are DENSO's as documented
for RC8 programs; their exact sign conventions are UNVERIFIED on a robot.

Plain NumPy: no rclpy.
"""

import math

import numpy as np

#: Joint origins [m] in the parent frame (J1 in the robot base frame), from DENSO's URDF.
JOINT_ORIGINS = np.array([
    [0.0, 0.0, 0.1975],
    [0.030, 0.0, 0.1975],
    [0.0, 0.0, 0.445],
    [-0.020, 0.0, 0.287],
    [0.0, 0.0, 0.143],
    [0.0, 0.0, 0.080],
])
#: Rotation axis of each joint in its own frame.
JOINT_AXES = ('z', 'y', 'y', 'z', 'y', 'z')
#: Joint limits [rad], (6, 2): lower, upper (DENSO's URDF).
JOINT_LIMITS = np.array([
    [-2.96706, 2.96706],
    [-1.745329, 2.356194],
    [-2.373648, 2.670354],
    [-4.712389, 4.712389],
    [-2.094395, 2.094395],
    [-6.283185, 6.283185],
])
JOINT_NAMES = tuple(f'joint_{i}' for i in range(1, 7))
#: base_link <- robot base frame: the robot hangs, its z axis pointing down (see above).
MOUNT = np.diag([1.0, -1.0, -1.0, 1.0])
#: Figure bits (RC8 6-axis arm).
RIGHTY, BELOW, FLIP = 1, 2, 4
_MOUNT_INV = np.linalg.inv(MOUNT)

_SHOULDER = JOINT_ORIGINS[0] + JOINT_ORIGINS[1]       # J2 axis point at J1 = 0
_L2 = JOINT_ORIGINS[2, 2]                              # upper arm, J2 -> J3
_FOREARM = JOINT_ORIGINS[3] + JOINT_ORIGINS[4]         # J3 -> wrist centre (J5), in J3's frame
_L3 = float(np.hypot(_FOREARM[0], _FOREARM[2]))
_BETA = float(np.arctan2(_FOREARM[0], _FOREARM[2]))    # the forearm's lean in J3's frame
_FLANGE = JOINT_ORIGINS[5, 2]                          # wrist centre -> flange along tool z
_TOL = 1e-9
_TURN = 2 * math.pi


class KinematicsError(ValueError):
    """A pose the VS-087 cannot take: out of reach or outside the joint limits."""


def rot(axis: str, angle: float) -> np.ndarray:
    """3x3 rotation about 'x', 'y' or 'z' by `angle` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    if axis == 'x':
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == 'y':
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _check_q(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise ValueError(f'joint angles must be 6 finite values [rad], got {q!r}')
    return q


def within_limits(q, margin: float = 0.0) -> bool:
    """Tell whether every joint angle [rad] lies inside JOINT_LIMITS, shrunk by `margin` [rad]."""
    q = _check_q(q)
    low, high = JOINT_LIMITS[:, 0] + margin, JOINT_LIMITS[:, 1] - margin
    return bool(np.all(q >= low) and np.all(q <= high))


def forward(q, mount: np.ndarray = MOUNT) -> np.ndarray:
    """4x4 pose of the flange (tool0) in base_link [m] for joint angles `q` [rad] (6,).

    `mount` is base_link <- robot base (default: hanging, `MOUNT`); np.eye(4) gives the pose
    in the robot's own base frame.
    """
    q = _check_q(q)
    pose = np.array(mount, dtype=float)
    for origin, axis, angle in zip(JOINT_ORIGINS, JOINT_AXES, q, strict=True):
        step = np.eye(4)
        step[:3, :3] = rot(axis, angle)
        step[:3, 3] = origin
        pose = pose @ step
    return pose


def figure(q) -> int:
    """Return the RC8 figure (Righty/Below/Flip bits) of joint angles `q` [rad]."""
    q = _check_q(q)
    flange = forward(q, np.eye(4))
    wrist = flange[:3, 3] - _FLANGE * flange[:3, 2]
    reach = np.cos(q[0]) * wrist[0] + np.sin(q[0]) * wrist[1]
    fig = RIGHTY if reach >= _SHOULDER[0] else 0
    if np.sin(q[2] + _BETA) < 0:
        fig |= BELOW
    if q[4] < 0:
        fig |= FLIP
    return fig


def _wrap_near(angle: float, seed: float, low: float, high: float) -> float | None:
    """Return the 2*pi-equivalent of `angle` inside [low, high] closest to `seed`, or None."""
    nearest = angle + _TURN * round((seed - angle) / _TURN)
    best = None
    for a in (nearest, nearest - _TURN, nearest + _TURN):
        if low - _TOL <= a <= high + _TOL and (best is None or abs(a - seed) < abs(best - seed)):
            best = a
    return None if best is None else float(best)


def _solve(pose, seed, mount, fig: int | None = None) -> list[tuple[np.ndarray, int]]:
    """Every solution inside the limits with its figure (only `fig`'s if given), unsorted."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise ValueError('pose must be a finite 4x4 matrix [m]')
    local = _MOUNT_INV @ pose if mount is MOUNT else np.linalg.inv(mount) @ pose
    rotation, target = local[:3, :3], local[:3, 3]
    wrist = target - _FLANGE * rotation[:, 2]
    found = []
    base_angle = np.arctan2(wrist[1], wrist[0])
    for q1 in (base_angle, base_angle + np.pi):
        c1, s1 = np.cos(q1), np.sin(q1)
        r = c1 * wrist[0] + s1 * wrist[1] - _SHOULDER[0]
        v = wrist[2] - _SHOULDER[2]
        cos_elbow = (r * r + v * v - _L2 ** 2 - _L3 ** 2) / (2 * _L2 * _L3)
        if abs(cos_elbow) > 1 + 1e-12:
            continue
        elbow = float(np.arccos(np.clip(cos_elbow, -1.0, 1.0)))
        arm = (RIGHTY if r >= 0 else 0)
        if fig is not None and arm != fig & RIGHTY:
            continue
        for bend in (elbow, -elbow):
            if fig is not None and (np.sin(bend) < 0) != bool(fig & BELOW):
                continue
            q3 = bend - _BETA
            q2 = np.arctan2(r, v) - np.arctan2(_L3 * np.sin(bend), _L2 + _L3 * np.cos(bend))
            r03 = rot('z', q1) @ rot('y', q2 + q3)
            m = r03.T @ rotation
            s5 = np.hypot(m[0, 2], m[1, 2])
            elbow_bits = arm | (BELOW if np.sin(bend) < 0 else 0)
            for sign in (1.0, -1.0):
                if fig is not None and (sign < 0) != bool(fig & FLIP):
                    continue
                q5 = np.arctan2(sign * s5, m[2, 2])
                if s5 < 1e-9:  # wrist singularity: keep J4 at the seed, J6 takes the rest
                    q4 = seed[3]
                    q6 = np.arctan2(m[1, 0], m[0, 0]) - q4 if m[2, 2] > 0 else \
                        q4 - np.arctan2(m[1, 0], -m[0, 0])
                else:
                    q4 = np.arctan2(sign * m[1, 2], sign * m[0, 2])
                    q6 = np.arctan2(sign * m[2, 1], -sign * m[2, 0])
                raw = (q1, q2, q3, q4, q5, q6)
                q = [_wrap_near(a, s, lo, hi)
                     for a, s, (lo, hi) in zip(raw, seed, JOINT_LIMITS, strict=True)]
                if None not in q:
                    found.append((np.array(q), elbow_bits | (FLIP if q[4] < 0 else 0)))
    return found


def solutions(pose, q_seed=None, mount: np.ndarray = MOUNT) -> list[np.ndarray]:
    """Every joint solution [rad] of a flange pose (4x4, base_link, m) inside the limits.

    Up to 8 (shoulder front/back x elbow above/below x wrist flip/non-flip); J4 and J6, whose
    ranges exceed a turn, take the turn closest to `q_seed`. Sorted by distance to `q_seed`.
    """
    seed = np.zeros(6) if q_seed is None else _check_q(q_seed)
    found = [q for q, _ in _solve(pose, seed, mount)]
    found.sort(key=lambda q: float(np.sum((q - seed) ** 2)))
    return found


def inverse(pose, q_seed, mount: np.ndarray = MOUNT, fig: int | None = None) -> np.ndarray:
    """Joint angles [rad] (6,) that put the flange at `pose` (4x4, base_link, m).

    The solution closest to `q_seed` [rad]; with `fig`, the closest one of that figure (its
    Righty/Below/Flip bits). Raises KinematicsError when the pose is out of reach or no
    solution lies inside JOINT_LIMITS.
    """
    seed = _check_q(q_seed)
    wanted = None if fig is None else int(fig) & (RIGHTY | BELOW | FLIP)
    found = [(q, f) for q, f in _solve(pose, seed, mount, wanted) if wanted in (None, f)]
    if not found:
        where = np.round(np.asarray(pose, float)[:3, 3] * 1000.0, 1)
        what = f' in figure {fig}' if fig is not None else ''
        raise KinematicsError(f'flange pose at {where.tolist()} mm (base_link) is out of the '
                              f"VS-087's reach or joint limits{what}")
    return min(found, key=lambda qf: float(np.sum((qf[0] - seed) ** 2)))[0]


def pose_from_p(p) -> np.ndarray:
    """4x4 pose in base_link [m] of a P pose (X, Y, Z [mm], RX, RY, RZ [deg][, FIG])."""
    p = np.asarray(p, dtype=float)
    pose = np.eye(4)
    rx, ry, rz = np.radians(p[3:6])
    pose[:3, :3] = rot('z', rz) @ rot('y', ry) @ rot('x', rx)
    pose[:3, 3] = p[:3] / 1000.0
    return pose


def p_from_pose(pose, fig: float) -> list:
    """P pose [mm, deg, fig] of a 4x4 pose in base_link [m] (RY in [-90, 90] deg)."""
    pose = np.asarray(pose, dtype=float)
    r = pose[:3, :3]
    ry = np.arcsin(np.clip(-r[2, 0], -1.0, 1.0))
    if abs(r[2, 0]) < 1 - 1e-9:
        rx, rz = np.arctan2(r[2, 1], r[2, 2]), np.arctan2(r[1, 0], r[0, 0])
    else:  # gimbal lock: put the whole turn into RZ
        rx, rz = 0.0, np.arctan2(-r[0, 1], r[1, 1])
    return [*map(float, pose[:3, 3] * 1000.0), *map(float, np.degrees([rx, ry, rz])), float(fig)]


def rotation_angle(a, b) -> float:
    """Angle [rad] of the rotation between two 3x3 (or 4x4) orientations."""
    ra, rb = np.asarray(a, float)[:3, :3], np.asarray(b, float)[:3, :3]
    return float(np.arccos(np.clip((np.trace(ra.T @ rb) - 1) / 2, -1.0, 1.0)))
