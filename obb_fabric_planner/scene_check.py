"""Checks of a scene's obstacles before planning: workspace, duplicates, the fabric at rest.

`check_obstacles(obstacles, start, goal, rest_box)` returns the obstacles to plan with and
raises `SceneError` (a ValueError) with a message naming the obstacle when one cannot be
planned around:

- an obstacle outside the workspace (`WORKSPACE_MIN`..`WORKSPACE_MAX`: its x range, and its y
  range for a 3D box, must overlap the workspace's, and its top lie inside its z range) or with
  non-finite bounds;
- an obstacle that already touches the fabric hanging at rest under the start or the goal
  (`rest_box` under the start, shifted to the goal), or is within `tolerance` of it: no
  transport can avoid it.

Why a tolerance and not d*_min (issue 14): the margin d*_min bounds the error of the
*predicted* boxes along a path (obb_fabric_planner.risk calibrates it on predicted against
observed d_min). The fabric at rest is not predicted: under the start it is the camera's
observed box, and at the goal the same fabric settled under a translated clamp. Its error is
the perception's and the rest shape's, so it gets their tolerance (REST_TOLERANCE). The
predicted sweep still starts at the observed box, so a box near the fabric at the start
leaves no candidate with d_min > d*_min and the plan falls back to the naive path (a
vertical lift first), which is what a large margin should do there, rather than refusing
the scene.

Overlapping obstacles are planned as they are: the clearance is the smallest over all boxes,
which is that of their union (clearance.clearance). An obstacle inside another is dropped.
Units: m, base_link.
"""

import numpy as np

from obb_fabric.clearance import BoxObstacle, clearance

#: Where obstacles may be [m, base_link]: x and y the robot's reach (the driver bridge's
#: workspace), z from the floor of the deepest cell to the endpoint's highest reach.
WORKSPACE_MIN = (-0.6, 0.0, -2.5)
WORKSPACE_MAX = (0.6, 0.9, -0.7)


#: Tolerance of the fabric's box at rest [m]: the camera OBB's p95 center error (3.1 mm) plus
#: its p95 size error (6.8 mm, the camera box the shorter) against the true mesh's box
#: (docs/results.md, Perception), and the rest shape's change between the draw of the
#: hard-to-estimate factors the survey saw and an execution's: on twin 'v2' a fabric observed
#: 10.8 mm from a box touched it (-6.6 mm) in both executions (issue 14's verification), so
#: 10 mm did not hold; 20 mm covers that 17.4 mm.
REST_TOLERANCE = 0.020


class SceneError(ValueError):
    """An obstacle the planner cannot plan around; the message names it."""


def describe(index: int, obstacle: BoxObstacle) -> str:
    """Return 'obstacle N (x X0..X1 mm, top Z mm)' for messages."""
    y = '' if not np.isfinite(obstacle.y_min) else \
        f', y {obstacle.y_min * 1000:.0f}..{obstacle.y_max * 1000:.0f}'
    return (f'obstacle {index} (x {obstacle.x_min * 1000:.0f}..{obstacle.x_max * 1000:.0f}'
            f'{y} mm, top {obstacle.z_max * 1000:.0f} mm)')


def _inside(inner: BoxObstacle, outer: BoxObstacle) -> bool:
    """Whether `inner` lies in `outer` (a 2D obstacle reaches down without end)."""
    def bottom(o):
        return -np.inf if o.z_min is None else o.z_min
    return (outer.x_min <= inner.x_min and inner.x_max <= outer.x_max
            and outer.y_min <= inner.y_min and inner.y_max <= outer.y_max
            and bottom(outer) <= bottom(inner) and inner.z_max <= outer.z_max)


def check_obstacles(obstacles, start, goal, rest_box, tolerance: float = REST_TOLERANCE,
                    workspace_min=WORKSPACE_MIN, workspace_max=WORKSPACE_MAX) -> list:
    """Return the obstacles to plan with; raise SceneError (module docstring).

    rest_box: the fabric's observed box at rest under the start (7,); tolerance [m]: an
    obstacle at most this far from it, or from it shifted to the goal, is refused (the
    perception's error, not the prediction margin d*_min: module docstring).
    """
    low, high = np.asarray(workspace_min, dtype=float), np.asarray(workspace_max, dtype=float)
    obstacles = list(obstacles)
    for i, o in enumerate(obstacles):
        bounds = [o.x_min, o.x_max, o.z_max, o.bottom]
        if not np.all(np.isfinite(bounds)):
            raise SceneError(f'obstacle {i} has non-finite bounds: {o}')
        outside = (o.x_max < low[0] or o.x_min > high[0] or o.y_max < low[1]
                   or o.y_min > high[1] or not low[2] <= o.z_max <= high[2])
        if outside:
            raise SceneError(
                f'{describe(i, o)} is outside the workspace x {low[0] * 1000:.0f}..'
                f'{high[0] * 1000:.0f}, y {low[1] * 1000:.0f}..{high[1] * 1000:.0f} mm, top '
                f'within z {low[2] * 1000:.0f}..{high[2] * 1000:.0f} mm')
    rest_box = np.asarray(rest_box, dtype=float)
    at_goal = rest_box.copy()
    at_goal[:3] += np.asarray(goal, dtype=float) - np.asarray(start, dtype=float)
    for i, o in enumerate(obstacles):
        for where, box in (('start', rest_box), ('goal', at_goal)):
            distance = float(clearance(box[None, None], [o]).d_min[0])
            if distance <= 0.0:
                raise SceneError(f'{describe(i, o)} touches the fabric hanging at rest at the '
                                 f'{where}: no transport can avoid it (overlap '
                                 f'{-distance * 1000:.1f} mm)')
            if distance <= tolerance:
                raise SceneError(f'{describe(i, o)} is {distance * 1000:.1f} mm from the fabric '
                                 f'hanging at rest at the {where}, within the perception '
                                 f'tolerance {tolerance * 1000:.1f} mm: no transport can be '
                                 'sure to avoid it')
    return [o for i, o in enumerate(obstacles)
            if not any(j != i and _inside(o, p) and (o != p or j < i)
                       for j, p in enumerate(obstacles))]
