"""Obstacle detection from its horizontal top surface (paper V-C3, Fig. 9), no rclpy.

Pass-through (a box in base_link), then RANSAC planes, one after the other: each plane whose
normal is within a few degrees of z is split into connected patches, and each patch wide in
both x and y is an obstacle top. From its points: x_min, x_max (and y_min, y_max) and z_max
(the plane's median height: the maximum of noisy points would sit above the true top); the 3D
box reaches down to the floor.

Beyond the paper: a camera that sees the top obliquely may see part of it hidden behind the
hanging fabric (the twin's camera does, at the start position). The box's vertical side faces,
found by the same RANSAC loop, still show its full extent below the fabric: a side face that
reaches far down from the top and lies next to it widens the top's x and y bounds to its own.
The fabric itself never qualifies: it rises above the top and does not reach the floor. With
several boxes, a face next to two tops widens only the one whose height is nearest the face's
upper end (its own box's): the face of a lower box beside a taller one does not reach up to the
taller top, and would otherwise merge the two boxes into one.
"""

from dataclasses import dataclass

import numpy as np

from obb_fabric.cell_geometry import PAPER_CASES
from obb_fabric.geometry import transform_points
from obb_fabric.parameters import Settings, param


@dataclass(frozen=True)
class ObstacleParams(Settings):
    """Thresholds and sizes of obstacle detection [m unless named otherwise]."""

    #: Pass-through box [m, base_link]: below the endpoint's path, above the floor.
    passthrough_min: tuple = param(
        (-0.8, 0.0, PAPER_CASES[0].z_floor + 0.05),
        'pass-through box lower corner in base_link',
        'm')
    passthrough_max: tuple = param(
        (1.0, 0.9, -1.10), 'pass-through box upper corner in base_link', 'm')
    #: Pixel stride over an organized cloud, and voxel leaf size, before RANSAC.
    pixel_stride: int = param(1, 'pixel stride over an organized cloud before RANSAC', 'px')
    voxel_size: float = param(0.004, 'voxel leaf size before RANSAC', 'm')
    #: RANSAC: inlier distance to the plane, iterations, planes tried per frame.
    plane_distance: float = param(0.004, 'RANSAC inlier distance to the plane', 'm')
    ransac_iterations: int = param(300, 'RANSAC iterations per plane')
    max_planes: int = param(8, 'planes segmented per frame, one after the other')
    #: A plane is horizontal when its normal is within this angle of z [rad].
    horizontal_tolerance: float = param(
        np.radians(5.0), 'a plane is a top surface when its normal is within this of z', 'rad')
    #: Connected patch of a plane: neighbour distance, fewest points, narrowest x and y width.
    cluster_distance: float = param(
        0.015, 'neighbour distance that connects a top-surface patch', 'm')
    min_points: int = param(20, 'fewest points of a top-surface patch')
    min_width: float = param(0.03, 'narrowest x and y width of a top-surface patch', 'm')
    #: Side faces: widen a top's bounds with a vertical face reaching this far below it, lying
    #: within `side_max_gap` of it in x and y, and not rising above it.
    side_min_drop: float = param(
        0.2, 'a side face widening a top must reach this far below it', 'm')
    side_max_gap: float = param(
        0.1, 'a side face widening a top must lie within this of it in x and y', 'm')
    #: Floor height, the bottom of every detected box [m, base_link].
    floor_z: float = param(
        PAPER_CASES[0].z_floor, 'floor height, the bottom of each obstacle box, base_link', 'm')
    #: RANSAC seed, so a frame always gives the same answer.
    seed: int = param(0, 'RANSAC random seed (same frame, same answer)')


@dataclass(frozen=True)
class DetectedObstacle:
    """A box obstacle from its top surface [m, base_link]."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    z_max: float
    z_floor: float
    point_count: int

    def min_corner(self) -> np.ndarray:
        """Return the box's lower corner (x_min, y_min, z_floor)."""
        return np.array([self.x_min, self.y_min, self.z_floor])

    def max_corner(self) -> np.ndarray:
        """Return the box's upper corner (x_max, y_max, z_max)."""
        return np.array([self.x_max, self.y_max, self.z_max])

    def center(self) -> np.ndarray:
        """Return the center of the top surface."""
        return np.array([0.5 * (self.x_min + self.x_max), 0.5 * (self.y_min + self.y_max),
                         self.z_max])


def passthrough(cloud: np.ndarray, camera_pose: np.ndarray, params: ObstacleParams) -> np.ndarray:
    """Return the finite points of the pass-through box (N, 3) [m, base_link]."""
    if cloud.ndim == 3:
        cloud = cloud[::params.pixel_stride, ::params.pixel_stride]
    points = transform_points(camera_pose, cloud.reshape(-1, 3))
    keep = np.all((points >= params.passthrough_min) & (points <= params.passthrough_max), axis=1)
    return points[keep]


def _top(patch: np.ndarray, params: ObstacleParams):
    """Return (lower (3,), upper (3,), z_max) of a horizontal patch wide enough, or None."""
    lower, upper = patch.min(axis=0), patch.max(axis=0)
    if len(patch) < params.min_points or np.any(upper[:2] - lower[:2] < params.min_width):
        return None
    return lower, upper, float(np.median(patch[:, 2]))


def _fits(side, top, params: ObstacleParams) -> bool:
    """Whether a side face (lower, upper) may widen a top (lower, upper, z_max).

    It must lie next to the top in x and y, reach far below it and not rise above it.
    """
    (side_lower, side_upper), (lower, upper, z_max) = side, top
    return bool(side_upper[2] <= z_max + 2.0 * params.plane_distance
                and side_lower[2] <= z_max - params.side_min_drop
                and np.all(side_upper[:2] >= lower[:2] - params.side_max_gap)
                and np.all(side_lower[:2] <= upper[:2] + params.side_max_gap))


def _widened(patches: list, sides: list, params: ObstacleParams) -> list:
    """Return the DetectedObstacle of each wide-enough top patch, widened by its side faces.

    A face that fits several tops widens the one whose z_max is nearest its upper end.
    """
    tops = [(patch, top) for patch in patches if (top := _top(patch, params)) is not None]
    bounds = [[top[0][:2].copy(), top[1][:2].copy()] for _, top in tops]
    for side in sides:
        fitting = [i for i, (_, top) in enumerate(tops) if _fits(side, top, params)]
        if fitting:
            owner = min(fitting, key=lambda i: abs(tops[i][1][2] - side[1][2]))
            bounds[owner][0] = np.minimum(bounds[owner][0], side[0][:2])
            bounds[owner][1] = np.maximum(bounds[owner][1], side[1][:2])
    return [DetectedObstacle(float(lower[0]), float(upper[0]), float(lower[1]), float(upper[1]),
                             top[2], params.floor_z, len(patch))
            for (patch, top), (lower, upper) in zip(tops, bounds, strict=True)]


def _patches(cloud, params: ObstacleParams) -> list:
    """Split a plane's points into connected patches (arrays (K, 3)) of enough points."""
    labels = np.asarray(cloud.cluster_dbscan(params.cluster_distance, 5))
    points = np.asarray(cloud.points)
    patches = [points[labels == label] for label in range(labels.max() + 1)]
    return [patch for patch in patches if len(patch) >= params.min_points]


def detect_obstacles(cloud: np.ndarray, camera_pose: np.ndarray,
                     params: ObstacleParams = ObstacleParams()) -> list[DetectedObstacle]:
    """Return the obstacles seen in one frame (organized or not) [m, base_link].

    `cloud` (H, W, 3) or (N, 3) [m, camera frame]; `camera_pose` T_base_camera (4x4).
    """
    import open3d as o3d
    cloud = np.asarray(cloud)
    if cloud.size == 0 or cloud.shape[-1] != 3:
        return []
    points = passthrough(cloud, camera_pose, params)
    if len(points) < params.min_points:
        return []
    remaining = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    remaining = remaining.voxel_down_sample(params.voxel_size)
    o3d.utility.random.seed(params.seed)
    tops, sides = [], []
    for _ in range(params.max_planes):
        if len(remaining.points) < max(params.min_points, 3):
            break
        model, inliers = remaining.segment_plane(params.plane_distance, 3,
                                                 params.ransac_iterations)
        if len(inliers) < params.min_points:
            break
        normal_z = abs(model[2]) / np.linalg.norm(model[:3])
        plane = remaining.select_by_index(inliers)
        if normal_z >= np.cos(params.horizontal_tolerance):
            tops += _patches(plane, params)
        elif normal_z <= np.sin(params.horizontal_tolerance):
            sides += [(patch.min(axis=0), patch.max(axis=0)) for patch in _patches(plane, params)]
        remaining = remaining.select_by_index(inliers, invert=True)
    return sorted(_widened(tops, sides, params), key=lambda o: o.x_min)


def average_obstacles(frames: list[list[DetectedObstacle]],
                      match_distance: float = 0.05) -> list[DetectedObstacle]:
    """Return the median obstacle over several frames' detections [m, base_link].

    Detections whose top centers lie within `match_distance` [m] are one obstacle; an
    obstacle seen in fewer than half the frames is dropped as spurious.
    """
    groups: list[list[DetectedObstacle]] = []
    for detections in frames:
        for obstacle in detections:
            for group in groups:
                if np.linalg.norm(group[0].center() - obstacle.center()) < match_distance:
                    group.append(obstacle)
                    break
            else:
                groups.append([obstacle])
    averaged = []
    for group in groups:
        if 2 * len(group) < len(frames):
            continue
        fields = np.array([[o.x_min, o.x_max, o.y_min, o.y_max, o.z_max] for o in group])
        median = np.median(fields, axis=0)
        averaged.append(DetectedObstacle(*map(float, median), group[0].z_floor,
                                         int(np.median([o.point_count for o in group]))))
    return sorted(averaged, key=lambda o: o.x_min)


class LatchedDetection:
    """The obstacle_detector's run: detections of `frames` frames, their median latched.

    After every `frames` frames (`add`) the median is taken. An obstacle found ends the run
    (`done`); none found ends it too unless `retry`, and the empty result is published only
    once. `reset` starts a fresh run (the node's `redetect`).
    """

    def __init__(self, frames: int, retry: bool):
        """Start a run over `frames` frames; `retry`: go on while nothing is found."""
        self.frames_to_average, self.retry = frames, retry
        self.reset()

    def reset(self) -> None:
        """Forget the frames and the outcome: a fresh run."""
        self.frames, self.done, self.published_empty = [], False, False

    def add(self, detected: list) -> tuple | None:
        """Add one frame's detections; None while collecting, else (median, publish it).

        The median is a list of DetectedObstacle (empty when none was found); publish is
        false for an empty result already published in this run.
        """
        self.frames.append(detected)
        if len(self.frames) < self.frames_to_average:
            return None
        obstacles = average_obstacles(self.frames)
        self.frames = []
        self.done = bool(obstacles) or not self.retry
        publish = bool(obstacles) or not self.published_empty
        if publish:
            self.published_empty = not obstacles
        return obstacles, publish
