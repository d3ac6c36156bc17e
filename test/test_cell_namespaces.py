"""Two cells side by side: `obb-fabric bringup --bag ... --namespace cellN`, over real DDS.

Each cell replays its own shipped bag (one with an obstacle, one without) under its own
namespace; a probe checks that every stream, the latched obstacles, /clock and TF stay in
their cell, that nothing is published outside the namespaces, and that bag mode runs the
pipeline on simulation time while the player keeps the wall clock: cell2's planner, asked to
plan, takes the observed boxes as fresh (their capture stamps against its /clock time, both
the bag's; on the wall clock they would be years old).
"""

import os
import pathlib
import signal
import subprocess
import sys

os.environ['ROS_DOMAIN_ID'] = '44'

import pytest  # noqa: E402
import rclpy  # noqa: E402
from obb_fabric_msgs.action import PlanTransport  # noqa: E402
from obb_fabric_msgs.msg import FabricObb, ObstacleArray  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from tf2_msgs.msg import TFMessage  # noqa: E402
from wait_helpers import wait_until  # noqa: E402

from obb_fabric.bag import BagReader  # noqa: E402
from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS  # noqa: E402
from obb_fabric.tf_io import TF_STATIC_QOS  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
CELLS = {'cell1': ROOT / 'bags/twin_A_none_s1_0000.mcap',
         'cell2': ROOT / 'bags/twin_B_case3_s3_0000.mcap'}


def _bag_clock_range(path):
    times = [log_time for _, _, log_time in BagReader(path).messages()]
    return min(times) * 1e-9, max(times) * 1e-9


def _parameter(node, fqn, name):
    client = node.create_client(GetParameters, f'{fqn}/get_parameters')
    assert client.wait_for_service(timeout_sec=20.0), fqn
    future = client.call_async(GetParameters.Request(names=[name]))
    rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
    return future.result().values[0].bool_value


@pytest.mark.skipif(not all(p.exists() for p in CELLS.values()), reason='no shipped bags')
def test_two_namespaced_bag_cells_run_side_by_side_without_cross_talk():
    rclpy.init()
    probe = Node('namespace_probe')
    got = {cell: {'obb': [], 'obstacles': [], 'clock': [], 'tf_static': []} for cell in CELLS}
    for cell in CELLS:
        box = got[cell]
        probe.create_subscription(FabricObb, f'/{cell}/fabric/obb', box['obb'].append,
                                  RELIABLE_QOS)
        probe.create_subscription(ObstacleArray, f'/{cell}/obstacles', box['obstacles'].append,
                                  LATCHED_QOS)
        probe.create_subscription(Clock, f'/{cell}/clock', box['clock'].append, 10)
        probe.create_subscription(TFMessage, f'/{cell}/tf_static', box['tf_static'].append,
                                  TF_STATIC_QOS)
    stray = []
    probe.create_subscription(FabricObb, '/fabric/obb', stray.append, RELIABLE_QOS)
    probe.create_subscription(Clock, '/clock', stray.append, 10)
    exe = pathlib.Path(sys.executable).parent / 'obb-fabric'
    cells = {cell: subprocess.Popen(
        [str(exe), 'bringup', '--bag', str(bag), '--namespace', cell, '--duration', '40',
         '-p', 'fabric_predictor:model:=rigid', '-p', 'transport_planner:model:=rigid',
         '-p', 'bag_player:delay:=6.0', '-p', 'bag_player:rate:=0.5'],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        for cell, bag in CELLS.items()}
    try:
        # Sim time in bag mode: the pipeline on /clock, the player on the wall clock.
        assert _parameter(probe, '/cell1/fabric_perception', 'use_sim_time')
        assert _parameter(probe, '/cell2/transport_planner', 'use_sim_time')
        assert not _parameter(probe, '/cell1/bag_player', 'use_sim_time')
        def ready():
            # cell2's detector publishes an empty result first when the fabric hides the
            # obstacle's top, then the obstacle (retry_when_none).
            return all(len(got[c]['obb']) >= 10 for c in CELLS) and got['cell1']['obstacles'] \
                and any(m.obstacles for m in got['cell2']['obstacles'])

        wait_until(ready, 60.0, every=lambda: rclpy.spin_once(probe, timeout_sec=0.1), period=0)
        stages = _plan_stages(probe, '/cell2/plan_transport')
    finally:
        for process in cells.values():
            process.send_signal(signal.SIGINT)
        errors = {cell: p.communicate(timeout=30)[1] for cell, p in cells.items()}
        probe.destroy_node()
        rclpy.shutdown()
    for cell, bag in CELLS.items():
        box = got[cell]
        assert len(box['obb']) >= 10, (cell, errors[cell][-2000:])
        low, high = _bag_clock_range(bag)
        clock = [c.clock.sec + 1e-9 * c.clock.nanosec for c in box['clock']]
        assert clock and all(low - 1e-6 <= t <= high + 1e-6 for t in clock), cell
        stamps = [b.header.stamp.sec + 1e-9 * b.header.stamp.nanosec for b in box['obb']]
        assert all(low <= t <= high for t in stamps), cell
        assert box['tf_static'] == []   # a bag of the twin carries no TF: the fallback pose
    # Only cell2's bag has an obstacle: its latched result does not leak into cell1.
    assert all(len(m.obstacles) == 0 for m in got['cell1']['obstacles'])
    assert [len(m.obstacles) for m in got['cell2']['obstacles']][-1] == 1
    assert stray == []
    # (not 'the fabric at rest', the planner's choice for stale boxes)
    assert any(s.startswith('predicting from the last') for s in stages), stages


def _plan_stages(node, action):
    """Send a PlanTransport goal (the paper's start and goal, no execution); return its stages."""
    client = ActionClient(node, PlanTransport, action)
    assert client.wait_for_server(timeout_sec=20.0), action
    stages = []
    sent = client.send_goal_async(PlanTransport.Goal(),
                                  feedback_callback=lambda f: stages.append(f.feedback.stage))
    rclpy.spin_until_future_complete(node, sent, timeout_sec=10.0)
    assert sent.result() is not None and sent.result().accepted
    result = sent.result().get_result_async()
    rclpy.spin_until_future_complete(node, result, timeout_sec=30.0)
    assert result.result() is not None, stages
    return stages
