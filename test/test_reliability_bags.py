"""Bags from untrusted or damaged files: allowlisted types, killed and truncated recordings.

Every file here is a real MCAP; `rosbags` is the independent reader.
"""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from obb_fabric.bag import (
    BagReader,
    BagWriter,
    UnknownTypeError,
    message_class,
)
from obb_fabric.obb import obb_to_msg

T0 = 1_700_000_000 * 10**9


def _stamp(i):
    from builtin_interfaces.msg import Time
    return Time(sec=1_700_000_000 + i // 100, nanosec=(i % 100) * 10_000_000)


def _rosbags_xs(path):
    with AnyReader([path]) as reader:
        return [reader.deserialize(raw, c.msgtype).center.x for c, _, raw in reader.messages()]


@pytest.mark.parametrize('name', ['this/msg/PointCloud2', 'os/msg/Path', 'antigravity/Fly',
                                  'sensor_msgs/msg/../../os', 'obb_fabric/msg/FabricObb',
                                  'sensor_msgs/msg/NoSuchType', 'sensor_msgs/msg/_pointcloud2'])
def test_message_class_imports_only_allowed_interfaces(name):
    before = set(sys.modules)
    with pytest.raises(UnknownTypeError, match='message type'):
        message_class(name)
    assert 'this' not in set(sys.modules) - before and 'antigravity' not in sys.modules


def test_message_class_of_allowed_types():
    from sensor_msgs.msg import PointCloud2
    assert message_class('sensor_msgs/msg/PointCloud2') is PointCloud2
    assert message_class('obb_fabric_msgs/FabricObb').__name__ == 'FabricObb'


def _crafted_bag(path, schema_name):
    """Write a bag whose only channel claims a type from a module that is no interface."""
    from mcap.writer import Writer
    with open(path, 'wb') as f:
        writer = Writer(f)
        writer.start(profile='ros2')
        schema = writer.register_schema(schema_name, 'ros2msg', b'int32 x\n')
        channel = writer.register_channel('/camera/points', 'cdr', schema)
        writer.add_message(channel, T0, b'\x00\x01\x00\x00\x05\x00\x00\x00', T0)
        writer.finish()


def test_a_crafted_schema_is_refused_by_name(tmp_path):
    path = tmp_path / 'crafted.mcap'
    _crafted_bag(path, 'this/msg/PointCloud2')
    with pytest.raises(UnknownTypeError, match="'this/msg/PointCloud2'"):
        list(BagReader(path).messages())
    assert 'this' not in sys.modules
    out = subprocess.run([sys.executable, '-m', 'obb_fabric_app.cli', 'perceive', str(path)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 1, out
    assert 'this/msg/PointCloud2' in out.stderr and 'Traceback' not in out.stderr
    assert 'Beautiful is better than ugly' not in out.stdout   # `this` was never imported


def _obb_bag(path, n, chunk_size=4096):
    with BagWriter(path, chunk_size=chunk_size) as bag:
        for i in range(n):
            bag.write('/fabric/obb', obb_to_msg([i, 0, 0, 0.3, 0.4, 0.01, 0], _stamp(i)),
                      T0 + i * 10_000_000)


def test_the_rosbag2_metadata_record_names_the_distro(tmp_path):
    path = tmp_path / 'a.mcap'
    _obb_bag(path, 5)
    with open(path, 'rb') as f:
        records = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert records['rosbag2']['ROS_DISTRO'] == 'jazzy'


def test_an_unclosed_writer_leaves_a_complete_mcap_after_every_chunk(tmp_path):
    """What a kill -9 leaves: the file as the last chunk left it, readable by rosbags."""
    path = tmp_path / 'open.mcap'
    writer = BagWriter(path, chunk_size=2048)
    seen = []
    for i in range(300):
        writer.write('/fabric/obb', obb_to_msg([i, 0, 0, 0.3, 0.4, 0.01, 0], _stamp(i)),
                     T0 + i * 10_000_000)
        if i % 37 == 0:   # "killed" now: copy the file as it is on disk
            snapshot = tmp_path / f'snap_{i}.mcap'
            snapshot.write_bytes(path.read_bytes())
            xs = _rosbags_xs(snapshot)
            assert xs == list(range(len(xs))), 'rosbags read a damaged prefix'
            reader = BagReader(snapshot, strict=True)
            assert [m.center.x for _, m, _ in reader.messages()] == xs
            seen.append(len(xs))
    writer.flush()
    assert len(_rosbags_xs(path)) == 300, 'flush() must write the chunk in progress'
    writer.close()
    assert seen[-1] > 250 and seen == sorted(seen)


KILLED_WRITER = textwrap.dedent("""
    import sys, time
    from obb_fabric.bag import BagWriter
    from obb_fabric.obb import obb_to_msg
    from builtin_interfaces.msg import Time
    writer = BagWriter(sys.argv[1], chunk_size=4096)
    i = 0
    while True:
        writer.write('/fabric/obb', obb_to_msg([i, 0, 0, 0.3, 0.4, 0.01, 0], Time(sec=i)), i)
        i += 1
        if i == 200:
            print('ready', flush=True)
""")


@pytest.mark.parametrize('delay', [0.0, 0.05, 0.3])
def test_a_writer_killed_with_sigkill_leaves_a_bag_rosbags_reads(tmp_path, delay):
    path = tmp_path / 'killed.mcap'
    proc = subprocess.Popen([sys.executable, '-c', KILLED_WRITER, str(path)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == 'ready'
    time.sleep(delay)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    xs = _rosbags_xs(path)
    assert len(xs) >= 100 and xs == list(range(len(xs)))
    reader = BagReader(path)
    assert len(list(reader.messages())) == len(xs) and reader.damage is None


def test_a_truncated_bag_reads_to_its_last_chunk_and_counts_the_loss(tmp_path, caplog):
    path = tmp_path / 'full.mcap'
    _obb_bag(path, 500)
    size = path.stat().st_size
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(path.read_bytes()[: size * 3 // 5])
    with caplog.at_level('WARNING', logger='obb_fabric.bag'):
        reader = BagReader(cut)
        xs = [m.center.x for _, m, _ in reader.messages()]
    assert 200 < len(xs) < 480 and xs == list(range(len(xs)))
    assert reader.damage and f'read {len(xs)} messages' in reader.damage
    lost = int(reader.damage.split(': damaged or truncated: ')[1].split(' of ')[0])
    assert 0 < lost < cut.stat().st_size // 3
    assert sum('damaged or truncated' in r.message for r in caplog.records) == 1
    with pytest.raises(Exception, match='damaged or truncated'):
        list(BagReader(cut, strict=True).messages())


def test_a_corrupt_chunk_in_the_middle_stops_reading_there(tmp_path):
    path = tmp_path / 'full.mcap'
    _obb_bag(path, 500)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 64] = bytes(64)
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    reader = BagReader(bad)
    xs = [m.center.x for _, m, _ in reader.messages()]
    assert 0 < len(xs) < 500 and xs == list(range(len(xs))) and reader.damage


def test_bag_player_skips_a_crafted_type_and_keeps_running(tmp_path):
    import rclpy
    path = tmp_path / 'crafted.mcap'
    _crafted_bag(path, 'this/msg/PointCloud2')
    os.environ['ROS_DOMAIN_ID'] = '130'
    rclpy.init(args=['--ros-args', '-p', f'bag_player:bag_path:={path}'])
    try:
        from obb_fabric.bag_player_node import BagPlayerNode
        node = BagPlayerNode()
        assert node.finished.is_set() and node._topic_publishers == {}
        node.destroy_node()
    finally:
        rclpy.shutdown()
    assert 'this' not in sys.modules
