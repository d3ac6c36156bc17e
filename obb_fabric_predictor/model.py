"""OBB-Transformer and OBB-LSTM (paper III-B, Figs 4-5), in one file.

Both map one window to the next:

    forward(past_s (B, L, 7), past_pv (B, L, 6), next_pv (B, L, 6)) -> next_s (B, L, 7)

(past_s and past_pv may have batch 1: one observation shared by all B candidates)

in SI units, base_link: the last L observed (or predicted) boxes S and endpoint states
(p, v), and the endpoint states of the next L camera frames along the candidate trajectory, give
the boxes of those next L frames. Inputs are standardised inside the model by the dataset's mean
and standard deviation, kept as buffers so a checkpoint carries its own normalisation.

How the future endpoint motion enters (the paper is silent; ModelConfig.conditioning):
- 'future' (default): decoder token k = (p_{t+k}, v_{t+k}) concatenated with a box state -- for
  the Transformer the last observed box S_t (all L outputs in one pass, no autoregression), for
  the LSTM its own previous prediction S_{t+k-1} (it steps anyway).
- 'none' (ablation): the decoder sees no future motion -- the Transformer's decoder tokens are
  the observed tokens (p, v, S)_{t-L+1..t}, the LSTM's decoder input is its previous box only.

The paper removes embedding and positional encoding "because the inputs and outputs are aligned
and sequential"; a linear projection of the 13 input features to d_model is still needed (it is
not an embedding table). Order within the decoder comes from its causal mask.
"""

import warnings

import torch
from torch import nn

from obb_fabric.obb import PV_DIM, STATE_DIM
from obb_fabric_predictor.config import ModelConfig

TOKEN_DIM = STATE_DIM + PV_DIM


#: Floor of the standard deviation of each box feature [m or rad]. The loss is the MSE of the
#: standardised boxes, so without a floor a feature that barely varies (the width l_y, the
#: noisy thickness l_z: std < 1 mm) would weigh as much as the center and theta, and its
#: unpredictable sensor noise would dominate the loss. Errors well below 10 mm / 0.01 rad in
#: such features then count for little, as they should.
STATE_STD_FLOOR = 0.01


class Normalizer(nn.Module):
    """Per-feature standardisation of S, (p, v) and the per-step change of S (buffers)."""

    def __init__(self):
        super().__init__()
        for name, dim in (('s', STATE_DIM), ('pv', PV_DIM), ('ds', STATE_DIM)):
            self.register_buffer(f'{name}_mean', torch.zeros(dim))
            self.register_buffer(f'{name}_std', torch.ones(dim))

    def fit(self, states, pvs, deltas) -> None:
        """Set the statistics from training arrays (..., 7), (..., 6), (..., 7) [SI]."""
        for name, x in (('s', states), ('pv', pvs), ('ds', deltas)):
            x = torch.as_tensor(x, dtype=torch.float32).reshape(-1, x.shape[-1])
            getattr(self, f'{name}_mean').copy_(x.mean(0))
            # A feature that never varies (e.g. y at 2D) must not blow up.
            floor = STATE_STD_FLOOR if name == 's' else 1e-4
            getattr(self, f'{name}_std').copy_(x.std(0).clamp_min(floor))

    def norm(self, name: str, x):
        """Standardise x with the statistics of `name` ('s', 'pv' or 'ds')."""
        return (x - getattr(self, f'{name}_mean')) / getattr(self, f'{name}_std')

    def denorm(self, name: str, x):
        """Undo `norm`."""
        return x * getattr(self, f'{name}_std') + getattr(self, f'{name}_mean')


def endpoint_frame(past_s, past_pv, next_pv):
    """Shift every position to the last observed endpoint position (ModelConfig.frame).

    Returns (past_s, past_pv, next_pv, origin (B, 1, 3)) [m]; add origin to predicted centers.
    """
    origin = past_pv[:, -1:, :3]
    shift = [torch.cat([x[..., :3] - origin, x[..., 3:]], -1) for x in (past_s, past_pv, next_pv)]
    return (*shift, origin)


def with_center_offset(s, origin):
    """Return boxes s (B, T, 7) with `origin` (B, 1, 3) added to their centers [m]."""
    return torch.cat([s[..., :3] + origin, s[..., 3:]], -1)


class WindowModel(nn.Module):
    """What both models share: the window interface in base_link or the endpoint frame.

    Subclasses implement `_predict` in the model's own frame (ModelConfig.frame).
    """

    def forward(self, past_s, past_pv, next_pv):
        """Predict the next L boxes (B, L, 7) [SI]; see the module docstring."""
        if self.cfg.frame == 'endpoint':
            past_s, past_pv, next_pv, origin = endpoint_frame(past_s, past_pv, next_pv)
            return with_center_offset(self._predict(past_s, past_pv, next_pv), origin)
        return self._predict(past_s, past_pv, next_pv)


class OBBTransformer(WindowModel):
    """Encoder-decoder Transformer over aligned (p, v, S) tokens (paper Fig. 5)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.normalizer = Normalizer()
        self.encoder_in = nn.Linear(TOKEN_DIM, cfg.d_model)
        self.decoder_in = nn.Linear(TOKEN_DIM, cfg.d_model)
        with warnings.catch_warnings():
            # nn.Transformer asks for nested tensors, which pre-LN layers cannot use; harmless.
            warnings.filterwarnings('ignore', message='enable_nested_tensor is True')
            self.transformer = nn.Transformer(
                d_model=cfg.d_model, nhead=cfg.n_heads, num_encoder_layers=cfg.n_encoder_layers,
                num_decoder_layers=cfg.n_decoder_layers, dim_feedforward=cfg.d_feedforward,
                dropout=cfg.dropout, batch_first=True, norm_first=cfg.norm_first)
        self.head = nn.Linear(cfg.d_model, STATE_DIM)
        mask = nn.Transformer.generate_square_subsequent_mask(cfg.window)
        self.register_buffer('causal_mask', mask, persistent=False)

    def _predict(self, past_s, past_pv, next_pv):
        n = self.normalizer
        s, pv = n.norm('s', past_s), n.norm('pv', past_pv)
        past = torch.cat([pv, s], -1)
        batch, length = next_pv.shape[:2]
        if self.cfg.conditioning == 'future':
            last = s[:, -1:].expand(batch, length, -1)
            target = torch.cat([n.norm('pv', next_pv), last], -1)
        else:
            target = past.expand(batch, -1, -1)
        # A past of batch 1 (shared by every candidate) is encoded once.
        memory = self.transformer.encoder(self.encoder_in(past)).expand(batch, -1, -1)
        out = self.transformer.decoder(self.decoder_in(target), memory,
                                       tgt_mask=self.causal_mask[:length, :length],
                                       tgt_is_causal=True)
        out = self.head(out).float()  # float32 also under bfloat16 autocast
        if self.cfg.residual:  # a change from the last box carried rigidly by the endpoint
            carried = past_s[:, -1:].expand(batch, length, -1).clone()
            carried[..., :3] += next_pv[..., :3] - past_pv[:, -1:, :3]
            unit = n.ds_std if self.cfg.residual_unit == 'delta' else n.s_std
            return carried + out * unit
        return n.denorm('s', out)


class OBBLSTM(WindowModel):
    """LSTM over the observed tokens, then stepping the future predicting ΔS (paper Fig. 4).

    One LSTM cell runs over the L observed tokens (p, v, S)_{t-L+1..t} and then on over the L
    future steps: the input of step k is (p, v)_{t+k} (zeros under conditioning 'none') with the
    box S_{t+k-1} (S_t observed, then its own predictions); a linear layer turns the hidden
    state into ΔS_{t+k-1}, and S_{t+k} = S_{t+k-1} + ΔS_{t+k-1}.
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.normalizer = Normalizer()
        self.cell = nn.LSTMCell(TOKEN_DIM, cfg.lstm_hidden)
        self.head = nn.Linear(cfg.lstm_hidden, STATE_DIM)

    def _predict(self, past_s, past_pv, next_pv):
        n = self.normalizer
        s, pv = n.norm('s', past_s), n.norm('pv', past_pv)
        state = None
        for k in range(s.shape[1]):
            state = self.cell(torch.cat([pv[:, k], s[:, k]], -1), state)
        # A past of batch 1 (shared by every candidate) is run once.
        batch = len(next_pv)
        state = tuple(h.expand(batch, -1) for h in state)
        future_pv = n.norm('pv', next_pv)
        if self.cfg.conditioning == 'none':
            future_pv = torch.zeros_like(future_pv)
        box = past_s[:, -1].expand(batch, -1)
        out = []
        for k in range(next_pv.shape[1]):
            state = self.cell(torch.cat([future_pv[:, k], n.norm('s', box)], -1), state)
            box = box + n.denorm('ds', self.head(state[0]).float())  # float32 under autocast
            out.append(box)
        return torch.stack(out, 1)


def bfloat16_matrices(model: nn.Module) -> nn.Module:
    """Store the weight matrices of linear and attention layers as bfloat16 (in place).

    For inference under bfloat16 autocast: the products then use these weights without a copy
    per call. Layer norms, the normaliser and the causal mask stay float32 (casting them too
    moved the boxes by centimetres).
    """
    for module in model.modules():
        if isinstance(module, nn.Linear):
            module.to(torch.bfloat16)
        elif isinstance(module, nn.MultiheadAttention) and module.in_proj_weight is not None:
            module.in_proj_weight.data = module.in_proj_weight.data.to(torch.bfloat16)
            module.in_proj_bias.data = module.in_proj_bias.data.to(torch.bfloat16)
    return model


def build_model(cfg: ModelConfig) -> nn.Module:
    """Return an untrained OBBTransformer or OBBLSTM for `cfg`."""
    return OBBTransformer(cfg) if cfg.kind == 'transformer' else OBBLSTM(cfg)


def parameter_count(model: nn.Module) -> int:
    """Return the number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
