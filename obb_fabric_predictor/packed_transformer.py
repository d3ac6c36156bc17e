"""CPU inference of a trained nn.Transformer with its weight matrices packed once for oneDNN.

Why: at the planner's batch (25 candidates x 5 tokens), F.linear re-lays a weight matrix out
for the CPU's matrix units on every call; in bfloat16 on AMX that costs as much as the product.
Packing each matrix once, at load, makes the products about twice as fast (docs/results.md).

`PackedTransformer` stands in for the `transformer` of an OBBTransformer in eval mode: its
`encoder(src)` and `decoder(tgt, memory, tgt_mask)` compute what nn.Transformer's do with dropout
off -- the same pre-LN or post-LN layer order, the final encoder and decoder norms, the ReLU
feed-forward, scaled dot-product attention. Matrix products run in `dtype` (float32 or bfloat16);
layer norms, attention weights and the residual stream stay float32. A memory expanded from
batch 1 (one observation shared by every candidate) is projected once, not once per candidate.
Without oneDNN (or off the CPU) the same layers use F.linear.
"""

import torch
import torch.nn.functional as F
from torch import nn


def _packing_available() -> bool:
    """Return True when torch has the oneDNN packed linear operators (x86 CPU builds)."""
    return (torch.backends.mkldnn.is_available()
            and hasattr(torch.ops.mkldnn, '_reorder_linear_weight')
            and hasattr(torch.ops.mkldnn, '_linear_pointwise'))


#: Rows per product the packing is laid out for [tokens]: the planner's 25 candidates x L = 5.
PACKING_ROWS = 125


class _Linear:
    """y = x W^T + b, with W packed for oneDNN in `dtype`; optional fused ReLU.

    y is float32, or in `dtype` with keep_dtype (for a product that feeds another product).
    """

    def __init__(self, weight, bias, dtype, packed: bool):
        self.dtype, self.packed = dtype, packed
        weight = weight.detach().to(dtype).contiguous()
        self.bias = bias.detach().to(dtype)
        self.weight = (torch.ops.mkldnn._reorder_linear_weight(weight, PACKING_ROWS)
                       if packed else weight)

    def __call__(self, x, relu: bool = False, keep_dtype: bool = False):
        x = x.to(self.dtype)
        if self.packed:
            y = torch.ops.mkldnn._linear_pointwise(x, self.weight, self.bias,
                                                   'relu' if relu else 'none', [], '')
        else:
            y = F.linear(x, self.weight, self.bias)
            y = F.relu(y) if relu else y
        return y if keep_dtype else y.float()


class _Attention:
    """Multi-head attention of one nn.MultiheadAttention (batch first, no bias_k/v).

    cross: attention over another sequence (the decoder's over the memory), whose query and
    key-value projections are then separate products.
    """

    def __init__(self, mha: nn.MultiheadAttention, dtype, packed: bool, cross: bool = False):
        if not mha._qkv_same_embed_dim or mha.bias_k is not None or not mha.batch_first:
            raise ValueError('packed attention needs batch-first, packed-projection attention')
        dim = mha.embed_dim
        w, b = mha.in_proj_weight, mha.in_proj_bias
        self.heads = mha.num_heads
        if cross:
            self.q = _Linear(w[:dim], b[:dim], dtype, packed)
            self.kv = _Linear(w[dim:], b[dim:], dtype, packed)
        else:
            self.qkv = _Linear(w, b, dtype, packed)
        self.out = _Linear(mha.out_proj.weight, mha.out_proj.bias, dtype, packed)

    def _split(self, x):
        """(B, T, E) -> (B, heads, T, E / heads)."""
        batch, length, dim = x.shape
        return x.view(batch, length, self.heads, dim // self.heads).transpose(1, 2)

    def _attend(self, q, k, v, mask):
        q, k, v = self._split(q), self._split(k), self._split(v)
        scores = q @ k.transpose(-1, -2) * q.shape[-1] ** -0.5
        if mask is not None:
            scores = scores + mask
        out = scores.softmax(-1) @ v        # k, v of batch 1 broadcast over the candidates
        batch, _, length, _ = out.shape
        return self.out(out.transpose(1, 2).reshape(batch, length, -1))

    def self_attention(self, x, mask=None):
        """Attention of x (B, T, E) over itself; mask (T, T) additive float, or None."""
        q, k, v = self.qkv(x).chunk(3, -1)
        return self._attend(q, k, v, mask)

    def cross_attention(self, x, memory):
        """Attention of x (B, T, E) over memory (B or 1, S, E)."""
        k, v = self.kv(memory).chunk(2, -1)
        return self._attend(self.q(x), k, v, None)


def _norm(layer_norm: nn.LayerNorm):
    """Return a float32 function applying this layer norm."""
    weight, bias, eps = layer_norm.weight.detach(), layer_norm.bias.detach(), layer_norm.eps
    return lambda x: F.layer_norm(x, weight.shape, weight, bias, eps)


class _FeedForward:
    def __init__(self, layer, dtype, packed):
        if layer.activation is not F.relu:
            raise ValueError('packed feed-forward needs the ReLU activation')
        self.up = _Linear(layer.linear1.weight, layer.linear1.bias, dtype, packed)
        self.down = _Linear(layer.linear2.weight, layer.linear2.bias, dtype, packed)

    def __call__(self, x):
        return self.down(self.up(x, relu=True, keep_dtype=True))


class PackedTransformer(nn.Module):
    """The encoder and decoder of a trained nn.Transformer for inference (module docstring)."""

    def __init__(self, transformer: nn.Transformer, dtype=torch.float32, packed=None):
        super().__init__()
        packed = _packing_available() if packed is None else packed
        self.norm_first = transformer.encoder.layers[0].norm_first
        self.encoder_layers = [
            (_Attention(layer.self_attn, dtype, packed), _FeedForward(layer, dtype, packed),
             _norm(layer.norm1), _norm(layer.norm2)) for layer in transformer.encoder.layers]
        self.decoder_layers = [
            (_Attention(layer.self_attn, dtype, packed),
             _Attention(layer.multihead_attn, dtype, packed, cross=True),
             _FeedForward(layer, dtype, packed), _norm(layer.norm1), _norm(layer.norm2),
             _norm(layer.norm3)) for layer in transformer.decoder.layers]
        self.encoder_norm = _norm(transformer.encoder.norm)
        self.decoder_norm = _norm(transformer.decoder.norm)

    def _sublayer(self, x, norm, block):
        """Residual sub-layer in the trained order: x + f(norm(x)) or norm(x + f(x))."""
        return x + block(norm(x)) if self.norm_first else norm(x + block(x))

    def encoder(self, src):
        """Return the memory (B, S, E) of the encoder tokens src (B, S, E)."""
        x = src.float()
        for attention, feed_forward, norm1, norm2 in self.encoder_layers:
            x = self._sublayer(x, norm1, attention.self_attention)
            x = self._sublayer(x, norm2, feed_forward)
        return self.encoder_norm(x)

    def decoder(self, tgt, memory, tgt_mask=None, tgt_is_causal=False):
        """Return the decoder output (B, T, E) for tokens tgt (B, T, E) over memory.

        tgt_mask (T, T): additive float mask; tgt_is_causal: accepted for nn.TransformerDecoder's
        signature (the mask alone sets the order).
        """
        if memory.stride(0) == 0:  # expanded from one shared observation: project it once
            memory = memory[:1]
        x = tgt.float()
        for attention, cross, feed_forward, norm1, norm2, norm3 in self.decoder_layers:
            x = self._sublayer(x, norm1, lambda y, a=attention: a.self_attention(y, tgt_mask))
            x = self._sublayer(x, norm2, lambda y, c=cross: c.cross_attention(y, memory))
            x = self._sublayer(x, norm3, feed_forward)
        return self.decoder_norm(x)
