"""The packed CPU inference layers compute what nn.Transformer computes; rollouts agree."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from obb_fabric_predictor.checkpoint import LearnedPredictor
from obb_fabric_predictor.config import ModelConfig
from obb_fabric_predictor.model import build_model
from obb_fabric_predictor.packed_transformer import PackedTransformer, _packing_available
from obb_fabric_predictor.rollout import WindowedPredictor

TINY = ModelConfig(d_model=32, n_heads=4, d_feedforward=64, dropout=0.1)
PACKINGS = [False, True] if _packing_available() else [False]


def _trained_looking(cfg):
    """Return an untrained model with weights scaled up so that every sub-layer matters."""
    torch.manual_seed(3)
    model = build_model(cfg)
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(1.5)
    return model.eval()


@pytest.mark.parametrize('packed', PACKINGS)
@pytest.mark.parametrize('norm_first', [False, True])
def test_packed_layers_equal_nn_transformer(packed, norm_first):
    model = _trained_looking(replace(TINY, norm_first=norm_first))
    src, tgt = torch.randn(6, 5, 32), torch.randn(6, 4, 32)
    mask = model.causal_mask[:4, :4]
    with torch.no_grad():
        want = model.transformer(src, tgt, tgt_mask=mask, tgt_is_causal=True)
        fast = PackedTransformer(model.transformer, packed=packed)
        got = fast.decoder(tgt, fast.encoder(src), tgt_mask=mask)
    torch.testing.assert_close(got, want, atol=2e-5, rtol=1e-4)


@pytest.mark.parametrize('packed', PACKINGS)
def test_a_shared_memory_is_projected_once_with_the_same_result(packed):
    model = _trained_looking(TINY)
    fast = PackedTransformer(model.transformer, packed=packed)
    src, tgt = torch.randn(1, 5, 32), torch.randn(7, 5, 32)
    with torch.no_grad():
        memory = fast.encoder(src)
        shared = fast.decoder(tgt, memory.expand(7, -1, -1))
        copied = fast.decoder(tgt, memory.repeat(7, 1, 1))
    torch.testing.assert_close(shared, copied)


def test_only_the_relu_feed_forward_is_packed():
    model = build_model(TINY)
    model.transformer.decoder.layers[0].activation = torch.nn.functional.gelu
    with pytest.raises(ValueError, match='ReLU'):
        PackedTransformer(model.transformer)


@pytest.mark.parametrize('residual', [False, True])
def test_learned_predictor_rollouts_match_the_unpacked_model(residual):
    model = _trained_looking(replace(TINY, residual=residual))
    rng = np.random.default_rng(0)
    observed_s = rng.normal(size=(5, 7)) * 0.1
    observed_pv = rng.normal(size=(5, 6)) * 0.1
    future = rng.normal(size=(3, 12, 6)) * 0.1

    def reference(past_s, past_pv, next_pv):  # nn.Transformer, every candidate's past its own
        batch = len(next_pv)
        tensors = [torch.as_tensor(np.broadcast_to(a, (batch,) + a.shape[1:]).copy(),
                                   dtype=torch.float32) for a in (past_s, past_pv, next_pv)]
        with torch.no_grad():
            return model(*tensors).double().numpy()

    want = WindowedPredictor(reference).rollout(observed_s, observed_pv, future)
    got = LearnedPredictor(model).rollout(observed_s, observed_pv, future)
    assert isinstance(LearnedPredictor(model).model.transformer, PackedTransformer)
    np.testing.assert_allclose(got, want, atol=1e-4)
    bf16 = LearnedPredictor(model, precision='bfloat16').rollout(observed_s, observed_pv, future)
    assert 0 < np.abs(bf16 - want).max() < 0.05 * np.abs(want).max()


@pytest.mark.parametrize('kind', ['transformer', 'lstm'])
def test_a_batched_rollout_equals_one_candidate_at_a_time(kind):
    cfg = TINY if kind == 'transformer' else ModelConfig(kind='lstm', lstm_hidden=16)
    model = _trained_looking(cfg)
    rng = np.random.default_rng(1)
    observed_s, observed_pv = rng.normal(size=(5, 7)) * 0.1, rng.normal(size=(5, 6)) * 0.1
    future = rng.normal(size=(4, 11, 6)) * 0.1
    predictor = LearnedPredictor(model)
    batched = predictor.rollout(observed_s, observed_pv, future)
    single = np.concatenate([predictor.rollout(observed_s, observed_pv, f[None]) for f in future])
    np.testing.assert_allclose(batched, single, atol=1e-5)
