"""The OBB dataset: (p, v, S) per camera frame along recorded trajectories, and its windows.

Built from MCAP bags (`obb-fabric sim collect`, or a real `ros2 bag record`) through the same
perception code the `fabric_perception` node runs (never the twin's ground truth): each
/camera/points frame becomes a box S at the cloud's capture stamp, with the endpoint position and
velocity interpolated linearly from /robot/endpoint to that stamp. The camera pose is the one
the bag records (`obb_fabric_perception.offline.recorded_camera_pose`: the twin's /sim/trial
summary names its camera, e.g. the T-shirt scenario's), else the configured one. Frames
flagged partial (fabric not fully in view) and frames without a box are dropped, as in the paper
(V-C1); a trajectory is cut into contiguous segments where a frame is missing. With
`partial='truth'` (twin bags only) such a frame takes the bag's true box (/sim/fabric_obb)
instead: the twin's camera loses the fabric near the goal, so without them no window shows the
deceleration, the stop and the back-swing, which the planner's candidates end with (issue 14
found the model ~100 mm optimistic there). A real cell gets those frames from a view that
covers the goal. Each kept frame
also keeps up to `n_points` of its fabric points (NaN-padded) for the point-coverage metrics.

On disk (`save` / `load`, npz): state (N, 7), pv (N, 6), time (N,) [s since the bag's first
frame], traj (N,) index into the per-trajectory arrays traj_name, traj_split ('train' | 'val' |
'test') and traj_fabric, and points (N, K, 3) float32 [m, base_link]. All SI, base_link.
"""

import json
import pathlib
from dataclasses import dataclass

import numpy as np
import yaml
from tqdm import tqdm

from obb_fabric.geometry import pose_matrix
from obb_fabric.obb import obb_from_msg
from obb_fabric.parameters import from_values
from obb_fabric.paths import config_dir
from obb_fabric_perception.cloud_input import cloud_points
from obb_fabric_perception.fabric_obb import FabricObbParams, fabric_obb
from obb_fabric_perception.parameter_specs import FabricPerceptionParams
from obb_fabric_predictor.rollout import CAMERA_PERIOD

SPLITS = ('train', 'val', 'test')
#: What a frame the camera does not see whole becomes: dropped, or the twin's true box.
PARTIAL_FRAMES = ('drop', 'truth')
#: The twin bags' true box of the mesh at each camera stamp (obb_fabric_sim.collect).
TRUTH_TOPIC = '/sim/fabric_obb'
#: A gap between frames longer than this many camera periods starts a new segment.
GAP_PERIODS = 1.5


@dataclass
class Windows:
    """Windows: past (N, L, 7) / (N, L, 6), next endpoint (N, H, 6), target (N, H, 7), H = k L."""

    past_s: np.ndarray
    past_pv: np.ndarray
    next_pv: np.ndarray
    next_s: np.ndarray
    #: Index of each target frame into the dataset's rows (N, H), for the point metrics.
    rows: np.ndarray

    def __len__(self) -> int:
        """Return the number of windows."""
        return len(self.past_s)


class FabricDataset:
    """Frames of many trajectories with their split; see the module docstring for the arrays."""

    def __init__(self, state, pv, time, traj, points, traj_name, traj_split, traj_fabric,
                 meta=None):
        self.state = np.asarray(state, dtype=np.float64)
        self.pv = np.asarray(pv, dtype=np.float64)
        self.time = np.asarray(time, dtype=np.float64)
        self.traj = np.asarray(traj, dtype=np.int64)
        self.points = np.asarray(points, dtype=np.float32)
        self.traj_name = np.asarray(traj_name, dtype=str)
        self.traj_split = np.asarray(traj_split, dtype=str)
        self.traj_fabric = np.asarray(traj_fabric, dtype=str)
        self.meta = dict(meta or {})
        n = len(self.state)
        if not (self.state.shape == (n, 7) and self.pv.shape == (n, 6)
                and self.time.shape == self.traj.shape == (n,) and len(self.points) == n):
            raise ValueError('dataset arrays disagree in length or shape')

    # --- persistence -------------------------------------------------------------------------
    def save(self, path) -> pathlib.Path:
        """Write the dataset as a compressed npz; returns the path."""
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, 'wb') as f:  # a file object keeps numpy from appending '.npz'
            np.savez_compressed(f, state=self.state, pv=self.pv, time=self.time, traj=self.traj,
                                points=self.points, traj_name=self.traj_name,
                                traj_split=self.traj_split, traj_fabric=self.traj_fabric,
                                meta=json.dumps(self.meta))
        return path

    @classmethod
    def load(cls, path) -> 'FabricDataset':
        """Read a dataset written by `save`."""
        with np.load(path, allow_pickle=False) as z:
            return cls(z['state'], z['pv'], z['time'], z['traj'], z['points'], z['traj_name'],
                       z['traj_split'], z['traj_fabric'], json.loads(str(z['meta'])))

    @classmethod
    def concatenate(cls, parts) -> 'FabricDataset':
        """Join datasets (their trajectories renumbered, splits kept)."""
        parts = list(parts)
        offsets = np.cumsum([0] + [len(p.traj_name) for p in parts])
        k = max(p.points.shape[1] for p in parts)
        points = [np.pad(p.points, ((0, 0), (0, k - p.points.shape[1]), (0, 0)),
                         constant_values=np.nan) for p in parts]
        cat = np.concatenate
        return cls(cat([p.state for p in parts]), cat([p.pv for p in parts]),
                   cat([p.time for p in parts]),
                   cat([p.traj + o for p, o in zip(parts, offsets, strict=False)]), cat(points),
                   cat([p.traj_name for p in parts]), cat([p.traj_split for p in parts]),
                   cat([p.traj_fabric for p in parts]), parts[0].meta if parts else {})

    # --- views -------------------------------------------------------------------------------
    def trajectory_ids(self, split: str | None = None) -> np.ndarray:
        """Return the indices of the trajectories in `split` (all when None)."""
        ids = np.arange(len(self.traj_name))
        return ids if split is None else ids[self.traj_split == split]

    def segments(self, split: str | None = None) -> list[np.ndarray]:
        """Row indices of each contiguous run of frames (time order) in `split`."""
        out = []
        for t in self.trajectory_ids(split):
            rows = np.flatnonzero(self.traj == t)
            rows = rows[np.argsort(self.time[rows], kind='stable')]
            breaks = np.flatnonzero(np.diff(self.time[rows]) > GAP_PERIODS * CAMERA_PERIOD) + 1
            out.extend(r for r in np.split(rows, breaks) if len(r))
        return out

    def windows(self, split: str | None, window: int, horizon: int = 1) -> Windows:
        """Every window of `split`'s segments: L observed, then `horizon` * L predicted frames."""
        span = (1 + horizon) * window
        idx = [seg[i:i + span] for seg in self.segments(split)
               for i in range(len(seg) - span + 1)]
        idx = np.array(idx, dtype=np.int64).reshape(-1, span)
        past, nxt = idx[:, :window], idx[:, window:]
        return Windows(self.state[past], self.pv[past], self.pv[nxt], self.state[nxt], nxt)

    def subset(self, trajectories) -> 'FabricDataset':
        """Return the dataset restricted to some trajectories (renumbered, order kept)."""
        trajectories = np.asarray(trajectories, dtype=np.int64)
        keep = np.isin(self.traj, trajectories)
        renumber = np.full(len(self.traj_name), -1)
        renumber[trajectories] = np.arange(len(trajectories))
        return FabricDataset(self.state[keep], self.pv[keep], self.time[keep],
                             renumber[self.traj[keep]], self.points[keep],
                             self.traj_name[trajectories], self.traj_split[trajectories],
                             self.traj_fabric[trajectories], self.meta)

    def summary(self) -> dict:
        """Count the trajectories, frames and windows (L = 5) per split."""
        out = {}
        for split in SPLITS:
            ids = self.trajectory_ids(split)
            out[split] = {'trajectories': int(len(ids)),
                          'frames': int(np.isin(self.traj, ids).sum()),
                          'windows': len(self.windows(split, 5))}
        return out


def assign_splits(n: int, val_fraction: float, test_fraction: float, seed: int) -> np.ndarray:
    """Return split labels for n trajectories, drawn by a seeded permutation.

    Counts are rounded, with at least one val/test trajectory when its fraction is positive
    and n > 2.
    """
    n_test = min(n, int(round(test_fraction * n)) or (1 if test_fraction > 0 and n > 2 else 0))
    n_val = min(n - n_test,
                int(round(val_fraction * n)) or (1 if val_fraction > 0 and n > 2 else 0))
    labels = np.array(['train'] * n, dtype='<U5')
    order = np.random.default_rng(seed).permutation(n)
    labels[order[:n_test]] = 'test'
    labels[order[n_test:n_test + n_val]] = 'val'
    return labels


def subsample_points(points: np.ndarray, n_points: int) -> np.ndarray:
    """Up to n_points of (M, 3) evenly spread over the array, NaN-padded to (n_points, 3)."""
    out = np.full((n_points, 3), np.nan, dtype=np.float32)
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if len(points):
        pick = np.unique(np.linspace(0, len(points) - 1, min(n_points, len(points))).astype(int))
        out[:len(pick)] = points[pick]
    return out


def interpolate_endpoint(stamps, positions, velocities, at) -> np.ndarray:
    """Endpoint (p, v) (6,) at time `at` by linear interpolation of samples at `stamps` [s]."""
    pv = np.concatenate([positions, velocities], axis=1)
    return np.array([np.interp(at, stamps, pv[:, k]) for k in range(6)])


def _stamp_s(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def frames_from_bag(path, perceive, n_points: int = 256, cloud_topic: str = '/camera/points',
                    endpoint_topic: str = '/robot/endpoint', partial: str = 'drop'):
    """Yield (time [s], S (7,), pv (6,), points (n_points, 3)) for each usable frame of a bag.

    `perceive(cloud_msg, endpoint_position) -> (S, fabric_points, partial) | None` is the
    perception step (`perception_step()` gives the nodes' own); frames outside the span of the
    endpoint samples are skipped. Partial and failed frames are skipped (`partial='drop'`) or
    take the box the bag's /sim/fabric_obb has at the cloud's stamp (`partial='truth'`, with
    the perceived points if any); a bag without that topic raises ValueError.
    """
    from obb_fabric.bag import BagReader  # rclpy (serialization): only where bags are used
    if partial not in PARTIAL_FRAMES:
        raise ValueError(f'partial must be one of {PARTIAL_FRAMES}, not {partial!r}')
    reader = BagReader(path)
    truth = {}
    if partial == 'truth':
        truth = {_stamp_ns(m.header.stamp): obb_from_msg(m)
                 for _, m, _ in reader.messages([TRUTH_TOPIC])}
        if not truth:
            raise ValueError(f'{path}: partial=truth needs {TRUTH_TOPIC} (a twin bag)')
    samples = [(_stamp_s(m.header.stamp), (m.position.x, m.position.y, m.position.z),
                (m.velocity.x, m.velocity.y, m.velocity.z))
               for _, m, _ in reader.messages([endpoint_topic])]
    if len(samples) < 2:
        raise ValueError(f'{path}: fewer than two {endpoint_topic} messages')
    samples.sort(key=lambda s: s[0])
    stamps = np.array([s[0] for s in samples])
    positions = np.array([s[1] for s in samples])
    velocities = np.array([s[2] for s in samples])
    for _, cloud, _ in reader.messages([cloud_topic]):
        t = _stamp_s(cloud.header.stamp)
        if not stamps[0] <= t <= stamps[-1]:
            continue
        pv = interpolate_endpoint(stamps, positions, velocities, t)
        result = perceive(cloud, pv[:3])
        state, fabric_points, cut = result if result is not None else (None, (), True)
        if cut:
            state = truth.get(_stamp_ns(cloud.header.stamp))
            if state is None:
                continue
        yield t, np.asarray(state, dtype=np.float64), pv, subsample_points(fabric_points,
                                                                           n_points)


def perception_step(fabric_size=None, camera_pose=None):
    """Return the `fabric_perception` node's own cloud -> box step as a `perceive` callable.

    Same functions (cloud_input.cloud_points, fabric_obb.fabric_obb) and same parameters: the
    declared defaults overlaid with config/fabric_perception.yaml, as the node gets them;
    `fabric_size` (width, height) [m] overrides the fabric's size for another fabric and
    `camera_pose` (T_base_camera (4, 4) [m]) the configured camera pose. Bags of the training
    protocol hold no obstacle, so none is cut out.
    """
    values = {}
    path = config_dir() / 'fabric_perception.yaml'
    if path.is_file():
        values.update(yaml.safe_load(path.read_text())['fabric_perception']['ros__parameters'])
    if fabric_size is not None:
        values['fabric_width'], values['fabric_height'] = map(float, fabric_size)
    values = vars(from_values(FabricPerceptionParams, values))
    params = from_values(FabricObbParams, values)
    if camera_pose is None:
        camera_pose = pose_matrix(values['camera_position'], values['camera_quaternion'])

    def perceive(cloud, endpoint):
        points, pose = cloud_points(cloud, values['camera_frame'], camera_pose)
        result = fabric_obb(points, pose, endpoint, params)
        return None if result.state is None else (result.state, result.points, result.partial)

    return perceive


def build_dataset(bag_paths, perceive=None, fabric: str = 'A', val_fraction: float = 0.15,
                  test_fraction: float = 0.0, seed: int = 0, n_points: int = 256,
                  progress: bool = True, fabric_size=None, partial: str = 'drop'
                  ) -> FabricDataset:
    """Build a dataset from bags (one trajectory each), split by trajectory with `seed`.

    partial: 'drop' the frames the camera does not see whole, or take the twin's 'truth' box
    for them (frames_from_bag).

    `perceive` defaults to `perception_step(fabric_size, pose)` with each bag's recorded camera
    pose (None, the configured one, for a bag without it).
    """
    from obb_fabric_perception.offline import recorded_camera_pose  # bags: rclpy
    bag_paths = [pathlib.Path(p) for p in bag_paths]
    rows = []
    for k, path in enumerate(tqdm(bag_paths, desc='bags', disable=not progress)):
        step = perceive or perception_step(fabric_size, recorded_camera_pose(path))
        frames = list(frames_from_bag(path, step, n_points, partial=partial))
        t0 = frames[0][0] if frames else 0.0
        rows.extend((k, t - t0, s, pv, pts) for t, s, pv, pts in frames)
    if not rows:
        raise ValueError('no usable frame in the given bags')
    traj, time, state, pv, points = (np.array([r[i] for r in rows]) for i in (0, 1, 2, 3, 4))
    return FabricDataset(state, pv, time, traj, points, [p.stem for p in bag_paths],
                         assign_splits(len(bag_paths), val_fraction, test_fraction, seed),
                         [fabric] * len(bag_paths),
                         {'seed': seed, 'val_fraction': val_fraction,
                          'test_fraction': test_fraction, 'n_points': n_points,
                          'partial': partial,
                          'bags': [str(p) for p in bag_paths]})
