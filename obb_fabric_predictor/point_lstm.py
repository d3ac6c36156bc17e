"""PointLSTM: the fabric's point cloud predicted frame by frame (paper Fig. 8d, Fan and Yang [37]).

The paper's fourth model predicts the fabric's point clouds, not boxes; its OBBs come from the
predicted clouds by the same eqs 1-6 (here perception's own `obb_from_points`), so it is scored
by the six metrics and enters the planner like any predictor.

Model (after Fan and Yang's PointLSTM, scaled to this CPU; docs/predictor.md lists what was
scaled down): every frame is N points (`PointLSTMConfig.points`, subsampled from the fabric
points perception extracted). A PointLSTM cell keeps a hidden and a cell state per point; at
frame t each point p_i gathers its k nearest points p_j of frame t-1 and computes

    gates_i = max_j W [x_i, h_j, (p_j - p_i)]       (input, forget, output, candidate)
    c'_i    = max_j U [c_j, (p_j - p_i)]            (the neighbours' cell states, moved)
    c_i = f * c'_i + i * g,   h_i = o * tanh(c_i)

(max over the k neighbours: the cloud has no point correspondence between frames). Two cells
are stacked on the same points. Point features x_i: the point relative to the endpoint and the
endpoint's velocity. The observed frames warm the states up; each next frame is then predicted
as p_i + (e_{t+1} - e_t) + a learned displacement (a head on the top hidden state and the next
endpoint motion): the cloud is carried with the endpoint and the network predicts how it
deviates. Predicted clouds feed the next step (trained on its own predictions over
`horizon_windows` x L frames, Chamfer loss against the observed clouds).

Positions [m, base_link] are divided by POSITION_SCALE inside the network, displacements by
STEP_SCALE.
"""

import json
import pathlib
import time
from dataclasses import asdict

import numpy as np
import torch
from torch import nn

from obb_fabric.obb import obb_axes
from obb_fabric_predictor.baselines import cloud_boxes
from obb_fabric_predictor.config import PointLSTMConfig
from obb_fabric_predictor.rollout import check_rollout_inputs

CHECKPOINT_FORMAT = 'obb_fabric_point_lstm/1'
#: Scale of positions relative to the endpoint and of per-frame displacements [m].
POSITION_SCALE = 0.1
STEP_SCALE = 0.01


class PointLSTMCell(nn.Module):
    """One PointLSTM cell (module docstring): per-point states, k-NN in the previous frame."""

    def __init__(self, in_dim: int, state_dim: int, neighbours: int):
        super().__init__()
        self.state_dim, self.neighbours = state_dim, neighbours
        self.gates = nn.Linear(in_dim + state_dim + 3, 4 * state_dim)
        self.carry = nn.Linear(state_dim + 3, state_dim)

    def forward(self, points, features, previous_points, h, c):
        """points, previous_points (B, N, 3) scaled; features (B, N, F); h, c (B, N, D)."""
        k = min(self.neighbours, previous_points.shape[1])
        idx = torch.cdist(points, previous_points).topk(k, dim=-1, largest=False).indices
        batch = torch.arange(points.shape[0], device=points.device)[:, None, None]
        offset = previous_points[batch, idx] - points[:, :, None]             # (B, N, k, 3)
        x = features[:, :, None].expand(-1, -1, k, -1)
        gates = self.gates(torch.cat([x, h[batch, idx], offset], -1)).amax(dim=2)
        carried = self.carry(torch.cat([c[batch, idx], offset], -1)).amax(dim=2)
        i, f, o, g = gates.chunk(4, dim=-1)
        c = torch.sigmoid(f) * carried + torch.sigmoid(i) * torch.tanh(g)
        return torch.sigmoid(o) * torch.tanh(c), c


class PointLSTM(nn.Module):
    """Stacked PointLSTM cells and a displacement head (module docstring)."""

    def __init__(self, cfg: PointLSTMConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or PointLSTMConfig()
        dims = (6,) + tuple(cfg.states)
        self.cells = nn.ModuleList(PointLSTMCell(a, b, cfg.neighbours)
                                   for a, b in zip(dims[:-1], dims[1:], strict=True))
        self.head = nn.Sequential(nn.Linear(cfg.states[-1] + 6, 64), nn.ReLU(),
                                  nn.Linear(64, 3))

    def _features(self, points, pv):
        return torch.cat([(points - pv[:, None, :3]) / POSITION_SCALE,
                          pv[:, None, 3:].expand(-1, points.shape[1], -1)], -1)

    def _advance(self, points, pv, state):
        """Feed one frame (B, N, 3) [m] with its endpoint (B, 6); returns the new state."""
        previous, layers = state
        scaled, prev_scaled = points / POSITION_SCALE, previous / POSITION_SCALE
        x, out = self._features(points, pv), []
        for cell, (h, c) in zip(self.cells, layers, strict=True):
            h, c = cell(scaled, x, prev_scaled, h, c)
            out.append((h, c))
            x = h
        return points, out

    def forward(self, observed_points, observed_pv, future_pv):
        """Predict clouds (B, T, N, 3) [m] from observed clouds (B, L, N, 3) and endpoints.

        observed_pv (B, L, 6), future_pv (B, T, 6); a batch of 1 in the observed tensors is
        broadcast to the future's batch (every candidate starts from the same observation).
        """
        n_obs, n_points = observed_points.shape[1], observed_points.shape[2]
        zeros = [observed_points.new_zeros(observed_points.shape[0], n_points, d)
                 for d in self.cfg.states]
        state = (observed_points[:, 0], [(z, z) for z in zeros])
        for t in range(n_obs):
            state = self._advance(observed_points[:, t], observed_pv[:, t], state)
        batch = future_pv.shape[0]
        if observed_points.shape[0] != batch:
            points, layers = state
            state = (points.expand(batch, -1, -1),
                     [(h.expand(batch, -1, -1), c.expand(batch, -1, -1)) for h, c in layers])
        pv = observed_pv[:, -1].expand(batch, -1)
        out = []
        for t in range(future_pv.shape[1]):
            points, layers = state
            nxt = future_pv[:, t]
            move = nxt[:, :3] - pv[:, :3]
            head_in = torch.cat([layers[-1][0], nxt[:, None, 3:].expand(-1, n_points, -1),
                                 (move / STEP_SCALE)[:, None].expand(-1, n_points, -1)], -1)
            points = points + move[:, None] + STEP_SCALE * self.head(head_in)
            out.append(points)
            state = self._advance(points, nxt, (state[0], layers))
            pv = nxt
        return torch.stack(out, dim=1)


def chamfer(predicted, target, valid):
    """Symmetric Chamfer distance [m^2] of clouds (..., N, 3) to targets (..., K, 3), masked.

    valid (..., K) bool marks the target points that exist; a mean over the leading shape.
    """
    d = torch.cdist(predicted, torch.where(valid[..., None], target, 0.0)) ** 2
    d = torch.where(valid[..., None, :], d, torch.inf)
    to_target = d.amin(dim=-1).mean(dim=-1)
    from_target = torch.where(valid, d.amin(dim=-2), 0.0).sum(-1) / valid.sum(-1).clamp(min=1)
    return (to_target + from_target).mean()


def subsample(points, count: int, rng=None) -> np.ndarray:
    """Pick `count` of each frame's valid points (..., K, 3) (NaN rows = none) -> (..., count, 3).

    Evenly spread without `rng`, drawn with it (with repetition when a frame has fewer). A
    frame without a valid point raises ValueError.
    """
    points = np.asarray(points, dtype=np.float64)
    flat = points.reshape(-1, *points.shape[-2:])
    valid = np.all(np.isfinite(flat), axis=-1)
    n_valid = valid.sum(axis=1)
    if np.any(n_valid == 0):
        raise ValueError('a frame has no fabric point')
    if rng is None:
        rank = ((np.arange(count) + 0.5) / count * n_valid[:, None]).astype(int)
    else:
        rank = (rng.random((len(flat), count)) * n_valid[:, None]).astype(int)
    order = np.argsort(~valid, axis=1, kind='stable')           # valid points first
    pick = np.take_along_axis(order, rank, axis=1)
    return np.take_along_axis(flat, pick[..., None], axis=1).reshape(
        points.shape[:-2] + (count, 3))


def sequence_rows(dataset, split: str, span: int) -> np.ndarray:
    """Row indices (M, span) of every run of `span` consecutive frames of `split`."""
    rows = [seg[i:i + span] for seg in dataset.segments(split) for i in range(len(seg) - span + 1)]
    return np.array(rows, dtype=np.int64).reshape(-1, span)


def points_on_boxes(states, count: int) -> np.ndarray:
    """Return a stand-in cloud (..., count, 3) on each box's mid-plane (its l_x by l_y face) [m].

    For callers with boxes but no points (the planner): a grid spread over the rectangle the
    fabric spans at rest.
    """
    states = np.asarray(states, dtype=np.float64)
    side = int(np.ceil(np.sqrt(count)))
    u = (np.arange(side) + 0.5) / side - 0.5
    grid = np.stack(np.meshgrid(u, u, indexing='ij'), -1).reshape(-1, 2)[:count]
    axes = obb_axes(states[..., 6])                                            # (..., 3, 3)
    local = grid[:, 0, None] * states[..., None, 3:4] * axes[..., None, 0, :] \
        + grid[:, 1, None] * states[..., None, 4:5] * axes[..., None, 1, :]
    return states[..., None, :3] + local


def train_point_lstm(dataset, cfg: PointLSTMConfig | None = None, max_minutes: float = 0,
                     threads: int = 1, progress=print):
    """Train on `dataset`'s train split, keep the epoch of lowest validation rollout loss.

    Samples: L observed + horizon_windows x L predicted frames; each epoch redraws the
    subsampled points (seeded); cfg None: the defaults. Returns (model in eval mode, history).
    """
    cfg = cfg or PointLSTMConfig()
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(threads)
    rng = np.random.default_rng(cfg.seed)
    span = cfg.window * (1 + cfg.horizon_windows)
    rows = {s: sequence_rows(dataset, s, span) for s in ('train', 'val')}
    if not len(rows['train']):
        raise ValueError(f'no {span}-frame sequence in the train split')
    model = PointLSTM(cfg)
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    all_points = torch.as_tensor(dataset.points, dtype=torch.float32)
    pv = torch.as_tensor(dataset.pv, dtype=torch.float32)

    def loss_of(batch_rows, draw):
        obs, fut = batch_rows[:, :cfg.window], batch_rows[:, cfg.window:]
        clouds = torch.as_tensor(subsample(dataset.points[obs], cfg.points, draw),
                                 dtype=torch.float32)
        predicted = model(clouds, pv[obs], pv[fut])
        target = all_points[fut]
        valid = torch.isfinite(target).all(-1)
        return chamfer(predicted, torch.nan_to_num(target), valid) * 1e4   # cm^2

    best, history, start = (np.inf, None), [], time.monotonic()
    val_rows = rows['val'] if len(rows['val']) else rows['train']
    for epoch in range(cfg.epochs):
        model.train()
        order = rng.permutation(len(rows['train']))
        losses = []
        for k in range(0, len(order), cfg.batch_size):
            loss = loss_of(rows['train'][order[k:k + cfg.batch_size]], rng)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(loss.item())
        model.eval()
        with torch.no_grad():
            val = float(np.mean([float(loss_of(val_rows[k:k + 256], None))
                                 for k in range(0, len(val_rows), 256)]))
        seconds = time.monotonic() - start
        history.append({'epoch': epoch, 'train_loss': float(np.mean(losses)), 'val_loss': val,
                        'seconds': seconds})
        if val < best[0]:
            best = (val, {k: v.clone() for k, v in model.state_dict().items()})
        if progress:
            progress(f'epoch {epoch}: train {np.mean(losses):.3f} cm^2, val {val:.3f} cm^2, '
                     f'{seconds:.0f} s')
        if max_minutes and seconds > 60 * max_minutes:
            break
    model.load_state_dict(best[1])
    return model.eval(), history


class PointLSTMPredictor:
    """A trained PointLSTM as a Predictor: clouds rolled out, then boxes by eqs 1-6.

    `rollout(..., observed_points=(L, K, 3))` takes the observed fabric points (NaN-padded);
    without them (the planner has boxes only) a stand-in cloud on each observed box's
    mid-plane is used (points_on_boxes). The predicted boxes are perception's obb_from_points of
    each predicted cloud, unshifted.
    """

    uses_points = True

    def __init__(self, model: PointLSTM, device: str = 'cpu'):
        self.model = model.to(device).eval()
        self.device = device
        self.window = model.cfg.window

    @torch.inference_mode()
    def predict_points(self, observed_s, observed_pv, future_pv, observed_points=None):
        """Predicted clouds (B, T, N, 3) [m] along the candidates (numpy)."""
        observed_s, observed_pv, future_pv = check_rollout_inputs(
            observed_s, observed_pv, future_pv, self.window)
        n = self.model.cfg.points
        if observed_points is None:
            clouds = points_on_boxes(observed_s, n)
        else:
            clouds = subsample(np.asarray(observed_points)[-self.window:], n)
        tensor = lambda a: torch.as_tensor(np.asarray(a, np.float32), device=self.device)  # noqa: E731
        return self.model(tensor(clouds)[None], tensor(observed_pv)[None],
                          tensor(future_pv)).double().cpu().numpy()

    def rollout(self, observed_s, observed_pv, future_pv, stop=None,
                observed_points=None) -> np.ndarray:
        """Predict (B, T, 7) OBBs; see obb_fabric_predictor.rollout (stop: not used)."""
        return cloud_boxes(self.predict_points(observed_s, observed_pv, future_pv,
                                               observed_points))

    @torch.inference_mode()
    def windows(self, past_pv, next_pv, past_points, batch: int = 256) -> np.ndarray:
        """Boxes (M, H, 7) of M windows, each from its own observed clouds (M, L, K, 3)."""
        clouds = subsample(past_points, self.model.cfg.points)
        tensor = lambda a: torch.as_tensor(np.asarray(a, np.float32), device=self.device)  # noqa: E731
        out = [self.model(tensor(clouds[k:k + batch]), tensor(past_pv[k:k + batch]),
                          tensor(next_pv[k:k + batch])).double().cpu().numpy()
               for k in range(0, len(clouds), batch)]
        return cloud_boxes(np.concatenate(out))


def save_point_lstm(path, model: PointLSTM, meta: dict) -> pathlib.Path:
    """Write a PointLSTM checkpoint (fp32 weights, config, free-form meta)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({'format': CHECKPOINT_FORMAT, 'config': json.dumps(asdict(model.cfg)),
                'state_dict': model.state_dict(), 'meta': json.dumps(meta)}, path)
    return path


def _read(path):
    try:
        return torch.load(path, map_location='cpu', weights_only=True, mmap=True)
    except Exception:  # torch raises many types for a file that is not a checkpoint
        return None


def is_point_lstm_checkpoint(path) -> bool:
    """Tell whether `path` is a file written by save_point_lstm."""
    path = pathlib.Path(path)
    ckpt = _read(path) if path.is_file() else None
    return isinstance(ckpt, dict) and ckpt.get('format') == CHECKPOINT_FORMAT


def load_point_lstm(path, device: str = 'cpu') -> PointLSTMPredictor:
    """Load a PointLSTM checkpoint as a Predictor; ValueError when it does not match."""
    ckpt = _read(path)
    if not isinstance(ckpt, dict) or ckpt.get('format') != CHECKPOINT_FORMAT:
        raise ValueError(f'{path} is not an {CHECKPOINT_FORMAT} checkpoint')
    model = PointLSTM(PointLSTMConfig(**json.loads(ckpt['config'])))
    try:
        model.load_state_dict(ckpt['state_dict'])
    except RuntimeError as exc:
        raise ValueError(f'{path} does not match its configuration: {exc}') from exc
    predictor = PointLSTMPredictor(model, device)
    predictor.meta = json.loads(ckpt['meta'])
    return predictor
