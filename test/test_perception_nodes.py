"""fabric_perception and obstacle_detector over DDS: OBBs with capture stamps, bad input warned.

Each bad input gives its own warning and no OBB, and the node goes on to the next frame.
"""

import os
import threading
import time

import numpy as np
import pytest
from wait_helpers import wait_until

os.environ['ROS_DOMAIN_ID'] = '80'

import rclpy  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from obb_fabric_msgs.msg import EndpointState, FabricObb, ObstacleArray  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402

from obb_fabric.cell_geometry import PAPER_CASES, START  # noqa: E402
from obb_fabric.obb import obb_from_msg  # noqa: E402
from obb_fabric.pointcloud import make_cloud, read_points  # noqa: E402
from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS  # noqa: E402
from obb_fabric_perception.fabric_obb import fabric_obb  # noqa: E402
from obb_fabric_perception.fabric_perception_node import FabricPerceptionNode  # noqa: E402
from obb_fabric_perception.obstacle_detector_node import ObstacleDetectorNode  # noqa: E402
from obb_fabric_perception.synthetic_scene import (  # noqa: E402
    SheetPose,
    SyntheticCamera,
    half_resolution_camera,
    obstacle_box,
)

#: Quarter resolution keeps a frame at 0.7 MB over best-effort DDS.
CAMERA = SyntheticCamera(width=280, height=200)
POSE = CAMERA.pose_array()
SHEET = SheetPose(tilt=np.radians(20.0))
BOX = obstacle_box(PAPER_CASES[0])


def _stamp(seconds: float) -> Time:
    return Time(sec=int(seconds), nanosec=int(round((seconds % 1) * 1e9)))


@pytest.fixture(scope='module')
def graph():
    rclpy.init()
    executor = MultiThreadedExecutor(num_threads=3)
    perception = FabricPerceptionNode()
    detector = ObstacleDetectorNode()
    probe = rclpy.create_node('perception_probe')
    warnings = []
    original = perception.warn
    perception.warn = lambda text: (warnings.append(text), original(text))
    received = {'obb': [], 'points': [], 'obstacles': []}
    probe.create_subscription(FabricObb, '/fabric/obb', received['obb'].append, RELIABLE_QOS)
    probe.create_subscription(PointCloud2, '/fabric/points', received['points'].append,
                              SENSOR_QOS)
    probe.create_subscription(ObstacleArray, '/obstacles', received['obstacles'].append,
                              LATCHED_QOS)
    publishers = {
        'cloud': probe.create_publisher(PointCloud2, '/camera/points', SENSOR_QOS),
        'endpoint': probe.create_publisher(EndpointState, '/robot/endpoint', RELIABLE_QOS),
    }
    for node in (perception, detector, probe):
        executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    time.sleep(0.5)
    yield perception, detector, publishers, received, warnings
    executor.shutdown()
    for node in (perception, detector, probe):
        node.destroy_node()
    rclpy.shutdown()


def _send_endpoints(publisher, stamps):
    for t in stamps:
        msg = EndpointState()
        msg.header.stamp = _stamp(t)
        msg.header.frame_id = 'base_link'
        msg.position.x, msg.position.y, msg.position.z = map(float, START)
        publisher.publish(msg)


def _warned(warnings, publisher, cloud, words):
    before = len(warnings)
    return wait_until(lambda: any(words in w for w in warnings[before:]),
                      every=lambda: publisher.publish(cloud), period=0.1)


def _settled(perception, pubs, received, warnings, published, stamp):
    """Wait until every cloud sent so far is handled and every OBB published has arrived.

    The node handles clouds one at a time in arrival order (DDS keeps one writer's order), but
    holds those newer than its endpoint states for up to endpoint_wait: once none is held and
    the warning of an empty cloud of `stamp` [s] sent now is logged, the earlier ones are done.
    """
    assert wait_until(lambda: not len(perception.waiting))
    empty = make_cloud(np.empty((0, 3), np.float32), 'camera', _stamp(stamp))
    assert _warned(warnings, pubs['cloud'], empty, 'empty cloud')
    assert wait_until(lambda: len(received['obb']) == len(published))


def test_cloud_to_obb_with_capture_stamp_then_bad_inputs_then_recovery(graph):
    perception, _, pubs, received, warnings = graph
    published = []      # the OBBs the node published, to tell arrivals still in flight
    publish = perception.obb_pub.publish
    perception.obb_pub.publish = lambda msg: (published.append(msg), publish(msg))
    cloud_points = CAMERA.render(SHEET)
    t0 = 1_700_000_100.25
    good = make_cloud(cloud_points, 'camera', _stamp(t0))

    # No endpoint state yet: warned, no OBB.
    assert _warned(warnings, pubs['cloud'], good, 'no endpoint state received yet')
    assert received['obb'] == []

    _send_endpoints(pubs['endpoint'], [t0 - 0.05, t0 + 0.05])
    assert wait_until(lambda: len(perception.endpoints) == 2)
    assert wait_until(lambda: received['obb'], every=lambda: pubs['cloud'].publish(good),
                      period=0.1)
    obb = received['obb'][0]
    assert (obb.header.stamp.sec, obb.header.stamp.nanosec) == (good.header.stamp.sec,
                                                                good.header.stamp.nanosec)
    assert obb.header.frame_id == 'base_link'
    # /obstacles is not latched yet, so the node cut nothing out: the pure result, no boxes.
    expected = fabric_obb(cloud_points, POSE, START)
    np.testing.assert_allclose(obb_from_msg(obb), expected.state, atol=1e-6)
    assert obb.point_count == expected.point_count and obb.partial == expected.partial
    assert wait_until(lambda: received['points'])
    assert len(read_points(received['points'][0])) == expected.point_count

    # Each bad input: its own warning, no OBB. The good cloud was sent until an OBB arrived:
    # the copies still in flight give OBBs too, so count once they are all handled.
    _settled(perception, pubs, received, warnings, published, t0)
    count = len(received['obb'])
    bad = {
        'empty cloud': make_cloud(np.empty((0, 3), np.float32), 'camera', _stamp(t0)),
        'all points NaN': make_cloud(np.full((20, 30, 3), np.nan, np.float32), 'camera',
                                     _stamp(t0)),
        'no fabric in the crop': make_cloud(CAMERA.render(None), 'camera', _stamp(t0)),
        'unknown frame': make_cloud(cloud_points, 'map', _stamp(t0)),
        'no endpoint state within': make_cloud(cloud_points, 'camera', _stamp(t0 + 50.0)),
    }
    no_z = make_cloud(cloud_points, 'camera', _stamp(t0))
    no_z.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                   for i, n in enumerate(('x', 'y', 'q'))]
    bad['missing field'] = no_z
    for words, cloud in bad.items():
        assert _warned(warnings, pubs['cloud'], cloud, words), (words, warnings[-3:])
    _settled(perception, pubs, received, warnings, published, t0)
    assert len(received['obb']) == count

    # Still running: the next good frame gives an OBB.
    again = make_cloud(cloud_points, 'camera', _stamp(t0 + 0.01))
    assert wait_until(lambda: len(received['obb']) > count,
                      every=lambda: pubs['cloud'].publish(again), period=0.1)
    assert received['obb'][-1].header.stamp.nanosec == again.header.stamp.nanosec


def test_obstacle_detector_latches_the_median_of_its_first_frames(graph):
    perception, detector, pubs, received, _ = graph
    # The first test's frames hold no obstacle: one empty result, published once, and the
    # detector goes on looking (retry_when_none).
    assert len(received['obstacles']) == 1 and not received['obstacles'][0].obstacles
    assert not detector.detection.done
    # Ask again, with full pixel density for these half-resolution frames.
    detector.set_parameters([Parameter('pixel_stride', Parameter.Type.INTEGER, 1),
                             Parameter('redetect', Parameter.Type.BOOL, True)])
    received['obstacles'].clear()
    cloud = make_cloud(half_resolution_camera().render(SHEET, BOX), 'camera',
                       _stamp(1_700_000_200.0))
    assert wait_until(lambda: received['obstacles'], timeout=20.0,
                      every=lambda: pubs['cloud'].publish(cloud), period=0.1)
    (obstacle,) = received['obstacles'][-1].obstacles
    case = PAPER_CASES[0]
    assert obstacle.z_max == pytest.approx(case.z_max, abs=2e-3)
    assert obstacle.x_min == pytest.approx(case.x_min, abs=0.02)
    assert obstacle.x_max == pytest.approx(case.x_max, abs=0.02)
    assert obstacle.min_corner.z == pytest.approx(case.z_floor)
    assert detector.get_parameter('redetect').value is False
    # Done: the detector no longer takes the clouds (perception still does).
    assert detector.detection.done and detector.cloud_sub is None
    assert wait_until(lambda: pubs['cloud'].get_subscription_count() == 1)
    # The perception node took the latched boxes to cut them out of the fabric region.
    assert wait_until(lambda: len(perception.obstacles) == 1)
