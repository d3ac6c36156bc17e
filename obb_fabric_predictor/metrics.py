"""The paper's prediction metrics (V-C2, Table II), vectorised over any leading shape.

- displacement error: distance between predicted and observed OBB centers [m] (ADE = mean over
  the predicted steps, FDE = at the last step; reported in mm);
- IoU of the boxes as rotated rectangles in the x-z plane (the robot working space), Shapely;
- point-cloud coverage rate: the share of the observed fabric points that lie inside the
  predicted 3D box.
"""

import numpy as np
import shapely

from obb_fabric.obb import obb_axes, obb_corners_xz


def displacement_error(predicted, observed) -> np.ndarray:
    """Center distance (...,) [m] between box states (..., 7)."""
    return np.linalg.norm(np.asarray(predicted)[..., :3] - np.asarray(observed)[..., :3], axis=-1)


def iou_xz(predicted, observed) -> np.ndarray:
    """Intersection over union (...,) of the boxes' x-z rectangles, in [0, 1]."""
    predicted, observed = np.asarray(predicted, float), np.asarray(observed, float)
    shape = np.broadcast_shapes(predicted.shape, observed.shape)[:-1]
    a = shapely.polygons(obb_corners_xz(np.broadcast_to(predicted, shape + (7,))).reshape(-1, 4, 2))
    b = shapely.polygons(obb_corners_xz(np.broadcast_to(observed, shape + (7,))).reshape(-1, 4, 2))
    inter = shapely.area(shapely.intersection(a, b))
    union = shapely.area(a) + shapely.area(b) - inter
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(union > 0, inter / union, 0.0).reshape(shape)


def coverage_rate(predicted, points) -> np.ndarray:
    """Share (...,) of the points (..., K, 3) inside the boxes (..., 7); NaN rows are ignored.

    A point is inside when its coordinates in the box frame lie within half the box's extent
    on each axis (a hair of tolerance for points on a face). NaN where a frame has no point.
    """
    predicted, points = np.asarray(predicted, float), np.asarray(points, float)
    axes = obb_axes(predicted[..., 6])                                  # (..., 3, 3)
    local = np.einsum('...ij,...kj->...ki', axes, points - predicted[..., None, :3])
    inside = np.all(np.abs(local) <= 0.5 * predicted[..., None, 3:6] + 1e-9, axis=-1)
    valid = np.all(np.isfinite(points), axis=-1)
    with np.errstate(invalid='ignore', divide='ignore'):
        return (inside & valid).sum(-1) / valid.sum(-1)


def summarize(predicted, observed, points) -> dict:
    """Return Table II's six figures for predictions vs observations (ADE/FDE in mm).

    predicted, observed (N, T, 7), points (N, T, K, 3): averages over every step, finals at the
    last step of each sequence.

    Sequences of unequal length are passed as a list of (T_i, 7) / (T_i, K, 3) arrays instead.
    """
    if isinstance(predicted, np.ndarray):
        predicted, observed, points = list(predicted), list(observed), list(points)
    per_step = {'de': [], 'iou': [], 'pccr': []}
    final = {'de': [], 'iou': [], 'pccr': []}
    for pred, obs, pts in zip(predicted, observed, points, strict=True):
        values = {'de': displacement_error(pred, obs), 'iou': iou_xz(pred, obs),
                  'pccr': coverage_rate(pred, pts)}
        for name, v in values.items():
            per_step[name].append(v)
            final[name].append(v[-1])

    def mean(values):
        return float(np.nanmean(np.concatenate([np.atleast_1d(v) for v in values])))

    return {'ADE_mm': 1000 * mean(per_step['de']), 'FDE_mm': 1000 * mean(final['de']),
            'AIOU': mean(per_step['iou']), 'FIOU': mean(final['iou']),
            'APCCR': mean(per_step['pccr']), 'FPCCR': mean(final['pccr']),
            'sequences': len(predicted),
            'steps': int(sum(len(np.atleast_1d(v)) for v in per_step['de']))}
