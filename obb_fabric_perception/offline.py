"""Perception over a recorded bag, and its accuracy against the twin's ground truth (no rclpy).

The same pure code as the nodes: `cloud_input.cloud_points`, `fabric_obb.fabric_obb`,
`obstacle.detect_obstacles`. Offline, every endpoint state of the bag is known before the
clouds are processed, so each capture stamp is bracketed by two states whenever the robot
was streaming (the node sees the same states, up to those that arrive after their cloud).

Ground truth (written by the twin): /sim/fabric_obb FabricObb of the true mesh at each capture
stamp, /sim/obstacles ObstacleArray of the true boxes. The twin's /sim/trial summary also
records the camera the bag was rendered with (`recorded_camera_pose`); its pose replaces the
configured one, so that bags of another camera (the T-shirt scenario's) are perceived right.
"""

import json
from dataclasses import dataclass

import numpy as np

from obb_fabric.bag import BagReader
from obb_fabric.cell_geometry import CAMERA_POSITION, CAMERA_QUATERNION
from obb_fabric.geometry import pose_matrix
from obb_fabric.obb import obb_from_msg
from obb_fabric_perception.cloud_input import CloudInputError, cloud_points, stamp_seconds
from obb_fabric_perception.endpoint_buffer import EndpointBuffer
from obb_fabric_perception.fabric_obb import FabricObbParams, fabric_obb
from obb_fabric_perception.obstacle import (
    DetectedObstacle,
    ObstacleParams,
    average_obstacles,
    detect_obstacles,
)

CLOUD_TOPIC = '/camera/points'
ENDPOINT_TOPIC = '/robot/endpoint'
TRUTH_OBB_TOPIC = '/sim/fabric_obb'
TRUTH_OBSTACLES_TOPIC = '/sim/obstacles'
TRIAL_TOPIC = '/sim/trial'


@dataclass
class FrameOBB:
    """One camera frame's perception result [s, m, rad, base_link]."""

    stamp: float
    state: np.ndarray | None
    point_count: int
    partial: bool
    reason: str | None = None
    #: The twin's true-mesh OBB at the same stamp, when the bag has one.
    truth: np.ndarray | None = None
    truth_partial: bool | None = None

    def as_dict(self) -> dict:
        """Return a JSON-ready dict, SI units."""
        out = {'stamp': self.stamp, 'point_count': self.point_count, 'partial': self.partial}
        if self.state is None:
            out['reason'] = self.reason
        else:
            out.update(center=self.state[:3].tolist(), size=self.state[3:6].tolist(),
                       theta=float(self.state[6]))
        if self.truth is not None:
            out['truth'] = {'center': self.truth[:3].tolist(), 'size': self.truth[3:6].tolist(),
                            'theta': float(self.truth[6]), 'partial': self.truth_partial}
        return out


def default_camera_pose() -> np.ndarray:
    """Return T_base_camera from the cell geometry (the nodes' parameter defaults)."""
    return pose_matrix(CAMERA_POSITION, CAMERA_QUATERNION)


def recorded_camera_pose(path) -> np.ndarray | None:
    """Return T_base_camera (4, 4) [m, base_link] recorded in the bag, or None.

    `obb-fabric sim collect` writes its camera under 'camera' in the /sim/trial summary
    (position [m] and quaternion (x, y, z, w) of the optical frame in base_link); a bag without
    it (a real cell's) gives None, and the configured pose applies.
    """
    for _, msg, _ in BagReader(path).messages([TRIAL_TOPIC]):
        camera = json.loads(msg.data).get('camera') or {}
        if {'position', 'quaternion'} <= camera.keys():
            return pose_matrix(camera['position'], camera['quaternion'])
        break
    return None


def bag_camera_pose(path) -> np.ndarray:
    """Return the bag's recorded camera pose, else the configured default (T_base_camera)."""
    pose = recorded_camera_pose(path)
    return default_camera_pose() if pose is None else pose


def _obstacle_from_msg(msg) -> DetectedObstacle:
    return DetectedObstacle(msg.x_min, msg.x_max, msg.min_corner.y, msg.max_corner.y, msg.z_max,
                            msg.min_corner.z, msg.point_count)


def bag_truth_obstacles(path) -> list[DetectedObstacle]:
    """Return the last /sim/obstacles of the bag (the true boxes), or []."""
    obstacles = []
    for _, msg, _ in BagReader(path).messages([TRUTH_OBSTACLES_TOPIC]):
        obstacles = [_obstacle_from_msg(o) for o in msg.obstacles]
    return obstacles


def bag_obstacles(path, params: ObstacleParams | None = None, frames: int = 5,
                  camera_frame: str = 'camera', camera_pose=None) -> list[DetectedObstacle]:
    """Detect the obstacles in the bag's first `frames` clouds, as obstacle_detector does.

    `camera_pose` None: the pose recorded in the bag, else the default (`bag_camera_pose`).
    """
    camera_pose = bag_camera_pose(path) if camera_pose is None else camera_pose
    params = params or ObstacleParams()
    detections = []
    for _, msg, _ in BagReader(path).messages([CLOUD_TOPIC]):
        try:
            points, pose = cloud_points(msg, camera_frame, camera_pose)
        except CloudInputError:
            continue
        detections.append(detect_obstacles(points, pose, params))
        if len(detections) >= frames:
            break
    return average_obstacles(detections) if detections else []


@dataclass
class BagFrame:
    """One cloud of a bag with what perception needs [s, m, base_link]."""

    stamp: float
    #: (H, W, 3) or (N, 3) float32 and T_base_cloud, or None with `error` when unusable.
    points: np.ndarray | None
    pose: np.ndarray | None
    #: Endpoint position at the capture stamp (None: no state near it).
    endpoint: np.ndarray | None
    error: str | None = None
    truth: np.ndarray | None = None
    truth_partial: bool | None = None


def bag_frames(path, camera_frame: str = 'camera', camera_pose=None,
               endpoint_tolerance: float = 0.1):
    """Yield a BagFrame per cloud of the bag, its endpoint and ground truth matched by stamp.

    `camera_pose` None: the pose recorded in the bag, else the default (`bag_camera_pose`).
    """
    camera_pose = bag_camera_pose(path) if camera_pose is None else camera_pose
    endpoints = EndpointBuffer(horizon=np.inf, tolerance=endpoint_tolerance)
    truth = {}
    reader = BagReader(path)
    for topic, msg, _ in reader.messages([ENDPOINT_TOPIC, TRUTH_OBB_TOPIC]):
        stamp = stamp_seconds(msg.header.stamp)
        if topic == ENDPOINT_TOPIC:
            p, v = msg.position, msg.velocity
            endpoints.add(stamp, (p.x, p.y, p.z), (v.x, v.y, v.z))
        else:
            truth[round(stamp, 4)] = (obb_from_msg(msg), bool(msg.partial))
    for _, msg, _ in reader.messages([CLOUD_TOPIC]):
        stamp = stamp_seconds(msg.header.stamp)
        true_state, true_partial = truth.get(round(stamp, 4), (None, None))
        frame = BagFrame(stamp, None, None, endpoints.at(stamp), truth=true_state,
                         truth_partial=true_partial)
        try:
            frame.points, frame.pose = cloud_points(msg, camera_frame, camera_pose)
        except CloudInputError as error:
            frame.error = str(error)
        yield frame


def perceive_bag(path, params: FabricObbParams | None = None, obstacles=(),
                 **frame_options) -> list[FrameOBB]:
    """Return one FrameOBB per cloud of the bag, with the ground truth where recorded.

    `obstacles` are DetectedObstacle cut out of the fabric region (as the node does with
    /obstacles); `frame_options` go to `bag_frames`.
    """
    params = params or FabricObbParams()
    boxes = [(o.min_corner(), o.max_corner()) for o in obstacles]
    results = []
    for frame in bag_frames(path, **frame_options):
        out = FrameOBB(frame.stamp, None, 0, False, frame.error, frame.truth, frame.truth_partial)
        if frame.endpoint is None:
            out.reason = 'no endpoint state near the capture time'
        elif frame.error is None:
            result = fabric_obb(frame.points, frame.pose, frame.endpoint, params, boxes)
            out.state, out.point_count = result.state, result.point_count
            out.partial, out.reason = result.partial, result.reason
        results.append(out)
    return results


def _stats(values) -> dict:
    values = np.abs(np.asarray(values, float))
    if values.size == 0:
        return {}
    return {'median': float(np.median(values)), 'p95': float(np.percentile(values, 95)),
            'max': float(values.max())}


def obb_accuracy(frames: list[FrameOBB]) -> dict:
    """Return error statistics of perceived vs true OBBs [mm, deg] for full and partial frames.

    Center: Euclidean distance; size: per axis (x, y, z of the box frame, signed errors
    summarized by their magnitude); theta: absolute difference.
    """
    out = {}
    for label, want_partial in (('full', False), ('partial', True)):
        pairs = [(f.state, f.truth) for f in frames
                 if f.state is not None and f.truth is not None and f.partial == want_partial]
        if not pairs:
            out[label] = {'frames': 0}
            continue
        est, true = (np.array(v) for v in zip(*pairs, strict=True))
        err = est - true
        out[label] = {
            'frames': len(pairs),
            'center_mm': _stats(1e3 * np.linalg.norm(err[:, :3], axis=1)),
            **{f'size_{axis}_mm': _stats(1e3 * err[:, 3 + i]) for i, axis in enumerate('xyz')},
            'size_bias_mm': (1e3 * err[:, 3:6].mean(axis=0)).tolist(),
            'theta_deg': _stats(np.degrees(err[:, 6])),
        }
    out['no_obb'] = sum(f.state is None for f in frames)
    out['frames'] = len(frames)
    flagged = [(f.partial, f.truth_partial) for f in frames
               if f.state is not None and f.truth_partial is not None]
    if flagged:
        out['partial_agreement'] = float(np.mean([a == b for a, b in flagged]))
    return out


def obstacle_accuracy(detected: list[DetectedObstacle], truth: list[DetectedObstacle]) -> list:
    """Return per true obstacle the nearest detection's bound errors [mm] (None: missed)."""
    rows = []
    for true in truth:
        if not detected:
            rows.append(None)
            continue
        best = min(detected, key=lambda d: np.linalg.norm(d.center() - true.center()))
        rows.append({'x_min_mm': 1e3 * (best.x_min - true.x_min),
                     'x_max_mm': 1e3 * (best.x_max - true.x_max),
                     'z_max_mm': 1e3 * (best.z_max - true.z_max),
                     'y_min_mm': 1e3 * (best.y_min - true.y_min),
                     'y_max_mm': 1e3 * (best.y_max - true.y_max)})
    return rows
