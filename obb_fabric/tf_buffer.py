"""A small TF buffer: static and timed transforms between named frames (no rclpy, no tf2).

tf2_ros is not on PyPI, so with the wheels the nodes keep their transforms here (fed from
tf2_msgs/TFMessage on `tf_static` and `tf`); obb_fabric.tf_io uses tf2_ros instead where it is
importable. Frames form a tree (each child has one parent, REP-105); a lookup walks both frames
up to their common ancestor. Transforms are 4x4 homogeneous matrices [m]; `T_a_b` maps
coordinates in frame b into frame a. Times are seconds of the publishing node's clock.
"""

import bisect
from collections import deque

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from obb_fabric.geometry import pose_matrix


class TransformError(LookupError):
    """No transform between two frames (unknown frame, no path, or no sample near the time)."""


def transform_matrix(translation, quaternion) -> np.ndarray:
    """4x4 transform of a translation [m] and a quaternion (x, y, z, w)."""
    return pose_matrix(translation, quaternion)


def matrix_quaternion(rotation) -> np.ndarray:
    """Quaternion (x, y, z, w), w >= 0, of a 3x3 rotation matrix."""
    q = Rotation.from_matrix(np.asarray(rotation, dtype=float)).as_quat()
    return q if q[3] >= 0.0 else -q


def message_matrix(transform) -> np.ndarray:
    """4x4 matrix of a geometry_msgs/Transform (or anything with .translation, .rotation)."""
    t, r = transform.translation, transform.rotation
    return transform_matrix((t.x, t.y, t.z), (r.x, r.y, r.z, r.w))


def _rigid_inverse(matrix: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform: (R^T, -R^T t); never singular, unlike a general inverse."""
    inverse = np.eye(4)
    inverse[:3, :3] = matrix[:3, :3].T
    inverse[:3, 3] = -matrix[:3, :3].T @ matrix[:3, 3]
    return inverse


def _interpolate(a: np.ndarray, b: np.ndarray, fraction: float) -> np.ndarray:
    """Transform a fraction of the way from a to b: linear translation, slerp rotation."""
    rotations = Rotation.from_matrix(np.stack([a[:3, :3], b[:3, :3]]))
    matrix = np.eye(4)
    matrix[:3, :3] = Slerp([0.0, 1.0], rotations)(fraction).as_matrix()
    matrix[:3, 3] = (1 - fraction) * a[:3, 3] + fraction * b[:3, 3]
    return matrix


class _Timed:
    """The recent samples of one timed transform, ordered by time."""

    def __init__(self, horizon: float):
        self.horizon = horizon
        self.times, self.matrices = deque(), deque()

    def add(self, stamp: float, matrix: np.ndarray) -> None:
        if self.times and stamp < self.times[-1]:   # out of order (a restarted bag): restart
            self.times.clear()
            self.matrices.clear()
        self.times.append(stamp)
        self.matrices.append(matrix)
        while self.times[-1] - self.times[0] > self.horizon:
            self.times.popleft()
            self.matrices.popleft()

    def at(self, stamp: float | None, tolerance: float) -> np.ndarray | None:
        """Return the transform at `stamp` (None: the newest), interpolated.

        None when `stamp` is outside the samples by more than `tolerance`.
        """
        if stamp is None:
            return self.matrices[-1]
        times = list(self.times)
        i = bisect.bisect_left(times, stamp)
        if 0 < i < len(times):
            t0, t1 = times[i - 1], times[i]
            return _interpolate(self.matrices[i - 1], self.matrices[i],
                                (stamp - t0) / (t1 - t0) if t1 > t0 else 0.0)
        nearest = 0 if i == 0 else len(times) - 1
        if abs(times[nearest] - stamp) <= tolerance:
            return self.matrices[nearest]
        return None


class TransformBuffer:
    """Static and timed transforms of a frame tree; `lookup` composes them.

    `horizon` [s] is how long timed samples are kept; `tolerance` [s] how far outside its
    samples a timed transform is still taken as its nearest sample.
    """

    def __init__(self, horizon: float = 10.0, tolerance: float = 0.1):
        self.horizon, self.tolerance = horizon, tolerance
        self._parent: dict[str, str] = {}
        self._static: dict[str, np.ndarray] = {}
        self._timed: dict[str, _Timed] = {}

    def set_transform(self, parent: str, child: str, matrix, stamp: float = 0.0,
                      static: bool = False) -> None:
        """Record T_parent_child; a static one holds at every time.

        Raises ValueError on an empty or equal frame name, or a matrix that is not finite (a NaN
        or infinite field, or a zero quaternion), so that no lookup ever returns one.
        """
        if not parent or not child or parent == child:
            raise ValueError(f'bad transform {parent!r} -> {child!r}')
        with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
            matrix = np.asarray(matrix, dtype=float)
        if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
            raise ValueError(f'transform {parent!r} -> {child!r} is not a finite 4x4 matrix')
        self._parent[child] = parent
        if static:
            self._static[child] = matrix
            self._timed.pop(child, None)
        else:
            self._static.pop(child, None)
            self._timed.setdefault(child, _Timed(self.horizon)).add(stamp, matrix)

    def add_message(self, msg, static: bool) -> int:
        """Record every transform of a tf2_msgs/TFMessage; return how many were valid."""
        count = 0
        for t in msg.transforms:
            parent, child = t.header.frame_id.lstrip('/'), t.child_frame_id.lstrip('/')
            try:
                self.set_transform(parent, child, message_matrix(t.transform),
                                   t.header.stamp.sec + 1e-9 * t.header.stamp.nanosec, static)
            except ValueError:
                continue
            count += 1
        return count

    def frames(self) -> set[str]:
        """Every frame named so far."""
        return set(self._parent) | set(self._parent.values())

    def _to_root(self, frame: str, stamp: float | None) -> list[tuple[str, np.ndarray]]:
        """[(ancestor, T_ancestor_frame)] from `frame` itself up to its root."""
        chain, matrix, seen = [(frame, np.eye(4))], np.eye(4), {frame}
        while frame in self._parent:
            if frame in self._static:
                step = self._static[frame]
            else:
                step = self._timed[frame].at(stamp, self.tolerance)
                if step is None:
                    raise TransformError(f'no transform {self._parent[frame]!r} -> {frame!r} '
                                       f'near t = {stamp:.3f} s')
            frame = self._parent[frame]
            if frame in seen:
                raise TransformError(f'the TF tree has a loop through {frame!r}')
            seen.add(frame)
            matrix = step @ matrix
            chain.append((frame, matrix))
        return chain

    def lookup(self, target: str, source: str, stamp: float | None = None) -> np.ndarray:
        """Return T_target_source at `stamp` [s] (None: the newest samples).

        Raises TransformError when a frame is unknown, the frames are in different trees, a
        timed transform on the path has no sample near `stamp`, or the chain is not finite (each
        transform is, but translations near the float limit can overflow when composed).
        """
        target, source = target.lstrip('/'), source.lstrip('/')
        if target == source:
            return np.eye(4)
        known = self.frames()
        for frame in (target, source):
            if frame not in known:
                raise TransformError(f'frame {frame!r} is unknown to TF (known: {sorted(known)})')
        up_source = {f: m for f, m in self._to_root(source, stamp)}   # ancestor -> T_anc_source
        for frame, t_frame_target in self._to_root(target, stamp):    # ancestor -> T_anc_target
            if frame in up_source:
                with np.errstate(invalid='ignore', over='ignore'):
                    result = _rigid_inverse(t_frame_target) @ up_source[frame]
                if not np.isfinite(result).all():
                    raise TransformError(f'the transform {target!r} -> {source!r} is not finite')
                return result
        raise TransformError(f'frames {target!r} and {source!r} are not connected by TF')
