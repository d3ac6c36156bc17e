"""The fabric_predictor node in its own process, over DDS: service, rolling topic, bad model."""

import os
import subprocess
import sys

import numpy as np
import pytest

os.environ['ROS_DOMAIN_ID'] = '51'

import rclpy  # noqa: E402
from obb_fabric_msgs.msg import EndpointState, FabricObb, FabricObbSeries  # noqa: E402
from obb_fabric_msgs.srv import PredictFabricMotion  # noqa: E402
from wait_helpers import wait_until  # noqa: E402

from obb_fabric.obb import obb_from_msg, obb_to_msg  # noqa: E402
from obb_fabric.qos import RELIABLE_QOS  # noqa: E402
from obb_fabric_predictor.baselines import at_rest_observation  # noqa: E402
from obb_fabric_predictor.bench import candidate_futures  # noqa: E402
from obb_fabric_predictor.checkpoint import save_checkpoint  # noqa: E402
from obb_fabric_predictor.config import ModelConfig  # noqa: E402
from obb_fabric_predictor.fabric_predictor_node import seconds_stamp  # noqa: E402
from obb_fabric_predictor.model import build_model  # noqa: E402
from obb_fabric_predictor.registry import load_predictor  # noqa: E402
from obb_fabric_predictor.rollout import CAMERA_PERIOD  # noqa: E402

START = np.array([0.35, 0.45, -1.0])


def start_node(model, *extra):
    return subprocess.Popen(
        [sys.executable, '-m', 'obb_fabric_predictor.fabric_predictor_node', '--ros-args',
         '-p', f'model:={model}', *extra], env=dict(os.environ),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def endpoint_msg(t, pv):
    msg = EndpointState()
    msg.header.stamp = seconds_stamp(t)
    msg.header.frame_id = 'base_link'
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in pv[:3])
    msg.velocity.x, msg.velocity.y, msg.velocity.z = (float(v) for v in pv[3:])
    return msg


@pytest.fixture(scope='module')
def checkpoint(tmp_path_factory):
    model = build_model(ModelConfig(d_model=32, n_heads=4, d_feedforward=64))
    return save_checkpoint(tmp_path_factory.mktemp('ckpt') / 'tiny.pt', model.eval(),
                           weights_dtype='float32')


def test_service_and_rolling_topic_match_the_in_process_rollout(checkpoint, ros_client):
    client = ros_client
    process = start_node(checkpoint)
    try:
        cli = client.create_client(PredictFabricMotion, 'predict_fabric_motion')
        assert cli.wait_for_service(timeout_sec=60), 'service did not come up'
        observed_s, observed_pv = at_rest_observation(START)
        observed_s[:, 6] += np.linspace(0, 0.1, 5)  # a swinging fabric, not a constant
        future = candidate_futures(1)[0]
        request = PredictFabricMotion.Request()
        request.observed = [obb_to_msg(s, seconds_stamp(k * CAMERA_PERIOD))
                            for k, s in enumerate(observed_s)]
        request.observed_endpoint = [endpoint_msg(k * CAMERA_PERIOD, pv)
                                     for k, pv in enumerate(observed_pv)]
        request.future_endpoint = [endpoint_msg((5 + k) * CAMERA_PERIOD, pv)
                                   for k, pv in enumerate(future)]
        future_call = cli.call_async(request)
        rclpy.spin_until_future_complete(client, future_call, timeout_sec=30)
        response = future_call.result()
        assert response is not None and response.success, response
        got = np.array([obb_from_msg(b) for b in response.predicted.boxes])
        expected = load_predictor(str(checkpoint)).rollout(observed_s, observed_pv, future[None])
        np.testing.assert_allclose(got, expected[0], atol=1e-5)
        assert response.predicted.boxes[-1].header.stamp == request.future_endpoint[-1].header.stamp

        bad = PredictFabricMotion.Request()
        bad.observed = request.observed[:2]
        bad.observed_endpoint = request.observed_endpoint[:2]
        bad.future_endpoint = request.future_endpoint
        future_call = cli.call_async(bad)
        rclpy.spin_until_future_complete(client, future_call, timeout_sec=30)
        assert not future_call.result().success
        assert 'at least 5' in future_call.result().message

        series = []
        client.create_subscription(FabricObbSeries, '/fabric/predicted', series.append,
                                   RELIABLE_QOS)
        boxes = client.create_publisher(FabricObb, '/fabric/obb', RELIABLE_QOS)
        endpoints = client.create_publisher(EndpointState, '/robot/endpoint', RELIABLE_QOS)

        def observe():
            for k in range(8):
                t = 100 + k * CAMERA_PERIOD
                endpoints.publish(endpoint_msg(t - 0.01, observed_pv[0]))
                endpoints.publish(endpoint_msg(t + 0.01, observed_pv[0]))
                rclpy.spin_once(client, timeout_sec=0.02)
                boxes.publish(obb_to_msg(observed_s[0], seconds_stamp(t)))
                rclpy.spin_once(client, timeout_sec=0.05)

        wait_until(lambda: series, 20, every=observe, period=0.0)
        assert series, 'no /fabric/predicted series'
        assert len(series[0].boxes) == 13
        # The endpoint is still, so every predicted box is stamped one period after the last.
        first = series[0].boxes[0].header.stamp
        last_obs = series[0].header.stamp
        assert abs((first.sec + 1e-9 * first.nanosec) - (last_obs.sec + 1e-9 * last_obs.nanosec)
                   - CAMERA_PERIOD) < 1e-6
    finally:
        process.terminate()
        process.wait(timeout=20)


def test_missing_checkpoint_stops_with_a_clear_error(tmp_path):
    process = start_node(tmp_path / 'absent.pt')
    out, _ = process.communicate(timeout=60)
    assert process.returncode != 0
    assert 'predictor checkpoint not found' in out


def test_incompatible_checkpoint_stops_with_a_clear_error(tmp_path):
    import torch
    path = tmp_path / 'other.pt'
    torch.save({'format': 'something-else'}, path)
    process = start_node(path)
    out, _ = process.communicate(timeout=60)
    assert process.returncode != 0
    assert 'is not an obb_fabric_predictor/1 checkpoint' in out
