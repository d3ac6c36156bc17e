"""Evaluation of any predictor on a FabricDataset split: one L-step window, whole trajectories.

- windows: every L-step window of the split, predicted from its own L observed frames and the
  next L endpoint states (what the model was trained on);
- rollouts: each contiguous segment of the split, predicted from its first L frames along the
  rest of its endpoint trajectory, iterating windows on the model's own predictions (what the
  planner does). Averages run over every predicted frame, finals over each segment's last one.

A predictor with `uses_points` (the PointLSTM) also gets the observed fabric points of its
observed frames (the dataset's kept subsample).
"""

import numpy as np

from obb_fabric_predictor.dataset import FabricDataset
from obb_fabric_predictor.metrics import summarize
from obb_fabric_predictor.rollout import WINDOW


def predict_windows(predictor, dataset: FabricDataset, split: str, window: int = WINDOW):
    """Return (predicted (N, L, 7), windows) for every L-step window of `split`."""
    windows = dataset.windows(split, window)
    if getattr(predictor, 'uses_points', False):  # its own observed clouds for each window
        from obb_fabric_predictor.point_lstm import sequence_rows
        past = sequence_rows(dataset, split, 2 * window)[:, :window]
        return predictor.windows(windows.past_pv, windows.next_pv, dataset.points[past]), windows
    step = getattr(predictor, 'step', None)
    if step is not None and getattr(predictor, 'window', None) == window:
        predicted = step(windows.past_s, windows.past_pv, windows.next_pv)  # one batch
    else:
        predicted = np.stack([predictor.rollout(s, pv, nxt[None])[0] for s, pv, nxt in
                              zip(windows.past_s, windows.past_pv, windows.next_pv, strict=True)])
    return predicted, windows


def evaluate_windows(predictor, dataset: FabricDataset, split: str = 'test',
                     window: int = WINDOW) -> dict:
    """Table II figures over one-window predictions of `split`."""
    predicted, windows = predict_windows(predictor, dataset, split, window)
    if not len(windows):
        raise ValueError(f'no {2 * window}-frame window in split {split!r}')
    return summarize(predicted, windows.next_s, dataset.points[windows.rows])


def rollout_segments(predictor, dataset: FabricDataset, split: str = 'test',
                     window: int = WINDOW):
    """Yield (segment rows, predicted (T, 7)) for each segment longer than `window` frames."""
    for seg in dataset.segments(split):
        if len(seg) <= window:
            continue
        observed, future = seg[:window], seg[window:]
        extra = ({'observed_points': dataset.points[observed]}
                 if getattr(predictor, 'uses_points', False) else {})
        predicted = predictor.rollout(dataset.state[observed], dataset.pv[observed],
                                      dataset.pv[future][None], **extra)[0]
        yield seg, predicted


def evaluate_rollouts(predictor, dataset: FabricDataset, split: str = 'test',
                      window: int = WINDOW) -> dict:
    """Table II figures over whole-trajectory rollouts of `split`."""
    predicted, observed, points = [], [], []
    for seg, pred in rollout_segments(predictor, dataset, split, window):
        future = seg[window:]
        predicted.append(pred)
        observed.append(dataset.state[future])
        points.append(dataset.points[future])
    if not predicted:
        raise ValueError(f'no segment longer than {window} frames in split {split!r}')
    return summarize(predicted, observed, points)


def evaluate(predictor, dataset: FabricDataset, split: str = 'test') -> dict:
    """Both evaluations: {'window': {...}, 'rollout': {...}}."""
    return {'window': evaluate_windows(predictor, dataset, split),
            'rollout': evaluate_rollouts(predictor, dataset, split)}
