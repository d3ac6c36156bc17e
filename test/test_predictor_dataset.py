"""Dataset building from an MCAP bag through the perception code, windows, splits, save/load."""

import json

import numpy as np
import pytest

from obb_fabric.bag import BagWriter
from obb_fabric.pointcloud import make_cloud
from obb_fabric_predictor.dataset import (
    FabricDataset,
    assign_splits,
    build_dataset,
    frames_from_bag,
    interpolate_endpoint,
)
from obb_fabric_predictor.fabric_predictor_node import seconds_stamp
from obb_fabric_predictor.rollout import CAMERA_PERIOD
from obb_fabric_predictor.synthetic import synthetic_dataset

T0 = 1_000.0  # bag start [s since epoch]
TILTS = np.radians([0.0, 0.0, 5.0, 12.0, 20.0, 25.0, 20.0, 10.0])
SPEED = -0.2  # endpoint x velocity [m/s]


def endpoint_at(t):
    return np.array([0.35 + SPEED * (t - T0), 0.45, -1.0])


def write_sheet_bag(path, camera, trial=None):
    """Write a bag of a sheet of known tilt moving along x: 125 Hz endpoint, 13 Hz camera.

    `camera` is a SyntheticCamera; `trial` a dict written as the twin's /sim/trial summary.
    """
    from obb_fabric_msgs.msg import EndpointState
    from std_msgs.msg import String

    from obb_fabric_perception.synthetic_scene import SheetPose
    with BagWriter(path) as bag:
        if trial is not None:
            bag.write('/sim/trial', String(data=json.dumps(trial)), int(T0 * 1e9), 'latched')
        for t in T0 + np.arange(0, len(TILTS) * CAMERA_PERIOD + 0.05, 1 / 125):
            msg = EndpointState()
            msg.header.stamp = seconds_stamp(t)
            msg.header.frame_id = 'base_link'
            msg.position.x, msg.position.y, msg.position.z = endpoint_at(t)
            msg.velocity.x = SPEED
            bag.write('/robot/endpoint', msg, int(t * 1e9))
        for k, tilt in enumerate(TILTS):
            t = T0 + 0.01 + k * CAMERA_PERIOD
            sheet = SheetPose(endpoint=tuple(endpoint_at(t)), tilt=float(tilt))
            cloud = make_cloud(camera.render(sheet, seed=k), 'camera', seconds_stamp(t))
            bag.write('/camera/points', cloud, int(t * 1e9), qos='sensor')
    return path


@pytest.fixture(scope='module')
def sheet_bag(tmp_path_factory):
    """Write the sheet bag seen by the default camera, without a /sim/trial summary."""
    from obb_fabric_perception.synthetic_scene import SyntheticCamera
    return write_sheet_bag(tmp_path_factory.mktemp('bag') / 'sheet.mcap',
                           SyntheticCamera(width=400, height=300))


def test_bag_to_dataset_through_perception(sheet_bag, tmp_path):
    dataset = build_dataset([sheet_bag], val_fraction=0, n_points=64, progress=False)
    assert len(dataset.state) == len(TILTS)
    np.testing.assert_allclose(dataset.time, np.arange(len(TILTS)) * CAMERA_PERIOD, atol=1e-6)
    # The endpoint interpolated to each capture stamp.
    np.testing.assert_allclose(dataset.pv[:, 0], [endpoint_at(T0 + 0.01 + k * CAMERA_PERIOD)[0]
                                                  for k in range(len(TILTS))], atol=1e-6)
    np.testing.assert_allclose(dataset.pv[:, 3], SPEED, atol=1e-9)
    # The perceived box follows the known sheet: theta = pi/2 + tilt within a degree.
    np.testing.assert_allclose(dataset.state[:, 6], np.pi / 2 + TILTS, atol=np.radians(1.0))
    assert np.all(np.isfinite(dataset.points[:, 0]))
    again = FabricDataset.load(dataset.save(tmp_path / 'd.npz'))
    np.testing.assert_array_equal(again.state, dataset.state)
    np.testing.assert_array_equal(again.points, dataset.points)
    assert list(again.traj_split) == ['train']


def test_windows_respect_segments_and_gaps():
    data = synthetic_dataset(3, seed=0, val_fraction=0, test_fraction=0)
    n = [int((data.traj == t).sum()) for t in range(3)]
    assert len(data.windows('train', 5)) == sum(k - 9 for k in n)
    # Drop one frame in the middle of trajectory 0: it splits into two segments.
    keep = np.ones(len(data.state), bool)
    keep[np.flatnonzero(data.traj == 0)[12]] = False
    cut = FabricDataset(data.state[keep], data.pv[keep], data.time[keep], data.traj[keep],
                        data.points[keep], data.traj_name, data.traj_split, data.traj_fabric)
    assert len(cut.segments('train')) == 4
    w = cut.windows('train', 5)
    assert len(w) == (12 - 9) + (n[0] - 13 - 9) + sum(k - 9 for k in n[1:])
    # No window spans the missing frame: its targets are consecutive frames.
    np.testing.assert_allclose(np.diff(cut.time[w.rows], axis=1), CAMERA_PERIOD)


def test_split_is_by_trajectory_and_seeded():
    labels = assign_splits(100, 0.15, 0.3, seed=3)
    assert (labels == 'test').sum() == 30 and (labels == 'val').sum() == 15
    np.testing.assert_array_equal(labels, assign_splits(100, 0.15, 0.3, seed=3))
    assert not np.array_equal(labels, assign_splits(100, 0.15, 0.3, seed=4))


def test_interpolation_is_linear():
    stamps = np.array([0.0, 1.0])
    pv = interpolate_endpoint(stamps, np.array([[0, 0, 0], [1, 2, 3.0]]), np.zeros((2, 3)), 0.25)
    np.testing.assert_allclose(pv, [0.25, 0.5, 0.75, 0, 0, 0])


def test_shipped_bag_builds_a_trajectory_that_tracks_the_twin():
    from obb_fabric.bag import BagReader
    from obb_fabric.cell_geometry import AT_REST
    from obb_fabric.obb import obb_from_msg
    from obb_fabric.paths import bags_dir
    bag = bags_dir() / 'twin_A_none_s1_0000.mcap'
    dataset = build_dataset([bag], val_fraction=0, progress=False)
    assert list(dataset.traj_name) == ['twin_A_none_s1_0000']
    assert len(dataset.segments()) == 1 and len(dataset.state) >= 25
    # At rest (the first 5 frames), the box hangs under the endpoint as AT_REST says.
    rest = dataset.state[:5].copy()
    rest[:, :3] -= dataset.pv[:5, :3]
    np.testing.assert_allclose(rest[:, [0, 2, 3, 4]], np.tile(AT_REST[[0, 2, 3, 4]], (5, 1)),
                               atol=0.008)  # airflow sways it by a few mm
    # The perceived swing follows the twin's true box (read here only to check, never to build).
    truth = {m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec: obb_from_msg(m)[6]
             for _, m, _ in BagReader(bag).messages(['/sim/fabric_obb'])}
    t0 = min(truth)
    true_theta = np.array([truth[min(truth, key=lambda s: abs(s - t0 - t))]
                           for t in dataset.time])
    assert np.degrees(np.abs(dataset.state[:, 6] - true_theta)).max() < 3.0
    assert np.degrees(dataset.state[:, 6].max() - np.pi / 2) > 15  # it does swing


def test_camera_pose_recorded_in_the_bag_is_used(sheet_bag, tmp_path):
    """A bag rendered from the T-shirt scenario's camera is perceived with that camera's pose."""
    from obb_fabric.geometry import pose_matrix
    from obb_fabric_perception.offline import recorded_camera_pose
    from obb_fabric_perception.synthetic_scene import SyntheticCamera
    from obb_fabric_predictor.dataset import perception_step
    from obb_fabric_sim.camera import TSHIRT_CAMERA
    pose = pose_matrix(TSHIRT_CAMERA.position, TSHIRT_CAMERA.quaternion)
    camera = SyntheticCamera(width=400, height=300, pose=tuple(map(tuple, pose)))
    trial = {'camera': {'position': list(TSHIRT_CAMERA.position),
                        'quaternion': list(TSHIRT_CAMERA.quaternion)}}
    bag = write_sheet_bag(tmp_path / 'tshirt_camera.mcap', camera, trial)
    np.testing.assert_allclose(recorded_camera_pose(bag), pose)
    assert recorded_camera_pose(sheet_bag) is None  # no /sim/trial: the configured pose
    dataset = build_dataset([bag], val_fraction=0, n_points=64, progress=False)
    # From this viewpoint the two largest tilts are flagged partial (dropped).
    frame = np.round(dataset.time / CAMERA_PERIOD).astype(int)
    assert len(frame) >= len(TILTS) - 2
    np.testing.assert_allclose(dataset.state[:, 6], np.pi / 2 + TILTS[frame],
                               atol=np.radians(1.0))
    # The same clouds read with the configured (2D cell's) camera pose give no box at all.
    assert not list(frames_from_bag(bag, perception_step(), 64))


def test_partial_frames_take_the_twins_true_box():
    from obb_fabric.bag import BagReader
    from obb_fabric.obb import obb_from_msg
    from obb_fabric.paths import bags_dir
    bag = bags_dir() / 'twin_A_none_s1_0000.mcap'
    dropped = build_dataset([bag], val_fraction=0, progress=False)
    filled = build_dataset([bag], val_fraction=0, progress=False, partial='truth')
    assert filled.meta['partial'] == 'truth'
    truth = {round(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, 6): (obb_from_msg(m),
                                                                           m.partial)
             for _, m, _ in BagReader(bag).messages(['/sim/fabric_obb'])}
    assert any(cut for _, cut in truth.values())  # the twin's camera loses the fabric
    # Every camera frame is kept, in one segment through the stop; the perceived frames are
    # those of 'drop', the others the bag's true boxes.
    assert len(filled.state) == len(truth) > len(dropped.state)
    assert len(filled.segments()) == 1
    t0 = min(truth)
    kept = {round(t, 6): s for t, s in zip(dropped.time, dropped.state, strict=True)}
    for t, state in zip(filled.time, filled.state, strict=True):
        if round(t, 6) in kept:
            np.testing.assert_array_equal(state, kept[round(t, 6)])
        else:
            stamp = min(truth, key=lambda s: abs(s - t0 - t))
            assert abs(stamp - t0 - t) < 1e-3
            np.testing.assert_allclose(state, truth[stamp][0], atol=1e-9)


def test_partial_truth_needs_a_twin_bag(sheet_bag):
    with pytest.raises(ValueError, match='/sim/fabric_obb'):
        list(frames_from_bag(sheet_bag, lambda cloud, endpoint: None, partial='truth'))
    with pytest.raises(ValueError, match='partial must be one of'):
        list(frames_from_bag(sheet_bag, lambda cloud, endpoint: None, partial='guess'))
