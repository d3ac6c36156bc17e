"""Predicted clearance between the fabric's OBBs and box obstacles (paper IV-B), with Shapely 2.

What "the predicted OBB vertices' trajectories" are here: the region the box sweeps in the x-z
plane, taken step by step as the convex hull of the box's 4 corners at two consecutive
predicted steps. Their union contains every box rectangle and every vertex's polyline through
time (the paper's wording), and also the band the box's edges sweep between two camera frames
(61 mm apart at 0.8 m/s), which a vertex-only check would miss when a sharp obstacle corner
points into it; for a box that translates between two steps the hull is exactly its swept area.

The obstacle is an axis-aligned box: x_min <= x <= x_max, z_min <= z <= z_max (the paper's 2D
obstacle is z <= z_max: z_min defaults to 10 m below the top) and y_min <= y <= y_max (infinite
in 2D). Since each OBB is rotated about y only (e_f^y = -y_b), box and obstacle are products of
an x-z shape and a y interval, and their distance is exactly sqrt(d_xz^2 + d_y^2); a step's y
interval is the union of its two boxes' intervals, so the 3D check is the same code as the 2D one
with a y gap (always 0 in 2D).

d_min is signed: the distance [m] when the sweep stays clear, 0 when it touches, and minus the
depth [m] by which it dips below the obstacle's top (inside its x range) when it intersects, so
that a failed plan can name the least-bad candidate. Units: m, frame base_link.
"""

from dataclasses import dataclass

import numpy as np
import shapely

from obb_fabric.obb import obb_corners_xz

#: Depth of a 2D obstacle below its top when no bottom is given [m] (the paper: z <= z_max).
DEFAULT_DEPTH = 10.0


@dataclass(frozen=True)
class BoxObstacle:
    """An axis-aligned box obstacle [m, base_link]; y limits infinite for a 2D obstacle."""

    x_min: float
    x_max: float
    z_max: float
    z_min: float | None = None
    y_min: float = -np.inf
    y_max: float = np.inf

    def __post_init__(self):
        """Reject empty boxes."""
        bottom = self.bottom
        if not (self.x_max > self.x_min and self.z_max > bottom and self.y_max > self.y_min):
            raise ValueError(f'empty obstacle box: {self}')

    @property
    def bottom(self) -> float:
        """Lowest z of the obstacle [m]."""
        return self.z_max - DEFAULT_DEPTH if self.z_min is None else self.z_min

    @classmethod
    def from_corners(cls, min_corner, max_corner) -> 'BoxObstacle':
        """Return the 3D box with these min and max corners (x, y, z) [m]."""
        (x0, y0, z0), (x1, y1, z1) = min_corner, max_corner
        return cls(float(x0), float(x1), float(z1), float(z0), float(y0), float(y1))

    def polygon_xz(self) -> shapely.Polygon:
        """Return the obstacle's x-z rectangle."""
        return shapely.box(self.x_min, self.bottom, self.x_max, self.z_max)


@dataclass(frozen=True)
class Clearance:
    """Predicted clearance of B candidates: signed d_min (B,) [m], collision flags (B,).

    closest_step (B,): index of the sweep step (between predicted boxes k and k + 1) where d_min
    is reached; closest_obstacle (B,): which obstacle; complete (B,): d_min covers every step
    (False for a candidate RunningClearance stopped: its d_min is that of the steps it saw, an
    upper bound already at or below the threshold).
    """

    d_min: np.ndarray
    collides: np.ndarray
    closest_step: np.ndarray
    closest_obstacle: np.ndarray
    complete: np.ndarray


def sweep_hulls(states) -> tuple:
    """Return the x-z sweep hulls (N,) and their y intervals (N, 2) of boxes (B, T, 7).

    N = B * (T - 1) (B for T = 1, the boxes themselves), in candidate-major order.
    """
    states = np.asarray(states, dtype=float)
    corners = obb_corners_xz(states)                                  # (B, T, 4, 2)
    y_low = states[..., 1] - 0.5 * states[..., 4]
    y_high = states[..., 1] + 0.5 * states[..., 4]
    if states.shape[1] > 1:
        corners = np.concatenate([corners[:, :-1], corners[:, 1:]], axis=2)
        y_low = np.minimum(y_low[:, :-1], y_low[:, 1:])
        y_high = np.maximum(y_high[:, :-1], y_high[:, 1:])
    hulls = shapely.convex_hull(shapely.multipoints(corners.reshape(-1, corners.shape[2], 2)))
    return hulls, np.stack([y_low.ravel(), y_high.ravel()], axis=1)


def _signed_distances(hulls, y_intervals, obstacle: BoxObstacle) -> np.ndarray:
    """Signed distance (N,) [m] of each sweep step to one obstacle (see the module docstring)."""
    polygon = obstacle.polygon_xz()
    d_xz = shapely.distance(hulls, polygon)
    d_y = np.maximum.reduce([np.zeros(len(y_intervals)), obstacle.y_min - y_intervals[:, 1],
                             y_intervals[:, 0] - obstacle.y_max])
    distance = np.hypot(d_xz, d_y)
    hit = np.flatnonzero((d_y == 0) & shapely.intersects(hulls, polygon))
    if hit.size:
        # clip_by_rect is much faster than intersection; a sweep that only touches the
        # boundary clips to nothing (NaN bounds): depth 0.
        lowest = shapely.bounds(shapely.clip_by_rect(hulls[hit], *shapely.bounds(polygon)))[:, 1]
        distance[hit] = -(obstacle.z_max - np.where(np.isnan(lowest), obstacle.z_max, lowest))
    return distance


def clearance(states, obstacles) -> Clearance:
    """Return the predicted clearance of box sequences (B, T, 7) against `obstacles`.

    states: predicted OBBs per candidate in time order (the first one the box before the motion
    starts); obstacles: BoxObstacle sequence (empty: +inf everywhere).
    """
    states = np.asarray(states, dtype=float)
    n_batch = states.shape[0]
    if not obstacles:
        return Clearance(np.full(n_batch, np.inf), np.zeros(n_batch, bool),
                         np.zeros(n_batch, int), np.zeros(n_batch, int), np.ones(n_batch, bool))
    hulls, y_intervals = sweep_hulls(states)
    distances = np.stack([_signed_distances(hulls, y_intervals, o) for o in obstacles])
    distances = distances.reshape(len(obstacles), n_batch, -1)        # (O, B, steps)
    per_step = distances.min(axis=0)
    step = per_step.argmin(axis=1)
    rows = np.arange(n_batch)
    d_min = per_step[rows, step]
    return Clearance(d_min, d_min <= 0.0, step, distances[:, rows, step].argmin(axis=0),
                     np.ones(n_batch, bool))


class RunningClearance:
    """The clearance of B box sequences that arrive a few steps at a time.

    `update` is a rollout's `stop` (obb_fabric_predictor.rollout): it takes the next boxes of
    the candidates still predicted, keeps each one's d_min over the sweep so far, and flags
    those whose d_min is already at or below `threshold` [m] (more steps can only lower it),
    so that the predictor stops predicting them. `result` gives the Clearance; for the
    candidates never stopped it equals `clearance` over the whole sequences.
    """

    def __init__(self, first_box, count: int, obstacles, threshold: float):
        self.obstacles, self.threshold = obstacles, threshold
        self.last = np.tile(np.asarray(first_box, dtype=float), (count, 1))
        self.seen = np.zeros(count, int)
        self.d_min = np.full(count, np.inf)
        self.closest_step = np.zeros(count, int)
        self.closest_obstacle = np.zeros(count, int)

    def update(self, alive, boxes):
        """Add boxes (A, n, 7) of candidates `alive` (A,); returns (A,) True where unsafe."""
        alive = np.asarray(alive)
        part = clearance(np.concatenate([self.last[alive, None], boxes], axis=1),
                         self.obstacles)
        better = part.d_min < self.d_min[alive]
        rows = alive[better]
        self.d_min[rows] = part.d_min[better]
        self.closest_step[rows] = part.closest_step[better] + self.seen[rows]
        self.closest_obstacle[rows] = part.closest_obstacle[better]
        self.last[alive] = boxes[:, -1]
        self.seen[alive] += boxes.shape[1]
        return self.d_min[alive] <= self.threshold

    def result(self, boxes) -> Clearance:
        """Return the Clearance given the rollout's boxes (B, T, 7) (NaN after a stop).

        The steps `update` did not see (a predictor that ignores stop) are checked here.
        """
        steps = boxes.shape[1]
        for seen in np.unique(self.seen[self.d_min > self.threshold]):
            if seen < steps:
                rows = np.flatnonzero((self.seen == seen) & (self.d_min > self.threshold))
                self.update(rows, boxes[rows, seen:])
        return Clearance(self.d_min.copy(), self.d_min <= 0.0, self.closest_step.copy(),
                         self.closest_obstacle.copy(), self.seen == steps)
