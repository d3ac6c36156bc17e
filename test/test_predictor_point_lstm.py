"""PointLSTM: forward and backward on a tiny batch, its pieces, and its use as a predictor."""

import json

import numpy as np
import pytest
import torch

from obb_fabric.cell_geometry import START
from obb_fabric_app.cli import main as cli_main
from obb_fabric_predictor.baselines import at_rest_observation
from obb_fabric_predictor.config import PointLSTMConfig
from obb_fabric_predictor.evaluate import evaluate
from obb_fabric_predictor.point_lstm import (
    PointLSTM,
    chamfer,
    points_on_boxes,
    save_point_lstm,
    subsample,
    train_point_lstm,
)
from obb_fabric_predictor.registry import load_predictor
from obb_fabric_predictor.synthetic import synthetic_dataset

TINY = PointLSTMConfig(points=12, neighbours=4, states=(8, 8), epochs=1, batch_size=8)


def test_forward_and_backward_on_a_tiny_batch():
    torch.manual_seed(0)
    model = PointLSTM(TINY)
    observed = 0.1 * torch.randn(3, 5, 12, 3)
    observed_pv, future_pv = 0.1 * torch.randn(3, 5, 6), 0.1 * torch.randn(3, 7, 6)
    predicted = model(observed, observed_pv, future_pv)
    assert predicted.shape == (3, 7, 12, 3)
    target = 0.1 * torch.randn(3, 7, 20, 3)
    valid = torch.ones(3, 7, 20, dtype=torch.bool)
    valid[..., 15:] = False
    loss = chamfer(predicted, target, valid)
    loss.backward()
    grads = [p.grad for p in model.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert sum(float(g.abs().sum()) for g in grads) > 0
    # A batch of one observation is shared by every candidate.
    shared = model(observed[:1], observed_pv[:1], future_pv)
    single = model(observed[:1], observed_pv[:1], future_pv[1:2])
    torch.testing.assert_close(shared[1:2], single, atol=1e-5, rtol=0)


def test_points_move_with_the_endpoint_plus_a_learned_displacement():
    model = PointLSTM(TINY)
    for p in model.head.parameters():
        torch.nn.init.zeros_(p)                 # no learned displacement
    observed = 0.1 * torch.randn(1, 5, 12, 3)
    observed_pv = torch.zeros(1, 5, 6)
    future_pv = torch.zeros(1, 3, 6)
    future_pv[0, :, 0] = torch.tensor([0.01, 0.03, 0.06])
    predicted = model(observed, observed_pv, future_pv)
    torch.testing.assert_close(predicted[0, -1] - observed[0, -1],
                               torch.tensor([0.06, 0.0, 0.0]).expand(12, 3))


def test_chamfer_of_known_clouds():
    a = torch.tensor([[0.0, 0, 0], [1.0, 0, 0]])
    b = torch.tensor([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0], [9.0, 9, 9]])
    valid = torch.tensor([True, True, True, False])
    # a -> b: 0, 0; b -> a: 0, 0, 2^2 (the invalid point ignored): (0 + 4/3)
    torch.testing.assert_close(chamfer(a, b, valid), torch.tensor(4.0 / 3.0))
    torch.testing.assert_close(chamfer(b[:2], b, torch.tensor([True, True, False, False])),
                               torch.tensor(0.0))


def test_subsample_uses_valid_points_only():
    cloud = np.full((2, 10, 3), np.nan)
    cloud[0, :4] = np.arange(12).reshape(4, 3)
    cloud[1, :10] = 1.0
    out = subsample(cloud, 6)
    assert out.shape == (2, 6, 3) and np.isfinite(out).all()
    assert {tuple(p) for p in out[0]} == {tuple(p) for p in cloud[0, :4]}
    drawn = subsample(cloud, 6, np.random.default_rng(0))
    assert set(map(tuple, drawn[0])) <= set(map(tuple, cloud[0, :4]))
    with pytest.raises(ValueError, match='no fabric point'):
        subsample(np.full((1, 4, 3), np.nan), 3)


def test_stand_in_cloud_spans_the_box_face():
    state, _ = at_rest_observation(START)
    cloud = points_on_boxes(state[-1], 49)
    assert cloud.shape == (49, 3)
    np.testing.assert_allclose(cloud.mean(axis=0), state[-1, :3], atol=1e-9)
    extent = np.ptp(cloud, axis=0)
    assert 0.8 * state[-1, 3] < extent[2] < state[-1, 3]   # theta = pi/2: l_x along z
    assert 0.8 * state[-1, 4] < extent[1] < state[-1, 4]


def test_trained_checkpoint_is_a_predictor_with_and_without_points(tmp_path):
    dataset = synthetic_dataset(8, seed=1)
    model, history = train_point_lstm(dataset, TINY, progress=None)
    assert len(history) == 1 and np.isfinite(history[0]['val_loss'])
    path = save_point_lstm(tmp_path / 'point_lstm.pt', model, {'command': 'test'})
    predictor = load_predictor(str(path))
    observed_s, observed_pv = at_rest_observation(START)
    future = np.tile(np.concatenate([START, np.zeros(3)]), (4, 6, 1))
    future[..., 0] -= np.linspace(0.01, 0.06, 6)
    boxes = predictor.rollout(observed_s, observed_pv, future)   # planner: no points
    assert boxes.shape == (4, 6, 7) and np.isfinite(boxes).all()
    seg = dataset.segments('test')[0]
    with_points = predictor.rollout(dataset.state[seg[:5]], dataset.pv[seg[:5]],
                                    dataset.pv[seg[5:]][None],
                                    observed_points=dataset.points[seg[:5]])
    assert with_points.shape == (1, len(seg) - 5, 7)
    figures = evaluate(predictor, dataset, 'test')
    assert figures['window']['sequences'] == len(dataset.windows('test', 5))
    assert 0 <= figures['rollout']['AIOU'] <= 1
    # Fig. 8's panels: boxes, plus the mesh nodes and predicted points where a model has them.
    from obb_fabric_predictor.figures import plot_rollouts
    from obb_fabric_predictor.msd import MsdPredictor
    plot_rollouts({'rigid': load_predictor('rigid'), 'msd': MsdPredictor(),
                   'point_lstm': predictor}, dataset, tmp_path / 'fig8.png', every=6)
    assert (tmp_path / 'fig8.png').stat().st_size > 10_000


def test_cli_evaluate_takes_a_point_lstm_checkpoint_and_msd(tmp_path, capsys):
    """`obb-fabric evaluate --model CKPT msd`: one Table II row each, on the same test set."""
    dataset = synthetic_dataset(6, seed=3)
    model, _ = train_point_lstm(dataset, TINY, progress=None)
    ckpt = save_point_lstm(tmp_path / 'point_lstm.pt', model, {'command': 'test'})
    data = dataset.save(tmp_path / 'data.npz')
    assert cli_main(['evaluate', '--model', str(ckpt), 'msd', '--data', str(data), '--json']) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r['model'] for r in rows] == [str(ckpt), 'msd']
    for row in rows:
        assert row['rollout']['sequences'] == len(dataset.trajectory_ids('test'))
        assert row['window']['ADE_mm'] > 0 and 0 <= row['rollout']['FIOU'] <= 1


def test_config_rejects_a_bad_setting_by_name():
    with pytest.raises(ValueError, match='points'):
        PointLSTMConfig(points=0)
    with pytest.raises(ValueError, match='states'):
        PointLSTMConfig(states=(8,))
    assert PointLSTMConfig(states=[8, 16]).states == (8, 16)     # as a checkpoint's JSON has it
