"""bag_recorder as a real process over DDS.

QoS taken from the publishers, started before them, finished on SIGINT and SIGTERM, readable by
rosbags after SIGKILL, nothing lost.

Loss is counted by obb_fabric_app.recorder_bench (an independent publisher and counter); the
60 s figures are in docs/results.md (`obb-fabric bench recorder`).
"""

import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

os.environ['ROS_DOMAIN_ID'] = '124'

from wait_helpers import wait_until  # noqa: E402

from obb_fabric.bag import BagReader  # noqa: E402
from obb_fabric_app.recorder_bench import CLOUD_TOPIC, ENDPOINT_TOPIC, run  # noqa: E402

BIN = pathlib.Path(sys.executable).parent

PUBLISHER = textwrap.dedent("""
    import sys, time
    import numpy as np
    import rclpy
    from builtin_interfaces.msg import Time
    from obb_fabric_msgs.msg import FabricObb, ObstacleArray
    from sensor_msgs.msg import PointCloud2
    from obb_fabric.pointcloud import make_cloud
    from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS
    from obb_fabric.ros_node import ros_args_with_defaults
    rclpy.init(args=ros_args_with_defaults(['pub']))
    node = rclpy.create_node('pub')
    clouds = node.create_publisher(PointCloud2, '/camera/points', SENSOR_QOS)
    boxes = node.create_publisher(FabricObb, '/fabric/obb', RELIABLE_QOS)
    node.create_publisher(ObstacleArray, '/obstacles', LATCHED_QOS).publish(ObstacleArray())
    cloud = make_cloud(np.ones((50, 60, 3), np.float32), 'camera', Time())
    print('publishing', flush=True)
    for i in range(int(sys.argv[1])):
        msg = FabricObb()
        msg.header.stamp = Time(sec=i)
        boxes.publish(msg)
        clouds.publish(cloud)
        time.sleep(0.02)
    # A reliable writer that exits drops what its reader has not acknowledged yet: wait for
    # the recorder's acks first, so that what this test counts is the recorder's own loss.
    from rclpy.duration import Duration
    boxes.wait_for_all_acked(Duration(seconds=20))
    time.sleep(float(sys.argv[2]))
""")


def _recorder(path, topics="['/camera/points', '/fabric/obb', '/obstacles']", flush=1.0):
    return subprocess.Popen([str(BIN / 'bag_recorder'), '--ros-args', '-p', f'bag_path:={path}',
                             '-p', f'topics:={topics}', '-p', f'flush_period:={flush}'],
                            stderr=subprocess.PIPE, text=True)


def _publish(n, linger=1.0):
    return subprocess.Popen([sys.executable, '-c', PUBLISHER, str(n), str(linger)],
                            stdout=subprocess.PIPE, text=True)


def _rosbags_counts(path):
    from rosbags.highlevel import AnyReader
    with AnyReader([path]) as reader:
        counts = {}
        for connection, _, _ in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
        return counts


@pytest.mark.parametrize('stop', [signal.SIGINT, signal.SIGTERM])
def test_started_before_the_publisher_records_with_its_qos_and_finishes_on_signal(tmp_path,
                                                                                   stop):
    path = tmp_path / 'rec.mcap'
    recorder = _recorder(path)
    time.sleep(2.0)                     # no publisher yet: the recorder must wait for one
    publisher = _publish(200)
    assert publisher.stdout.readline().strip() == 'publishing'
    assert publisher.wait(timeout=60) == 0
    recorder.send_signal(stop)
    _, log = recorder.communicate(timeout=30)
    assert recorder.returncode == 0, log
    reader = BagReader(path, strict=True)
    qos = {topic: info['qos'] for topic, info in reader.channels().items()}
    assert qos == {'/camera/points': 'sensor', '/fabric/obb': 'reliable', '/obstacles': 'latched'}
    counts = _rosbags_counts(path)
    seqs = [m.header.stamp.sec for _, m, _ in reader.messages(['/fabric/obb'])]
    # From the moment it matched the publisher, every reliable message up to the last.
    assert len(seqs) > 50 and seqs == list(range(seqs[0], 200)), seqs
    assert counts['/obstacles'] == 1 and counts['/camera/points'] >= len(seqs) - 3
    with open(path, 'rb') as f:            # finished: the summary section is there
        from mcap.reader import make_reader
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert summary is not None and summary.statistics.message_count == sum(counts.values())
    assert metadata['rosbag2']['ROS_DISTRO'] == 'jazzy'   # what `ros2 bag info` shows


def test_killed_with_sigkill_the_recording_is_readable_up_to_its_last_flush(tmp_path):
    path = tmp_path / 'killed.mcap'
    recorder = _recorder(path, flush=0.2)
    log = []
    threading.Thread(target=lambda: [log.append(line) for line in recorder.stderr],
                     daemon=True).start()
    publisher = _publish(300, linger=5.0)
    assert publisher.stdout.readline().strip() == 'publishing'
    # The recorder subscribes once it sees the publisher (to take its QoS): count from there,
    # not from a fixed start (a clean-clone run matched after 3.3 s and kept only 34 boxes).
    assert wait_until(lambda: any('recording /fabric/obb' in line for line in log), 15)
    time.sleep(4.0)                        # 100-200 boxes (25-50 Hz), the publisher still running
    recorder.kill()
    recorder.wait(timeout=10)
    publisher.kill()
    publisher.wait(timeout=10)
    counts = _rosbags_counts(path)        # rosbags needs a valid end: the writer keeps one
    # Some boxes, whatever the flush cadence kept before the kill (19-200 seen on clean clones).
    assert counts.get('/fabric/obb', 0) > 10, counts
    reader = BagReader(path)
    assert sum(1 for _ in reader.messages()) == sum(counts.values()) and reader.damage is None


@pytest.mark.parametrize('order', ['before', 'after'])
def test_nothing_lost_by_an_independent_count(tmp_path, order):
    report = run(6.0, order, 280, 200, workdir=tmp_path)
    for topic in (CLOUD_TOPIC, ENDPOINT_TOPIC):
        recorder = report[topic]['recorder']
        # Enough to count (the recorder started after the publishers may take most of the
        # 6 s to start and match on a loaded machine: 20 of 75 clouds in one clean-clone run);
        # what is tested is that none of them is lost or doubled.
        assert recorder['receivable'] >= 10, report
        assert recorder['lost'] == 0 and recorder['duplicates'] == 0, report
    assert report['bag_complete'] and report['latched_recorded'] == 1
    assert report['qos'][CLOUD_TOPIC] == 'sensor' and report['qos']['/obstacles'] == 'latched'
