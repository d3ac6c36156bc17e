"""Rates in the running graph, over real DDS (behaviour only: speed lives in `bench graph`).

- fabric_predictor publishes a rolling prediction for every box once L boxes are buffered, and
  a rollout slower than the camera loses no box (no restarted window);
- `bench graph`'s probe pairs clouds, boxes and predictions of a looped bag correctly;
- (slow) `bench graph` itself: `bringup --bag` looped, measured by the probe over DDS.
"""

import os
import time

import numpy as np
import pytest

os.environ['ROS_DOMAIN_ID'] = '47'

import rclpy  # noqa: E402
from obb_fabric_msgs.msg import EndpointState, FabricObb, FabricObbSeries  # noqa: E402
from wait_helpers import spin_in_thread, wait_until  # noqa: E402

from obb_fabric.obb import obb_to_msg  # noqa: E402
from obb_fabric.paths import bags_dir  # noqa: E402
from obb_fabric.qos import RELIABLE_QOS  # noqa: E402
from obb_fabric_app.graph_bench import ProbeRecord, run_graph, summarize  # noqa: E402
from obb_fabric_predictor.baselines import at_rest_observation  # noqa: E402
from obb_fabric_predictor.fabric_predictor_node import seconds_stamp  # noqa: E402
from obb_fabric_predictor.rollout import CAMERA_PERIOD  # noqa: E402

START = np.array([0.35, 0.45, -1.0])


def _endpoint(t):
    msg = EndpointState()
    msg.header.stamp, msg.header.frame_id = seconds_stamp(t), 'base_link'
    msg.position.x, msg.position.y, msg.position.z = map(float, START)
    return msg


@pytest.mark.parametrize('slow_rollout', [0.0, 0.2])
def test_every_box_after_the_first_l_gets_a_prediction_and_none_is_lost(slow_rollout):
    rclpy.init(args=['--ros-args', '-p', 'fabric_predictor:model:=rigid'])
    from obb_fabric_predictor.fabric_predictor_node import FabricPredictorNode
    predictor = FabricPredictorNode()
    if slow_rollout:   # a rollout 2.6 camera periods long, as on a loaded machine
        rollout = predictor.rolling.rollout
        predictor.rolling.rollout = lambda *a: (time.sleep(slow_rollout), rollout(*a))[1]
    probe = rclpy.create_node('rate_probe')
    executor = spin_in_thread(predictor, probe, threads=3)
    series = []
    probe.create_subscription(FabricObbSeries, '/fabric/predicted', series.append, RELIABLE_QOS)
    boxes = probe.create_publisher(FabricObb, '/fabric/obb', RELIABLE_QOS)
    endpoints = probe.create_publisher(EndpointState, '/robot/endpoint', RELIABLE_QOS)
    state = at_rest_observation(START, 1)[0][0]
    t0, count, window = 500.0, 20, predictor.window
    last = seconds_stamp(t0 + (count - 1) * CAMERA_PERIOD)   # each loop's last box
    try:
        assert wait_until(lambda: predictor.count_subscribers('/fabric/predicted') >= 1
                          and boxes.get_subscription_count() >= 1
                          and endpoints.get_subscription_count() >= 1, 10.0, period=0.05)
        for loop in range(2):   # the same stamps twice: a looped bag jumps back in time
            for t in (t0 - 0.05, t0 - 0.03):   # the robot's state streams before the boxes
                endpoints.publish(_endpoint(t))
            time.sleep(0.2)
            for k in range(count):   # at the camera's rate
                t = t0 + k * CAMERA_PERIOD
                endpoints.publish(_endpoint(t - 0.01))
                endpoints.publish(_endpoint(t + 0.01))
                boxes.publish(obb_to_msg(state, seconds_stamp(t)))
                time.sleep(CAMERA_PERIOD)
                if not slow_rollout and k >= window - 1:
                    # A rollout that keeps up: the next box waits for this one's prediction, so
                    # that a host stall (a loaded CI machine) cannot make it one that lags.
                    due_so_far = loop * (count - window + 1) + k - window + 2
                    wait_until(lambda n=due_so_far: len(series) >= n, 5.0, period=0.005)
            # The loop's last box gets its prediction (then every earlier one is in too), however
            # slow the host: a fixed sleep lost it on a loaded CI machine.
            wait_until(lambda n=loop + 1: sum(s.header.stamp == last for s in series) >= n, 10.0)
    finally:
        executor.shutdown()
        for node in (predictor, probe):
            node.destroy_node()
        rclpy.shutdown()
    stamps = [round(s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec - t0, 4) for s in series]
    due = [round(k * CAMERA_PERIOD, 4) for k in range(window - 1, count)]
    # The window never restarted: each loop's last box got its prediction, from a full window,
    # also after the jump back in time.
    assert stamps.count(due[-1]) == 2 and set(stamps) <= set(due)
    if not slow_rollout:
        assert stamps == due + due            # one per box
    else:
        assert 8 <= len(stamps) < len(due)    # one per rollout time, the newest window each


def test_probe_pairs_each_box_with_its_cloud_in_a_looped_replay():
    record = ProbeRecord()
    period_ns = 76_923_077
    for loop in range(2):   # the same stamps twice, 3 s apart
        for k in range(8):
            t = 3.0 * loop + k * 0.077
            stamp = k * period_ns
            record.clouds.append((stamp, t))
            if k != 3:      # one box lost: the window after it is not due
                record.boxes.append((stamp, t + 0.020))
                if k >= 4 and k != 6:
                    record.predicted.append((stamp, t + 0.030))
    figures = summarize(record, window=5, period=period_ns * 1e-9)
    assert figures['latency_p50_ms'] == pytest.approx(20.0)
    assert figures['latency_p95_ms'] == pytest.approx(20.0)
    # Box 3 lost: no five boxes in a row, so no prediction is due.
    assert figures['predictions_due'] == 0
    record.boxes.insert(3, (3 * period_ns, 0.3))
    record.boxes.insert(3 + 8, (3 * period_ns, 3.3))
    figures = summarize(record, window=5, period=period_ns * 1e-9)
    assert figures['predictions_due'] == 8            # boxes 4..7 of each loop
    assert figures['predicted_of_due'] == 6           # box 6 of each loop got none
    # A partial box (the predictor skips it) breaks the sequence for the predictor's count.
    record.partial.append(record.boxes[5])          # box 5 of the first loop
    figures = summarize(record, window=5, period=period_ns * 1e-9)
    assert figures['partial_boxes'] == 1
    assert figures['predictions_due'] == 5            # loop 1: box 4; loop 2: boxes 4..7
    assert figures['predicted_of_due'] == 4           # less box 6 of loop 2
    assert (figures['predictions_due_all'], figures['predicted_of_due_all']) == (8, 6)


@pytest.mark.slow
def test_bench_graph_measures_the_running_graph():
    figures = run_graph(str(bags_dir() / 'twin_A_case1_s2_0000.mcap'), 8.0, False,
                        ['-p', 'fabric_predictor:model:=rigid',
                         '-p', 'transport_planner:model:=rigid'])
    assert figures['clouds'] > 50 and figures['boxes'] > 20
    assert 0.0 < figures['latency_p50_ms'] <= figures['latency_p95_ms']
    assert figures['predicted_of_due'] > 0
