"""Bag recording and replay over DDS.

bag_recorder records live traffic to MCAP; the file reads back with the independent `rosbags`
reader; bag_player replays a bag with its QoS, timing and /clock.
"""

import os
import pathlib
import time

import numpy as np
import pytest
from wait_helpers import spin_in_thread, wait_until

os.environ['ROS_DOMAIN_ID'] = '42'

import rclpy  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from obb_fabric_msgs.msg import FabricObb, ObstacleArray  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from obb_fabric.bag import BagReader, BagWriter  # noqa: E402
from obb_fabric.bag_player_node import BagPlayerNode  # noqa: E402
from obb_fabric.bag_recorder_node import BagRecorderNode  # noqa: E402
from obb_fabric.obb import obb_from_msg, obb_to_msg  # noqa: E402
from obb_fabric.playback import PlaybackOptions, play  # noqa: E402
from obb_fabric.pointcloud import make_cloud, read_points  # noqa: E402
from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS  # noqa: E402

T0 = 1_700_000_000 * 10**9


def _start(params: dict):
    args = ['--ros-args']
    for key, value in params.items():
        args += ['-p', f'{key}:={value}']
    rclpy.init(args=args)
    executor = spin_in_thread(threads=4)
    return executor


def _stop(executor, *nodes):
    executor.shutdown(timeout_sec=2.0)   # first: a spinning executor must not see nodes go
    for node in nodes:
        node.destroy_node()
    rclpy.shutdown()


def _stamp(i):
    return Time(sec=1_700_000_000 + i // 10, nanosec=(i % 10) * 100_000_000)


def test_recorder_output_reads_back_with_rosbags(tmp_path):
    path = tmp_path / 'rec.mcap'
    executor = _start({'bag_recorder:bag_path': str(path),
                       'bag_recorder:topics': "['/fabric/obb', '/camera/points']",
                       'bag_recorder:discovery_period': 0.1})
    source = rclpy.create_node('source')
    obb_pub = source.create_publisher(FabricObb, '/fabric/obb', RELIABLE_QOS)
    cloud_pub = source.create_publisher(PointCloud2, '/camera/points', SENSOR_QOS)
    recorder = BagRecorderNode()
    executor.add_node(recorder)
    assert wait_until(lambda: len(recorder.per_topic) == 2 and obb_pub.get_subscription_count()
                      and cloud_pub.get_subscription_count())
    cloud = make_cloud(np.ones((20, 30, 3), np.float32), 'camera', _stamp(0))
    n = 60
    for i in range(n):  # 30 Hz, above the camera's 13 Hz
        obb_pub.publish(obb_to_msg([i, 0, 0, 0, 0, 0, 0], _stamp(i)))
        cloud_pub.publish(cloud)
        time.sleep(1 / 30)
    # Every reliable OBB is awaited (the last may still be in flight), nearly every cloud.
    wait_until(lambda: recorder.per_topic['/fabric/obb'] >= n
               and recorder.recorded >= 2 * n - 2, 5)
    assert recorder.recorded >= 2 * n - 2
    _stop(executor, recorder, source)

    from rosbags.highlevel import AnyReader
    with AnyReader([path]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics == {'/fabric/obb': 'obb_fabric_msgs/msg/FabricObb',
                          '/camera/points': 'sensor_msgs/msg/PointCloud2'}
        xs = [reader.deserialize(raw, c.msgtype).center.x
              for c, _, raw in reader.messages() if c.topic == '/fabric/obb']
    assert xs == list(range(n)), 'the reliable OBB stream lost or reordered messages'
    assert BagReader(path).channels()['/camera/points']['qos'] == 'sensor'


def _write_bag(path, n=20, period_ns=50_000_000):
    with BagWriter(path) as bag:
        bag.write('/obstacles', ObstacleArray(), T0, 'latched')
        for i in range(n):
            bag.write('/fabric/obb', obb_to_msg([i, 1, 2, 3, 4, 5, 6], _stamp(i)),
                      T0 + i * period_ns)
            if i % 5 == 0:
                cloud = make_cloud(np.full((4, 5, 3), i, np.float32), 'camera', _stamp(i))
                bag.write('/camera/points', cloud, T0 + i * period_ns, 'sensor')


def test_bag_player_replays_with_qos_timing_and_clock(tmp_path):
    path = tmp_path / 'in.mcap'
    _write_bag(path)
    executor = _start({'bag_player:bag_path': str(path), 'bag_player:rate': 2.0})
    sink = rclpy.create_node('sink')
    boxes, clouds, clocks, obstacles = [], [], [], []
    sink.create_subscription(FabricObb, '/fabric/obb', lambda m: boxes.append(
        (time.monotonic(), m)), RELIABLE_QOS)
    sink.create_subscription(PointCloud2, '/camera/points', clouds.append, SENSOR_QOS)
    sink.create_subscription(ObstacleArray, '/obstacles', obstacles.append, LATCHED_QOS)
    from rosgraph_msgs.msg import Clock
    sink.create_subscription(Clock, '/clock', clocks.append, 10)
    executor.add_node(sink)
    player = BagPlayerNode()
    executor.add_node(player)
    assert wait_until(player.finished.is_set, 10)
    assert wait_until(lambda: len(boxes) >= 19, 3)
    # A late-joining transient-local subscriber still gets the latched obstacles.
    late = []
    sink.create_subscription(ObstacleArray, '/obstacles', late.append, LATCHED_QOS)
    assert wait_until(lambda: late, 3)
    _stop(executor, player, sink)
    assert [obb_from_msg(m)[0] for _, m in boxes][-5:] == [15, 16, 17, 18, 19]
    assert {float(read_points(c)[0, 0]) for c in clouds} <= {0.0, 5.0, 10.0, 15.0}
    # Paced, not one burst (19 periods of 50 ms at rate 2: 0.475 s). The exact schedule is
    # test_playback_follows_the_bag_clock_at_its_rate's: receipts here also carry the sink's
    # delivery, which took 1.16 s on a loaded clean-clone run while the player took 0.51 s.
    arrivals = [t for t, _ in boxes]
    assert arrivals[-1] - arrivals[0] > 0.35
    last = clocks[-1].clock
    assert (last.sec, last.nanosec) == (1_700_000_000, 950_000_000)


def test_playback_follows_the_bag_clock_at_its_rate(tmp_path):
    path = tmp_path / 'in.mcap'
    _write_bag(path)
    wall = [100.0]  # a fake monotonic clock [s] that only sleeping advances
    published = []
    count, error = play(BagReader(path), PlaybackOptions(rate=2.0),
                        lambda topic, name, data, log_time: published.append(
                            (topic, log_time, wall[0])),
                        sleep=lambda s: wall.__setitem__(0, wall[0] + s), now=lambda: wall[0])
    assert error == '' and count == len(published) == 25
    for topic, log_time, at in published:
        assert at - 100.0 == pytest.approx((log_time - T0) / 1e9 / 2.0, abs=1e-9), topic


def test_playback_of_a_truncated_bag_plays_what_it_can(tmp_path):
    path = tmp_path / 'full.mcap'
    with BagWriter(path, chunk_size=2048) as bag:
        for i in range(400):
            bag.write('/fabric/obb', obb_to_msg([i, 0, 0, 0, 0, 0, 0], _stamp(i)), T0 + i)
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    got = []
    count, error = play(BagReader(cut), PlaybackOptions(rate=1e6),
                        lambda t, n, d, lt: got.append(lt), sleep=lambda s: None)
    assert 50 < count < 400 and len(got) == count
    assert 'damaged or truncated' in error and 'read %d messages' % count in error


@pytest.mark.parametrize('options', [{'rate': 0.0}, {'start_offset': -1.0}])
def test_playback_options_reject_nonsense(options):
    with pytest.raises(ValueError):
        PlaybackOptions(**options)


def test_missing_bag_is_a_clear_error(tmp_path):
    from obb_fabric.bag import BagError
    with pytest.raises(BagError, match='no such bag'):
        BagReader(tmp_path / 'nope.mcap')
    (tmp_path / 'bad.mcap').write_bytes(b'not a bag at all')
    with pytest.raises(BagError, match='not an MCAP'):
        BagReader(pathlib.Path(tmp_path / 'bad.mcap'))
