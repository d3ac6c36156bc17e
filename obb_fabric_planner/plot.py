"""Figures of a plan like the paper's Figs 6 and 11 (matplotlib, Agg backend; mm on the axes).

The x-z view shows the obstacle(s), every candidate's endpoint path (grey; safe ones light
green), the control points, the chosen path (orange), the predicted OBBs along it (blue, darker
later) and the naive lift-move-lower path (dashed). A 3D plan adds the x-y (top) view.
"""

import numpy as np

from obb_fabric.obb import obb_corners_xz

MM = 1000.0
#: Display size of a 2D obstacle, unbounded along y and downwards: half width in y around the
#: start and depth below its top [m] (here and in the RViz markers).
DISPLAY_HALF_Y = 0.3
DISPLAY_DEPTH = 0.3


def _obstacle_patches(axis, obstacles, plane, y_center):
    """Draw the obstacles on `axis` in the 'xz' or 'xy' plane [mm].

    Unbounded extents (a 2D obstacle's y, its depth) are drawn DISPLAY_HALF_Y around
    `y_center` [m] and DISPLAY_DEPTH below the top, as in the markers.
    """
    from matplotlib.patches import Rectangle
    for obstacle in obstacles:
        if plane == 'xz':
            low = max(obstacle.bottom, obstacle.z_max - DISPLAY_DEPTH)
            xy, height = (obstacle.x_min * MM, low * MM), (obstacle.z_max - low) * MM
        else:
            y_min, y_max = (obstacle.y_min, obstacle.y_max) if np.isfinite(obstacle.y_min) \
                else (y_center - DISPLAY_HALF_Y, y_center + DISPLAY_HALF_Y)
            xy, height = (obstacle.x_min * MM, y_min * MM), (y_max - y_min) * MM
        axis.add_patch(Rectangle(xy, (obstacle.x_max - obstacle.x_min) * MM, height,
                                 color='dimgray', alpha=0.8, label='obstacle'))


def plot_plan(result, obstacles, path, title: str = ''):
    """Write the figure of a search.TransportPlan to `path` (PNG, SVG or PDF by its suffix)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    plan, naive = result.search, result.naive
    three_d = not plan.settings.planar
    figure, axes = plt.subplots(1, 2 if three_d else 1, figsize=(13 if three_d else 8, 6),
                                squeeze=False)
    _, positions, _, _ = plan.candidates.sample_uniform(200.0)
    chosen = plan.chosen
    views = (('xz', 2, 'z'), ('xy', 1, 'y')) if three_d else (('xz', 2, 'z'),)
    for axis, (plane, column, name) in zip(axes[0], views, strict=True):
        _obstacle_patches(axis, obstacles, plane, float(plan.candidates.start[1]))
        for i in range(len(plan.candidates)):
            color = 'yellowgreen' if plan.safe[i] else 'silver'
            axis.plot(positions[i, :, 0] * MM, positions[i, :, column] * MM, color=color, lw=0.7)
        controls = plan.candidates.control
        axis.scatter(controls[:, 0] * MM, controls[:, column] * MM, s=12, zorder=3,
                     c=np.where(plan.safe, 'green', 'gray'), label='p_c candidates')
        style = dict(color='darkorange' if result.success else 'red', lw=2.2, zorder=4)
        if result.kind == 'naive':
            axis.plot(naive.waypoints[:, 0] * MM, naive.waypoints[:, column] * MM,
                      label=f'chosen: the naive path ({naive.path_length * MM:.0f} mm)', **style)
        else:
            label = 'chosen path' if result.success else 'closest candidate (unsafe)'
            axis.plot(positions[chosen, :, 0] * MM, positions[chosen, :, column] * MM,
                      label=label, **style)
            axis.scatter(*(controls[chosen, [0, column]] * MM), s=60, c='red', zorder=5)
            axis.plot(naive.waypoints[:, 0] * MM, naive.waypoints[:, column] * MM, 'k--',
                      lw=1.0, label=f'naive ({naive.path_length * MM:.0f} mm)')
        if plane == 'xz':
            _draw_boxes(axis, result.predicted)
        axis.set_xlabel('x [mm]')
        axis.set_ylabel(f'{name} [mm]')
        axis.set_aspect('equal')
        axis.invert_xaxis()                      # the robot moves towards -x, left to right
        axis.grid(alpha=0.3)
    axes[0, 0].legend(loc='lower right', fontsize=8)
    what = {'candidate': 'plan', 'naive': 'naive path'}.get(result.kind, 'NO SAFE CANDIDATE')
    axes[0, 0].set_title(title or f'{what}{"" if result.success else " (unsafe)"}: path '
                         f'{result.path_length * MM:.1f} mm, predicted d_min '
                         f'{result.d_min * MM:.1f} mm')
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _draw_boxes(axis, states):
    """Draw predicted OBBs (T, 7) in the x-z plane, later ones darker [mm]."""
    from matplotlib.patches import Polygon
    corners = obb_corners_xz(states) * MM
    for k, rectangle in enumerate(corners):
        shade = 0.25 + 0.75 * k / max(len(corners) - 1, 1)
        axis.add_patch(Polygon(rectangle, closed=True, fill=False, lw=0.8,
                               color=(0.1, 0.3, shade), alpha=0.8))

