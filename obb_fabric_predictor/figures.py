"""A figure like the paper's Fig. 8: observed vs predicted OBBs along one trajectory (x-z plane).

Panels are lettered (a), (b), ... in the order given (the paper: (a) OBB-Transformer, (b) OBB-LSTM,
(c) the mass-spring-damper mesh, (d) PointLSTM). A predictor with `predict_points` (the mesh
and point-cloud models) also shows what it predicts besides its boxes: its mesh nodes or points.
"""

import numpy as np

from obb_fabric.obb import obb_corners_xz
from obb_fabric_predictor.rollout import WINDOW


def plot_rollouts(predictors: dict, dataset, path, split: str = 'test', segment: int = 0,
                  every: int = 3) -> None:
    """Write one panel per predictor of one segment's whole rollout [mm].

    Each panel shows the observed fabric points and boxes (grey) and the predicted boxes
    (colour, early to late), and the predicted mesh or points of a predictor that has them.
    `predictors` maps a name to a Predictor; every `every`-th frame is drawn.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    seg = dataset.segments(split)[segment]
    future = seg[WINDOW:]
    cols = min(2, len(predictors))
    rows = -(-len(predictors) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.0 * cols, 3.4 * rows), sharex=True,
                             sharey=True, squeeze=False)
    colours = plt.cm.viridis(np.linspace(0.1, 0.9, len(future)))
    for n, (ax, (name, predictor)) in enumerate(zip(axes.flat, predictors.items(),
                                                       strict=False)):
        inputs = (dataset.state[seg[:WINDOW]], dataset.pv[seg[:WINDOW]], dataset.pv[future][None])
        extra = ({'observed_points': dataset.points[seg[:WINDOW]]}
                 if getattr(predictor, 'uses_points', False) else {})
        predicted = predictor.rollout(*inputs, **extra)[0]
        clouds = (predictor.predict_points(*inputs, **extra)[0]
                  if hasattr(predictor, 'predict_points') else None)
        for k in range(0, len(future), every):
            row = future[k]
            pts = dataset.points[row]
            pts = pts[np.isfinite(pts).all(axis=1)]
            ax.scatter(1000 * pts[:, 0], 1000 * pts[:, 2], s=1, color='0.75')
            for box, style in ((dataset.state[row], dict(color='0.3', lw=0.8, ls='--')),
                               (predicted[k], dict(color=colours[k], lw=1.4))):
                corners = 1000 * np.vstack([obb_corners_xz(box), obb_corners_xz(box)[:1]])
                ax.plot(corners[:, 0], corners[:, 1], **style)
            if clouds is not None:
                ax.scatter(1000 * clouds[k, :, 0], 1000 * clouds[k, :, 2], s=2,
                           color=colours[k], alpha=0.6)
        ax.plot(1000 * dataset.pv[seg, 0], 1000 * dataset.pv[seg, 2], 'k-', lw=0.8)
        ax.set_title(f'({chr(ord("a") + n)}) {name}')
        ax.set_aspect('equal')
        ax.invert_xaxis()  # the transport runs towards -x: left to right on the page
    for ax in axes[:, 0]:
        ax.set_ylabel('z [mm]')
    for ax in axes[-1]:
        ax.set_xlabel('x [mm]')
    fig.suptitle(f'{dataset.traj_name[dataset.traj[seg[0]]]}: observed (grey, dashed) vs '
                 'predicted (colour: early -> late)', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
