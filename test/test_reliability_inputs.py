"""No input kills a node: random and mutated messages into every subscription callback.

Every node's callbacks get hypothesis-drawn messages, in-process, and no exception may escape.

The callbacks are the ones registered with rclpy (`node.subscriptions`), so the guard around
them is part of what is tested; where a node has an `input_log`, the guard must also have
caught nothing but rejected messages (a check for every bad input, not only the safety net).
"""

import array
import inspect
import math
import os
import re
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

os.environ['ROS_DOMAIN_ID'] = '117'

import rclpy  # noqa: E402

from obb_fabric.bag import message_class  # noqa: E402
from obb_fabric.pointcloud import make_cloud  # noqa: E402
from obb_fabric.ros_node import ros_args_with_defaults  # noqa: E402

FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.sampled_from(
    [0.0, -0.0, 1e300, -1e300, float('nan'), float('inf'), -float('inf'), 0.5, -0.4])
INTS = {'int8': 7, 'int16': 15, 'int32': 31, 'int64': 63}
UINTS = {'uint8': 8, 'octet': 8, 'byte': 8, 'char': 8, 'uint16': 16, 'uint32': 32,
         'uint64': 64}
FRAMES = st.sampled_from(['base_link', 'camera', 'camera_optical_frame', 'tool0', '', 'nope'])
_SEQUENCE = re.compile(r'^sequence<(.+?)(?:, ?\d+)?>$')
_ARRAY = re.compile(r'^(.+)\[(\d+)\]$')


def _value(draw, kind: str, name: str):
    if (m := _SEQUENCE.match(kind)) or (m := _ARRAY.match(kind)):
        inner = m.group(1)
        size = int(m.group(2)) if kind.endswith(']') else draw(st.integers(0, 4))
        if inner in ('uint8', 'octet', 'byte'):
            return bytes(draw(st.binary(min_size=size, max_size=size)))
        values = [_value(draw, inner, name) for _ in range(size)]
        return values
    if kind in ('double', 'float'):
        value = draw(FLOATS)
        return float(np.float32(value)) if kind == 'float' else value
    if kind in INTS:
        bits = INTS[kind]
        return draw(st.integers(-2 ** (bits - 1), 2 ** (bits - 1) - 1))
    if kind in UINTS:
        return draw(st.integers(0, 2 ** UINTS[kind] - 1))
    if kind == 'boolean':
        return draw(st.booleans())
    if kind.startswith('string') or kind.startswith('wstring'):
        return draw(FRAMES) if 'frame' in name else draw(st.text(max_size=8))
    return draw(message(message_class(kind)))


@st.composite
def message(draw, cls):
    """Draw an instance of ROS message class `cls`, every field random."""
    msg = cls()
    for name, kind in cls.get_fields_and_field_types().items():
        value = _value(draw, kind, name)
        if name == 'sec' and cls.__name__ == 'Time':
            value = draw(st.sampled_from([value, 1_700_000_000, 0]))
        try:
            setattr(msg, name, value)
        except (AssertionError, TypeError, ValueError):
            pass  # rclpy refuses it on assignment: it can never be received either
    return msg


@st.composite
def mutated_cloud(draw):
    """Draw a plausible organized cloud, then break one layout or value field."""
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import PointField
    h, w = draw(st.integers(1, 6)), draw(st.integers(1, 8))
    points = np.array(draw(st.lists(FLOATS, min_size=h * w * 3, max_size=h * w * 3)),
                      np.float64).astype(np.float32).reshape(h, w, 3)
    points = np.where(np.isfinite(points), np.clip(points, -3, 3), points).astype(np.float32)
    msg = make_cloud(points, draw(FRAMES), Time(sec=1_700_000_000, nanosec=0))
    what = draw(st.sampled_from(['none', 'point_step', 'row_step', 'height', 'width', 'data',
                                 'offset', 'datatype', 'overlap', 'count', 'bigendian',
                                 'fields', 'stamp']))
    if what in ('point_step', 'row_step', 'height', 'width'):
        setattr(msg, what, draw(st.integers(0, 2**32 - 1)))
    elif what == 'data':
        msg.data = array.array('B', bytes(msg.data)[: draw(st.integers(0, len(msg.data)))])
    elif what == 'offset':
        msg.fields[draw(st.integers(0, 2))].offset = draw(st.integers(0, 2**32 - 1))
    elif what == 'datatype':
        msg.fields[0].datatype = draw(st.integers(0, 255))
    elif what == 'overlap':
        msg.fields[0].datatype = PointField.FLOAT64
    elif what == 'count':
        msg.fields[1].count = draw(st.integers(0, 9))
    elif what == 'bigendian':
        msg.is_bigendian = True
    elif what == 'fields':
        msg.fields = msg.fields[: draw(st.integers(0, 2))]
    elif what == 'stamp':
        msg.header.stamp = Time(sec=draw(st.integers(-2**31, 2**31 - 1)),
                                nanosec=draw(st.integers(0, 2**32 - 1)))
    return msg


def _strategy(node, subscription):
    cls = subscription.msg_type
    if cls.__name__ == 'PointCloud2':
        return mutated_cloud() | message(cls)
    return message(cls)


def _nodes():
    from obb_fabric_perception.fabric_perception_node import FabricPerceptionNode
    from obb_fabric_perception.obstacle_detector_node import ObstacleDetectorNode
    from obb_fabric_planner.transport_planner_node import TransportPlannerNode
    from obb_fabric_predictor.fabric_predictor_node import FabricPredictorNode
    from obb_fabric_sim.sim_cell_node import SimCellNode
    return {
        'sim_cell': SimCellNode,
        'fabric_perception': FabricPerceptionNode,
        'obstacle_detector': ObstacleDetectorNode,
        'transport_planner': TransportPlannerNode,
        'fabric_predictor': FabricPredictorNode,
    }


@pytest.fixture(scope='module')
def ros():
    overrides = ['-p', 'fabric_predictor:model:=rigid', '-p', 'transport_planner:model:=rigid',
                 '-p', 'obstacle_detector:frames_to_average:=1']
    rclpy.init(args=ros_args_with_defaults(['test'], overrides))
    yield
    rclpy.shutdown()


def _fuzz(examples: int):
    """Return hypothesis settings for `examples` random inputs to a live node."""
    return settings(max_examples=examples, deadline=None, database=None,
                    suppress_health_check=list(HealthCheck))


def _call_counting(escaped: list, label: str, callback, *args) -> None:
    """Call `callback(*args)`; an exception that escapes it goes into `escaped`, re-raised."""
    try:
        callback(*args)
    except Exception as error:  # noqa: BLE001 (what this test counts)
        escaped.append(f'{label}{type(error).__name__}: {error}')
        raise


NODE_NAMES = ['fabric_perception', 'obstacle_detector', 'transport_planner', 'fabric_predictor',
              'sim_cell']


@pytest.mark.parametrize('name', NODE_NAMES)
def test_no_message_kills_a_node(ros, name):
    node = _nodes()[name]()
    escaped = []
    try:
        subscriptions = [s for s in node.subscriptions if s.msg_type is not None]
        assert subscriptions
        endpoint = next((s for s in subscriptions if s.topic_name.endswith('robot/endpoint')),
                        None)

        @_fuzz(150)
        @given(data=st.data())
        def feed(data):
            sub = data.draw(st.sampled_from(subscriptions))
            if endpoint is not None and data.draw(st.booleans()):
                # A valid endpoint stream first, so that clouds reach the OBB pipeline.
                from obb_fabric_msgs.msg import EndpointState
                for k in range(3):
                    state = EndpointState()
                    state.header.stamp.sec = 1_700_000_000 - 1 + k
                    state.position.x, state.position.z = 0.4, 0.45
                    endpoint.callback(state)
            msg = data.draw(_strategy(node, sub))
            # A callback that takes rclpy's message info too gets one, as from a fresh take.
            info = {'source_timestamp': time.time_ns(), 'received_timestamp': time.time_ns()}
            args = (msg, info) if len(inspect.signature(sub.callback).parameters) == 2 else (msg,)
            _call_counting(escaped, f'{sub.topic_name}: ', sub.callback, *args)

        feed()
    finally:
        node.destroy_node()
    assert not escaped
    log = getattr(node, 'input_log', None)
    if log is not None:
        assert log.failures == 0, f'the guard caught {log.failures} unexpected exception(s)'


def test_a_nan_endpoint_is_rejected_with_one_line(ros):
    from obb_fabric_msgs.msg import EndpointState

    from obb_fabric_perception.fabric_perception_node import FabricPerceptionNode
    node = FabricPerceptionNode()
    lines = []
    node.input_log.logger = type('L', (), {'warning': lines.append, 'error': lines.append})()
    try:
        callback = next(s.callback for s in node.subscriptions
                        if s.topic_name.endswith('robot/endpoint'))
        for _ in range(20):
            msg = EndpointState()
            msg.position.x = math.nan
            callback(msg)
        good = EndpointState()
        good.position.x = 0.4
        callback(good)
        assert len(node.endpoints) == 1, 'a good state after bad ones must be taken'
    finally:
        node.destroy_node()
    assert len(lines) == 1 and 'position.x is nan' in lines[0]
    assert node.input_log.counts['robot/endpoint'] == 20


class _Lines:
    """A logger stand-in that keeps every line (the guard's InputLog calls it)."""

    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(text)

    error = info = warning


def _perception(ros):
    from obb_fabric_perception.fabric_perception_node import FabricPerceptionNode
    node = FabricPerceptionNode()
    node.input_log.logger = _Lines()
    return node, {s.topic_name.rsplit('/', 1)[-1]: s.callback for s in node.subscriptions}


def test_overlapping_fields_are_rejected():
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import PointField

    from obb_fabric.pointcloud import MalformedCloudError, read_points
    msg = make_cloud(np.ones((2, 3, 3), np.float32), 'camera', Time())
    msg.fields[0].datatype = PointField.FLOAT64     # x over the bytes of x and y
    with pytest.raises(MalformedCloudError, match="'x' and 'y' overlap"):
        read_points(msg)


def test_all_inf_clouds_are_reported_as_such():
    from obb_fabric_perception.fabric_obb import fabric_obb
    cloud = np.full((20, 30, 3), np.inf, np.float32)
    result = fabric_obb(cloud, np.eye(4), np.array([0.4, 0.45, 0.3]))
    assert result.state is None and '600 infinite' in result.reason
    assert 'NaN' in fabric_obb(np.full((20, 30, 3), np.nan, np.float32), np.eye(4),
                               np.array([0.4, 0.45, 0.3])).reason


def test_backwards_stamps_are_warned(ros):
    from builtin_interfaces.msg import Time
    node, callbacks = _perception(ros)
    try:
        for sec in (100, 101, 99):
            callbacks['points'](make_cloud(np.ones((2, 3, 3), np.float32), 'camera',
                                           Time(sec=sec)))
    finally:
        node.destroy_node()
    back = [line for line in node.input_log.logger.lines if 'before the previous' in line]
    assert len(back) == 1 and '2.000 s before' in back[0]


def test_an_oversized_cloud_is_logged_not_dropped_silently(ros):
    from builtin_interfaces.msg import Time
    node, callbacks = _perception(ros)
    try:
        big = make_cloud(np.zeros((1000, 1100, 3), np.float32), 'camera', Time(sec=5))
        big.data = array.array('B', bytes(60 * 10**6))   # 60 MB, as one from a broken driver
        big.height, big.width, big.row_step = 1, 60 * 10**6 // 12, 60 * 10**6
        callbacks['points'](big)
    finally:
        node.destroy_node()
    assert any('57.2 MiB' in line and 'max_cloud_bytes' in line
               for line in node.input_log.logger.lines), node.input_log.logger.lines


def test_malformed_obstacles_keep_the_last_good_ones(ros):
    from obb_fabric_msgs.msg import Obstacle, ObstacleArray
    node, callbacks = _perception(ros)
    try:
        good = ObstacleArray(obstacles=[Obstacle()])
        good.obstacles[0].max_corner.x = 0.1
        callbacks['obstacles'](good)
        bad = ObstacleArray(obstacles=[Obstacle()])
        bad.obstacles[0].min_corner.x = 0.5          # min > max
        callbacks['obstacles'](bad)
        nan = ObstacleArray(obstacles=[Obstacle()])
        nan.obstacles[0].max_corner.z = math.nan
        callbacks['obstacles'](nan)
        assert node.obstacles == [((0.0, 0.0, 0.0), (0.1, 0.0, 0.0))]
    finally:
        node.destroy_node()
    lines = node.input_log.logger.lines
    assert len(lines) == 1 and 'min x 0.5 > max x 0.0' in lines[0]
    assert node.input_log.counts['obstacles'] == 2


def test_no_request_kills_the_prediction_service(ros):
    from obb_fabric_predictor.fabric_predictor_node import FabricPredictorNode
    node = FabricPredictorNode()
    escaped = []
    try:
        service = next(s for s in node.services if s.srv_name.endswith('predict_fabric_motion'))

        @_fuzz(100)
        @given(request=message(service.srv_type.Request))
        def feed(request):
            _call_counting(escaped, '', service.callback, request, service.srv_type.Response())

        feed()
    finally:
        node.destroy_node()
    assert not escaped
