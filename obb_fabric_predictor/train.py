"""Training of OBB-Transformer / OBB-LSTM on a FabricDataset (paper V-B).

Adam on the mean squared error of the standardised box states of each L-step window, batch 512,
early stopping on the validation loss (the best epoch's weights are kept), seeded, a tqdm bar
per run. `init` fine-tunes an existing model (the paper's 20 trials of a new fabric): its
architecture and normalisation are kept, only the weights move.
"""

import copy
import math
import time

import numpy as np
import torch
from tqdm import tqdm

from obb_fabric_predictor.config import ModelConfig, TrainConfig
from obb_fabric_predictor.dataset import FabricDataset, Windows
from obb_fabric_predictor.model import build_model


def _tensors(windows: Windows, device) -> list[torch.Tensor]:
    return [torch.as_tensor(a, dtype=torch.float32, device=device)
            for a in (windows.past_s, windows.past_pv, windows.next_pv, windows.next_s)]


def fit_normalizer(model, dataset: FabricDataset) -> None:
    """Set the model's input statistics from the training split's frames.

    A model in the endpoint frame gets the statistics of its windows' relative positions.
    """
    deltas = [np.diff(dataset.state[seg], axis=0) for seg in dataset.segments('train')]
    deltas = np.concatenate(deltas) if deltas else np.zeros((1, 7))
    if model.cfg.frame == 'endpoint':
        w = dataset.windows('train', model.cfg.window)
        origin = w.past_pv[:, -1:, :3]
        states = np.concatenate([w.past_s, w.next_s], 1)
        pvs = np.concatenate([w.past_pv, w.next_pv], 1)
        states[..., :3] -= origin
        pvs[..., :3] -= origin
        model.normalizer.fit(states, pvs, deltas)
        return
    rows = np.isin(dataset.traj, dataset.trajectory_ids('train'))
    model.normalizer.fit(dataset.state[rows], dataset.pv[rows], deltas)


def lr_factor(step: int, warmup: int, total: int, schedule: str) -> float:
    """Learning-rate multiplier at optimiser step `step` (TrainConfig.lr_schedule)."""
    if step < warmup:
        return (step + 1) / warmup
    if schedule == 'cosine':
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, (step - warmup) / max(total - warmup, 1))))
    return 1.0


#: Unit of the corner loss [m]: its errors are in centimetres.
CORNER_LOSS_UNIT = 0.01


def box_outline(s) -> torch.Tensor:
    """Return the x-z corners and the y interval of boxes s (..., 7) as (..., 10) [m].

    The corners follow obb_fabric.obb.obb_corners_xz (any fixed order serves the loss).
    """
    cos, sin = torch.cos(s[..., 6]), torch.sin(s[..., 6])
    half_x, half_z = 0.5 * s[..., 3], 0.5 * s[..., 5]
    corners = []
    for sign_x, sign_z in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
        corners.append(s[..., 0] + sign_x * half_x * cos + sign_z * half_z * sin)
        corners.append(s[..., 2] + sign_x * half_x * sin - sign_z * half_z * cos)
    half_y = 0.5 * s[..., 4]
    return torch.stack(corners + [s[..., 1] - half_y, s[..., 1] + half_y], -1)


def window_loss(model, batch, loss: str = 'state') -> torch.Tensor:
    """MSE of the predicted boxes against the targets (TrainConfig.loss).

    'state': in standardised units; 'corners': of the box outlines (box_outline) in cm.
    Targets longer than one window (TrainConfig.rollout_windows > 1) are predicted window by
    window on the model's own predictions, as in a rollout, and the loss covers them all.
    """
    past_s, past_pv, next_pv, next_s = batch
    window = model.cfg.window
    predicted = []
    for k in range(0, next_pv.shape[1], window):
        chunk = next_pv[:, k:k + window]
        past_s = model(past_s, past_pv, chunk)
        past_pv = chunk
        predicted.append(past_s)
    predicted = torch.cat(predicted, 1)
    if loss == 'corners':
        return torch.mean(((box_outline(predicted) - box_outline(next_s))
                           / CORNER_LOSS_UNIT) ** 2)
    return torch.mean(((predicted - next_s) / model.normalizer.s_std) ** 2)


@torch.no_grad()
def evaluate_loss(model, tensors, batch_size: int, loss: str = 'state') -> float:
    """Mean window loss over all windows (eval mode, no dropout)."""
    model.eval()
    n = len(tensors[0])
    total = 0.0
    for i in range(0, n, batch_size):
        batch = [t[i:i + batch_size] for t in tensors]
        total += window_loss(model, batch, loss).item() * len(batch[0])
    return total / max(n, 1)


def train(dataset: FabricDataset, model_config: ModelConfig | None = None,
          train_config: TrainConfig | None = None, init_model=None, device: str = 'cpu',
          progress: bool = True):
    """Train a model; returns (best model in eval mode, history list of per-epoch dicts).

    Validation windows come from the 'val' split; without one the training loss decides
    early stopping (the history says so).
    """
    train_config = train_config or TrainConfig()
    torch.set_num_threads(train_config.num_threads)
    torch.manual_seed(train_config.seed)
    rng = np.random.default_rng(train_config.seed)
    if init_model is not None:
        model = copy.deepcopy(init_model)
    else:
        model = build_model(model_config or ModelConfig())
        fit_normalizer(model, dataset)
    model.to(device)
    window = model.cfg.window
    horizon = train_config.rollout_windows
    train_t = _tensors(dataset.windows('train', window, horizon), device)
    if len(train_t[0]) == 0:
        raise ValueError(f'no training window of {(1 + horizon) * window} consecutive frames')
    val_windows = dataset.windows('val', window, horizon)
    val_t = _tensors(val_windows, device) if len(val_windows) else None
    optimizer = torch.optim.Adam(model.parameters(), lr=train_config.learning_rate)
    steps = train_config.max_epochs * -(-len(train_t[0]) // train_config.batch_size)
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: lr_factor(step, train_config.warmup_steps, steps,
                                          train_config.lr_schedule))
    best, best_loss, stale, history = None, float('inf'), 0, []
    started = time.monotonic()
    bar = tqdm(range(train_config.max_epochs), desc=f'train {model.cfg.kind}',
               disable=not progress)
    for epoch in bar:
        model.train()
        order = torch.as_tensor(rng.permutation(len(train_t[0])), device=device)
        total = 0.0
        for i in range(0, len(order), train_config.batch_size):
            batch = [t[order[i:i + train_config.batch_size]] for t in train_t]
            if train_config.input_noise:
                noise = torch.randn_like(batch[0]) * train_config.input_noise
                batch[0] = batch[0] + noise * model.normalizer.s_std
            loss = window_loss(model, batch, train_config.loss)
            optimizer.zero_grad()
            loss.backward()
            if train_config.grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), train_config.grad_clip)
            optimizer.step()
            schedule.step()
            total += loss.item() * len(batch[0])
        train_loss = total / len(order)
        val_loss = (evaluate_loss(model, val_t, train_config.batch_size, train_config.loss)
                    if val_t is not None else train_loss)
        history.append({'epoch': epoch, 'train_loss': train_loss, 'val_loss': val_loss,
                        'seconds': time.monotonic() - started,
                        'val_split': val_t is not None})
        bar.set_postfix(train=f'{train_loss:.4f}', val=f'{val_loss:.4f}')
        if val_loss < best_loss:
            best, best_loss, stale = copy.deepcopy(model.state_dict()), val_loss, 0
        else:
            stale += 1
        if stale >= train_config.patience or (
                train_config.max_seconds and time.monotonic() - started > train_config.max_seconds):
            break
    model.load_state_dict(best)
    return model.eval(), history
