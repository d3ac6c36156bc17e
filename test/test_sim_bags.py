"""Bags collected in the twin: topics, types, rates, independent reader, determinism."""

import json
import pathlib

import numpy as np
import pytest

from obb_fabric.bag import BagReader
from obb_fabric.pointcloud import read_points
from obb_fabric_sim.collect import collect

EXPECTED_TYPES = {
    '/camera/points': 'sensor_msgs/msg/PointCloud2',
    '/robot/endpoint': 'obb_fabric_msgs/msg/EndpointState',
    '/sim/fabric_obb': 'obb_fabric_msgs/msg/FabricObb',
    '/sim/fabric_mesh': 'sensor_msgs/msg/PointCloud2',
    '/sim/contact': 'std_msgs/msg/Bool',
    '/sim/clearance': 'std_msgs/msg/Float64',
    '/sim/obstacles': 'obb_fabric_msgs/msg/ObstacleArray',
    '/sim/trial': 'std_msgs/msg/String',
}
WIDTH, HEIGHT = 56, 40
#: The bags' plumbing on the cheaper cloth model (CI's budget; 'v2' costs 4 substeps per ms).
PHYSICS = 'v1'


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('sim_bags')
    paths = {}
    for name, seed in (('a', 5), ('b', 5), ('c', 6)):
        collect(root / name, 1, seed, obstacle='case1', width=WIDTH, height=HEIGHT, workers=1,
                progress=False, physics=PHYSICS)
        paths[name] = root / name / 'trial_0000.mcap'
    return paths


def _stamps(reader, topic):
    return np.array([t for _, _, t in reader.messages([topic])], dtype=np.int64) * 1e-9


def test_bag_holds_the_expected_topics_types_and_rates(bags):
    reader = BagReader(bags['a'])
    assert reader.topics() == EXPECTED_TYPES
    assert reader.channels()['/camera/points']['qos'] == 'sensor'
    assert reader.channels()['/sim/obstacles']['qos'] == 'latched'
    cloud_t, endpoint_t = _stamps(reader, '/camera/points'), _stamps(reader, '/robot/endpoint')
    assert 1 / np.median(np.diff(cloud_t)) == pytest.approx(13.0, rel=0.01)
    assert 1 / np.median(np.diff(endpoint_t)) >= 125.0 * 0.99
    trial = json.loads(next(m for _, m, _ in reader.messages(['/sim/trial'])).data)
    duration = trial['rest_time'] + trial['motion_duration'] + trial['settle_time']
    assert cloud_t[-1] - cloud_t[0] == pytest.approx(duration, abs=1 / 13)
    # At least L = 5 frames at rest before the motion starts.
    assert np.sum(cloud_t - cloud_t[0] < trial['rest_time']) >= 5
    msg = next(m for _, m, _ in reader.messages(['/camera/points']))
    assert msg.header.frame_id == 'camera' and (msg.height, msg.width) == (HEIGHT, WIDTH)
    points = read_points(msg, organized=True)
    assert points.shape == (HEIGHT, WIDTH, 3)
    assert 0.05 < np.isfinite(points[..., 2]).mean() < 0.9        # fabric, tool, obstacle
    assert np.nanmin(points[..., 2]) > 0.4                        # optical z forward
    obb = [m for _, m, _ in reader.messages(['/sim/fabric_obb'])]
    assert len(obb) == len(cloud_t) and obb[0].header.frame_id == 'base_link'
    assert abs(obb[0].theta - np.pi / 2) < np.radians(3)
    assert any(m.partial for m in obb[-5:]) and not obb[0].partial
    obstacles = next(m for _, m, _ in reader.messages(['/sim/obstacles'])).obstacles
    assert obstacles[0].z_max == pytest.approx(-1.3483)


def test_bag_reads_back_with_rosbags(bags):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([pathlib.Path(bags['a'])],
                   default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert set(counts) == set(EXPECTED_TYPES)
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == '/robot/endpoint':
                assert msg.header.frame_id == 'base_link'
    assert counts['/camera/points'] == counts['/sim/fabric_obb'] >= 30


def test_same_seed_same_bag_different_seed_different_bag(bags):
    # Compared message by message: the CDR serializer leaves alignment padding uninitialized,
    # so equal bags need not be equal bytes.
    def content(path):
        return [(topic, msg, t) for topic, msg, t in BagReader(path).messages()]

    a, b, c = content(bags['a']), content(bags['b']), content(bags['c'])
    assert len(a) == len(b) and all(x == y for x, y in zip(a, b, strict=True))
    assert [m for t, m, _ in a if t == '/camera/points'] != \
        [m for t, m, _ in c if t == '/camera/points']
    assert [m for t, m, _ in a if t == '/sim/fabric_obb'] != \
        [m for t, m, _ in c if t == '/sim/fabric_obb']


def test_two_workers_give_the_same_bags_as_one(bags, tmp_path):
    collect(tmp_path, 2, 5, obstacle='case1', width=WIDTH, height=HEIGHT, workers=2,
            progress=False, physics=PHYSICS)
    first = [(t, m) for t, m, _ in BagReader(tmp_path / 'trial_0000.mcap').messages()]
    assert first == [(t, m) for t, m, _ in BagReader(bags['a']).messages()]
    trials = [json.loads(next(m for _, m, _ in BagReader(tmp_path / f'trial_000{i}.mcap')
                              .messages(['/sim/trial'])).data) for i in (0, 1)]
    assert trials[0]['control'] != trials[1]['control']
    assert trials[0]['seed'] != trials[1]['seed']


def test_the_t_shirt_scenario_runs_on_the_twin_its_model_was_trained_on(tmp_path):
    from obb_fabric_sim.cloth import DEFAULT_PHYSICS
    from obb_fabric_sim.collect import THREE_D_PHYSICS
    summary, = collect(tmp_path, 1, 7, three_d=True, width=WIDTH, height=HEIGHT, workers=1,
                       progress=False)
    assert summary['physics'] == THREE_D_PHYSICS == 'v1' != DEFAULT_PHYSICS
    assert summary['fabric'] == 'tshirt'


def test_a_collection_resumes_and_refuses_another_into_the_same_names(tmp_path):
    first, = collect(tmp_path, 1, 5, width=WIDTH, height=HEIGHT, workers=1, progress=False,
                     physics=PHYSICS)
    kept = tmp_path / 'trial_0000.mcap'
    written = kept.stat().st_mtime_ns
    (tmp_path / 'trial_0001.mcap.part').write_bytes(b'cut by an interrupt')
    summaries = collect(tmp_path, 2, 5, width=WIDTH, height=HEIGHT, workers=1,
                        progress=False, physics=PHYSICS)
    assert kept.stat().st_mtime_ns == written and summaries[0] == first
    assert summaries[1]['seed'] != first['seed']
    assert list(BagReader(tmp_path / 'trial_0001.mcap', strict=True).messages(['/sim/trial']))
    assert not (tmp_path / 'trial_0001.mcap.part').exists()
    with pytest.raises(ValueError, match='exists with seed'):
        collect(tmp_path, 1, 6, width=WIDTH, height=HEIGHT, workers=1, progress=False,
                physics=PHYSICS)
