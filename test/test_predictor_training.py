"""Training lowers the loss, checkpoints round-trip, fine-tuning and the CLI verbs work."""

import json

import numpy as np
import pytest
import torch

from obb_fabric_app.cli import main as cli_main
from obb_fabric_predictor.checkpoint import (
    LearnedPredictor,
    load_checkpoint,
    load_learned_predictor,
    save_checkpoint,
)
from obb_fabric_predictor.config import ModelConfig, TrainConfig
from obb_fabric_predictor.evaluate import evaluate
from obb_fabric_predictor.model import build_model
from obb_fabric_predictor.synthetic import synthetic_dataset
from obb_fabric_predictor.train import evaluate_loss, train

TINY = {'transformer': ModelConfig(d_model=32, n_heads=4, d_feedforward=64, dropout=0.0),
        'lstm': ModelConfig(kind='lstm', lstm_hidden=32)}


@pytest.fixture(scope='module')
def data():
    return synthetic_dataset(12, seed=2, val_fraction=0.2, test_fraction=0.2)


@pytest.mark.parametrize('kind', ['transformer', 'lstm'])
def test_short_training_lowers_the_loss(data, kind):
    cfg = TrainConfig(max_epochs=15, learning_rate=3e-3, batch_size=64, num_threads=1)
    model, history = train(data, TINY[kind], cfg, progress=False)
    assert len(history) == 15
    assert history[-1]['train_loss'] < 0.6 * history[0]['train_loss']
    assert min(h['val_loss'] for h in history) < history[0]['val_loss']
    assert not model.training


def test_same_seed_same_model(data):
    cfg = TrainConfig(max_epochs=2, batch_size=64, seed=5, num_threads=1)
    a, _ = train(data, TINY['lstm'], cfg, progress=False)
    b, _ = train(data, TINY['lstm'], cfg, progress=False)
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        torch.testing.assert_close(pa, pb, rtol=0, atol=0)


@pytest.mark.parametrize('kind', ['transformer', 'lstm'])
def test_save_load_equality(data, kind, tmp_path):
    model = build_model(TINY[kind])
    from obb_fabric_predictor.train import fit_normalizer
    fit_normalizer(model, data)
    model.eval()
    seg = data.segments('test')[0]
    args = data.state[seg[:5]], data.pv[seg[:5]], data.pv[seg[5:]][None]
    expected = LearnedPredictor(model).rollout(*args)
    exact = load_learned_predictor(save_checkpoint(tmp_path / 'a.pt', model,
                                                   weights_dtype='float32'))
    np.testing.assert_array_equal(exact.rollout(*args), expected)
    half = load_learned_predictor(save_checkpoint(tmp_path / 'b.pt', model))
    np.testing.assert_allclose(half.rollout(*args), expected, atol=2e-3)
    restored, ckpt = load_checkpoint(tmp_path / 'b.pt')
    torch.testing.assert_close(restored.normalizer.s_mean, model.normalizer.s_mean)
    assert ckpt['state_dict']['normalizer.s_mean'].dtype == torch.float32
    assert ckpt['model_config']['kind'] == kind


def test_incompatible_checkpoints_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match='not found'):
        load_checkpoint(tmp_path / 'none.pt')
    (tmp_path / 'junk.pt').write_bytes(b'not a checkpoint')
    with pytest.raises(ValueError, match='not a readable'):
        load_checkpoint(tmp_path / 'junk.pt')
    model = build_model(TINY['lstm'])
    path = save_checkpoint(tmp_path / 'c.pt', model)
    ckpt = torch.load(path, weights_only=True)
    ckpt['model_config']['lstm_hidden'] = 64  # weights no longer fit the configuration
    torch.save(ckpt, path)
    with pytest.raises(ValueError, match='does not match'):
        load_checkpoint(path)


def test_fine_tuning_keeps_architecture_and_normalisation(data):
    base, _ = train(data, TINY['lstm'], TrainConfig(max_epochs=2, batch_size=64),
                    progress=False)
    other = synthetic_dataset(4, seed=9, val_fraction=0.25, test_fraction=0)
    tuned, _ = train(other, train_config=TrainConfig(max_epochs=3, batch_size=64),
                     init_model=base, progress=False)
    torch.testing.assert_close(tuned.normalizer.s_std, base.normalizer.s_std)
    assert any(not torch.equal(a, b) for a, b in zip(tuned.parameters(), base.parameters(),
                                                     strict=True))


def test_cli_train_evaluate(data, tmp_path, capsys):
    path = data.save(tmp_path / 'data.npz')
    ckpt = tmp_path / 'm.pt'
    assert cli_main(['train', '--model', 'lstm', '--data', str(path), '--out', str(ckpt),
                     '--lstm-hidden', '16', '--epochs', '2', '--seed', '1']) == 0
    capsys.readouterr()
    assert cli_main(['evaluate', '--model', str(ckpt), '--data', str(path), '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report['window']) >= {'ADE_mm', 'FDE_mm', 'AIOU', 'FIOU', 'APCCR', 'FPCCR'}
    assert report['rollout']['sequences'] == len(data.trajectory_ids('test'))
    assert cli_main(['evaluate', '--model', 'rigid', '--data', str(path), '--json']) == 0
    rigid = json.loads(capsys.readouterr().out)
    assert rigid['window']['ADE_mm'] > 0
    assert evaluate(load_learned_predictor(ckpt), data)['window']['ADE_mm'] == pytest.approx(
        report['window']['ADE_mm'])


def test_validation_loss_matches_manual_mse(data):
    model = build_model(TINY['lstm'])
    from obb_fabric_predictor.train import _tensors, fit_normalizer
    fit_normalizer(model, data)
    w = data.windows('val', 5)
    tensors = _tensors(w, 'cpu')
    with torch.no_grad():
        pred = model(*tensors[:3]).numpy()
    manual = np.mean(((pred - w.next_s) / model.normalizer.s_std.numpy()) ** 2)
    assert evaluate_loss(model, tensors, 7) == pytest.approx(manual, rel=1e-4)


def test_rollout_loss_is_the_error_of_the_rollout(data):
    model = build_model(TINY['lstm'])
    from obb_fabric_predictor.train import _tensors, fit_normalizer, window_loss
    fit_normalizer(model, data)
    model.eval()
    w = data.windows('val', 5, horizon=2)
    assert w.next_s.shape[1:] == (10, 7) and w.past_s.shape[1:] == (5, 7)
    with torch.no_grad():
        loss = window_loss(model, _tensors(w, 'cpu')).item()
    predictor = LearnedPredictor(model)
    rolled = np.stack([predictor.rollout(s, pv, nxt[None])[0]
                       for s, pv, nxt in zip(w.past_s, w.past_pv, w.next_pv, strict=True)])
    manual = np.mean(((rolled - w.next_s) / model.normalizer.s_std.numpy()) ** 2)
    assert loss == pytest.approx(manual, rel=1e-4)


@pytest.mark.parametrize('kind', ['transformer', 'lstm'])
def test_the_endpoint_frame_makes_a_prediction_move_with_the_cell(data, kind):
    # In the endpoint frame the same window shifted across the cell gives the same boxes,
    # shifted; in base_link (the paper) it does not.
    from dataclasses import replace

    from obb_fabric_predictor.train import _tensors
    w = data.windows('val', 5)
    past_s, past_pv, next_pv, _ = _tensors(w, 'cpu')
    shift = torch.tensor([0.12, -0.05, 0.07])

    def moved(x):
        return torch.cat([x[..., :3] + shift, x[..., 3:]], -1)

    for frame, invariant in (('endpoint', True), ('base_link', False)):
        torch.manual_seed(0)
        model, _ = train(data, replace(TINY[kind], frame=frame),
                         TrainConfig(max_epochs=2, batch_size=64, num_threads=1),
                         progress=False)
        with torch.no_grad():
            here = model(past_s, past_pv, next_pv)
            there = model(moved(past_s), moved(past_pv), moved(next_pv))
        gap = (there - moved(here)).abs().max().item()
        assert (gap < 1e-5) == invariant, (frame, gap)


@pytest.mark.parametrize('kind', ['transformer', 'lstm'])
def test_bfloat16_products_move_the_boxes_far_less_than_the_model_errs(data, kind):
    # Both output a change (ΔS, or the residual to the carried box) that stays float32 when
    # added; a Transformer outputting S directly would round its centers to millimetres.
    from dataclasses import replace
    model, _ = train(data, replace(TINY[kind], residual=True),
                     TrainConfig(max_epochs=3, batch_size=64, num_threads=1), progress=False)
    seg = data.segments('test')[0]
    args = data.state[seg[:5]], data.pv[seg[:5]], data.pv[seg[5:]][None]
    exact = LearnedPredictor(model).rollout(*args)
    boxes = LearnedPredictor(model, precision='bfloat16').rollout(*args)
    assert boxes.dtype == np.float64
    change = np.abs(boxes - exact)[..., :3].max()
    error = np.abs(exact[0] - data.state[seg[5:]])[..., :3].max()
    assert 0 < change < 0.2 * error, (change, error)
    with pytest.raises(ValueError, match='precision must be one of'):
        LearnedPredictor(model, precision='int4')


def test_warm_up_and_clipping_train_a_pre_ln_transformer(data):
    from dataclasses import replace
    cfg = TrainConfig(max_epochs=15, learning_rate=3e-3, batch_size=64, num_threads=1,
                      warmup_steps=5, grad_clip=1.0)
    model, history = train(data, replace(TINY['transformer'], norm_first=True), cfg,
                           progress=False)
    assert model.transformer.encoder.layers[0].norm_first
    assert history[-1]['train_loss'] < 0.6 * history[0]['train_loss']


def test_learning_rate_warms_up_then_decays_to_zero_on_a_cosine():
    from obb_fabric_predictor.train import lr_factor
    assert [lr_factor(s, 10, 110, 'cosine') for s in (0, 9)] == pytest.approx([0.1, 1.0])
    assert lr_factor(60, 10, 110, 'cosine') == pytest.approx(0.5)
    assert lr_factor(110, 10, 110, 'cosine') == pytest.approx(0.0, abs=1e-12)
    assert lr_factor(500, 10, 110, 'constant') == 1.0
    with pytest.raises(ValueError, match='lr_schedule: one of'):
        TrainConfig(lr_schedule='step')


def test_input_noise_changes_training_but_not_the_validation_loss(data):
    cfg = TrainConfig(max_epochs=2, batch_size=64, seed=5, num_threads=1)
    _, clean_history = train(data, TINY['lstm'], cfg, progress=False)
    noisy, noisy_history = train(data, TINY['lstm'], TrainConfig(**{**cfg.__dict__,
                                                                    'input_noise': 0.5}),
                                 progress=False)
    assert noisy_history[0]['train_loss'] != clean_history[0]['train_loss']
    from obb_fabric_predictor.train import _tensors
    tensors = _tensors(data.windows('val', 5), 'cpu')
    # The kept (best) model's validation loss is measured on clean windows.
    assert min(h['val_loss'] for h in noisy_history) == pytest.approx(
        evaluate_loss(noisy, tensors, 64))


@pytest.mark.parametrize('kind', ['transformer', 'lstm'])
def test_a_short_last_window_predicts_what_a_padded_one_does(data, kind):
    # Causal decoding: the boxes of a window's first steps do not depend on the later steps.
    model, _ = train(data, TINY[kind], TrainConfig(max_epochs=1, batch_size=64, num_threads=1),
                     progress=False)
    seg = data.segments('test')[0]
    future = data.pv[seg[5:16]][None]                  # 11 steps: windows of 5, 5 and 1
    padded = np.concatenate([future, np.repeat(future[:, -1:], 4, axis=1)], axis=1)
    predictor = LearnedPredictor(model)
    short = predictor.rollout(data.state[seg[:5]], data.pv[seg[:5]], future)
    full = predictor.rollout(data.state[seg[:5]], data.pv[seg[:5]], padded)
    np.testing.assert_allclose(short, full[:, :11], atol=1e-6)


def test_corner_loss_measures_the_box_outline_and_trains(data):
    from obb_fabric.obb import obb_corners_xz
    from obb_fabric_predictor.train import box_outline
    rng = np.random.default_rng(4)
    boxes = np.abs(rng.normal(size=(6, 7)))
    outline = box_outline(torch.as_tensor(boxes)).numpy()
    np.testing.assert_allclose(outline[:, :8].reshape(6, 4, 2), obb_corners_xz(boxes))
    np.testing.assert_allclose(outline[:, 8:], boxes[:, [1]] + np.outer(boxes[:, 4], [-.5, .5]))
    cfg = TrainConfig(max_epochs=15, learning_rate=3e-3, batch_size=64, num_threads=1,
                      loss='corners')
    _, history = train(data, TINY['transformer'], cfg, progress=False)
    assert history[-1]['train_loss'] < 0.6 * history[0]['train_loss']
    with pytest.raises(ValueError, match='loss: one of'):
        TrainConfig(loss='l1')


@pytest.mark.parametrize('unit', ['state', 'delta'])
def test_residual_output_is_a_change_in_its_unit_to_the_carried_box(data, unit):
    from dataclasses import replace

    from obb_fabric_predictor.train import fit_normalizer
    model = build_model(replace(TINY['transformer'], residual=True, residual_unit=unit)).eval()
    fit_normalizer(model, data)
    torch.nn.init.zeros_(model.head.weight)
    with torch.no_grad():
        model.head.bias.copy_(torch.arange(7.0))
    past_s, past_pv, next_pv = torch.zeros(1, 5, 7), torch.zeros(1, 5, 6), torch.zeros(1, 5, 6)
    past_s[0, -1] = torch.tensor([0.1, 0.4, -1.2, 0.39, 0.28, 0.015, 1.5])
    next_pv[0, :, 0] = torch.linspace(-0.01, -0.05, 5)
    with torch.no_grad():
        boxes = model(past_s, past_pv, next_pv)
    carried = past_s[0, -1].repeat(5, 1)
    carried[:, 0] += next_pv[0, :, 0]
    std = model.normalizer.ds_std if unit == 'delta' else model.normalizer.s_std
    torch.testing.assert_close(boxes[0], carried + torch.arange(7.0) * std)
    with pytest.raises(ValueError, match='residual_unit: one of'):
        ModelConfig(residual_unit='metre')
