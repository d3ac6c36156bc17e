"""A recorded bag through perception: offline CLI, and bag_player -> fabric_perception over DDS.

The bag is made here like the twin's (clouds, endpoint states, true OBBs and true obstacles),
from synthetic frames of a sheet swinging as the endpoint moves at constant velocity, so the
expected OBB stream is known. The twin's shipped bags, once in bags/, are checked the same way
by `obb-fabric perceive BAG --truth` (docs/results.md).
"""

import json
import os
import time

import numpy as np
import pytest

os.environ['ROS_DOMAIN_ID'] = '81'

import rclpy  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from obb_fabric_msgs.msg import EndpointState, FabricObb, Obstacle, ObstacleArray  # noqa: E402
from wait_helpers import wait_until

from obb_fabric.bag import BagReader, BagWriter  # noqa: E402
from obb_fabric.bag_player_node import BagPlayerNode  # noqa: E402
from obb_fabric.cell_geometry import PAPER_CASES, START  # noqa: E402
from obb_fabric.obb import (  # noqa: E402
    obb_from_msg,
    obb_from_points,
    obb_to_msg,
)
from obb_fabric.paths import bags_dir  # noqa: E402
from obb_fabric.pointcloud import make_cloud  # noqa: E402
from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS  # noqa: E402
from obb_fabric_app.bringup import NodeThreads  # noqa: E402
from obb_fabric_app.cli import main as cli_main  # noqa: E402
from obb_fabric_perception import offline  # noqa: E402
from obb_fabric_perception.fabric_perception_node import FabricPerceptionNode  # noqa: E402
from obb_fabric_perception.synthetic_scene import (  # noqa: E402
    SheetPose,
    SyntheticCamera,
    obstacle_box,
)

T0 = 1_700_000_300.0
FRAMES = 6
VELOCITY = np.array([-0.4, 0.0, 0.0])
CASE = PAPER_CASES[0]


def _stamp(seconds: float) -> Time:
    return Time(sec=int(seconds), nanosec=int(round((seconds % 1) * 1e9)))


def _ns(seconds: float) -> int:
    return int(round(seconds * 1e9))


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('bag') / 'swing.mcap'
    camera = SyntheticCamera(width=280, height=200)
    box = obstacle_box(CASE)
    with BagWriter(path) as writer:
        obstacles = ObstacleArray()
        obstacles.header.stamp, obstacles.header.frame_id = _stamp(T0), 'base_link'
        true_box = Obstacle(x_min=CASE.x_min, x_max=CASE.x_max, z_max=CASE.z_max)
        true_box.min_corner.x, true_box.min_corner.y, true_box.min_corner.z = box[0]
        true_box.max_corner.x, true_box.max_corner.y, true_box.max_corner.z = box[1]
        obstacles.obstacles = [true_box]
        writer.write('/sim/obstacles', obstacles, _ns(T0), 'latched')
        # Endpoint states at 100 Hz; a frame every 1/13 s, lifted clear of the obstacle.
        for k in range(int(FRAMES / 13.0 * 100) + 2):
            t = T0 + 0.01 * k
            state = EndpointState()
            state.header.stamp, state.header.frame_id = _stamp(t), 'base_link'
            p = START + [0.0, 0.0, 0.08] + VELOCITY * (t - T0)
            state.position.x, state.position.y, state.position.z = map(float, p)
            state.velocity.x = float(VELOCITY[0])
            writer.write('/robot/endpoint', state, _ns(t), 'reliable')
        for i in range(FRAMES):
            t = T0 + 0.005 + i / 13.0
            endpoint = START + [0.0, 0.0, 0.08] + VELOCITY * (t - T0)
            sheet = SheetPose(endpoint=tuple(endpoint), tilt=np.radians(5.0 * i), bow=0.005)
            cloud = make_cloud(camera.render(sheet, box, seed=i), 'camera', _stamp(t))
            writer.write('/camera/points', cloud, _ns(t), 'sensor')
            truth = obb_to_msg(obb_from_points(sheet.surface().reshape(-1, 3)), _stamp(t))
            writer.write('/sim/fabric_obb', truth, _ns(t), 'reliable')
    return path


def test_offline_perception_follows_the_true_obbs(bag):
    obstacles = offline.bag_truth_obstacles(bag)
    frames = offline.perceive_bag(bag, obstacles=obstacles)
    assert len(frames) == FRAMES
    for i, frame in enumerate(frames):
        assert frame.state is not None, frame.reason
        assert frame.truth is not None
        # The clamp hides the sheet's top: the box is shorter and its center lower.
        assert np.linalg.norm(frame.state[:3] - frame.truth[:3]) < 0.012
        assert abs(frame.state[3] - frame.truth[3]) < 0.03
        assert abs(frame.state[4] - frame.truth[4]) < 0.012
        assert np.degrees(abs(frame.state[6] - frame.truth[6])) < 1.5
        assert frame.state[6] == pytest.approx(np.pi / 2 + np.radians(5.0 * i), abs=0.03)
    summary = offline.obb_accuracy(frames)
    assert summary['full']['frames'] + summary['partial']['frames'] == FRAMES


def test_cli_perceive_and_obstacles_print_one_line_per_frame(bag, capsys):
    assert cli_main(['perceive', str(bag), '--json', '--truth', '--obstacles', 'truth']) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    frames, summary = lines[:-1], lines[-1]['accuracy']
    assert len(frames) == FRAMES
    assert all({'stamp', 'center', 'size', 'theta', 'point_count', 'partial'} <= set(f)
               for f in frames)
    assert summary['obb']['frames'] == FRAMES
    assert cli_main(['obstacles', str(bag), '--json']) == 0
    # Quarter resolution and a grazing view: the top is found, its bounds to a few pixels.
    (found,) = json.loads(capsys.readouterr().out)
    assert found['z_max'] == pytest.approx(CASE.z_max, abs=3e-3)
    assert found['x_min'] == pytest.approx(CASE.x_min, abs=0.03)


def _shipped_bag():
    bags = sorted(bags_dir().glob('*.mcap'), key=lambda p: p.stat().st_size)
    return bags[0] if bags else None


def _node_stream(path, rate: float, obstacles=None) -> list:
    """Play `path` through bag_player -> fabric_perception over DDS; return the OBB messages.

    `obstacles`, an ObstacleArray, is latched on /obstacles first (as obstacle_detector would).
    """
    rclpy.init(args=['--ros-args', '-p', f'bag_player:bag_path:={path}',
                     '-p', f'bag_player:rate:={rate}', '-p', 'bag_player:topics:=' +
                     '["/camera/points", "/robot/endpoint"]'])
    threads = NodeThreads()      # an executor per node, as separate processes would have
    perception = threads.add(FabricPerceptionNode())
    probe = threads.add(rclpy.create_node('bag_probe'))
    received = []
    probe.create_subscription(FabricObb, '/fabric/obb', received.append, RELIABLE_QOS)
    if obstacles is not None:
        probe.create_publisher(ObstacleArray, '/obstacles', LATCHED_QOS).publish(obstacles)
        wait_until(lambda: perception.obstacles is not None, 5.0, period=0.05)
    time.sleep(1.0)
    player = threads.add(BagPlayerNode())
    try:
        assert player.finished.wait(120.0)
        time.sleep(2.0)
    finally:
        threads.stop()
        rclpy.shutdown()
    return received


def _check_stream(received, expected, tolerance, count_tolerance=0):
    for msg in received:
        frame = expected[round(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, 4)]
        assert msg.header.frame_id == 'base_link'
        np.testing.assert_allclose(obb_from_msg(msg), frame.state, atol=tolerance)
        assert abs(msg.point_count - frame.point_count) <= count_tolerance * frame.point_count
        if count_tolerance == 0:
            assert msg.partial == frame.partial


def test_bag_player_through_the_node_gives_the_expected_obb_stream(bag):
    expected = {round(f.stamp, 4): f for f in offline.perceive_bag(bag)}
    received = _node_stream(bag, rate=0.5)
    # Best-effort clouds may drop one on a loaded machine; every OBB that came is exact.
    assert len(received) >= FRAMES - 1
    _check_stream(received, expected, 1e-6)


@pytest.mark.skipif(_shipped_bag() is None, reason='no shipped bag in bags/ yet')
def test_shipped_bag_through_the_node_matches_the_offline_stream():
    path = _shipped_bag()
    frames = offline.perceive_bag(path, obstacles=offline.bag_truth_obstacles(path))
    expected = {round(f.stamp, 4): f for f in frames if f.state is not None}
    latched = [m for _, m, _ in BagReader(path).messages([offline.TRUTH_OBSTACLES_TOPIC])]
    received = _node_stream(path, rate=0.5, obstacles=latched[-1] if latched else None)
    assert len(received) >= 0.8 * len(expected)
    # The node waits for the endpoint state after each capture stamp and interpolates, as
    # offline; on a loaded machine a state may come later than endpoint_wait, and the cloud
    # is extrapolated a few ms: the box moves well under 1 mm, a voxel or two change sides.
    _check_stream(received, expected, 1e-3, count_tolerance=0.01)
