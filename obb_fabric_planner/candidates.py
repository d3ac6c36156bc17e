"""Control-point candidates p_c (paper IV-B, eq. 10); the 3D scenario is in cell_geometry.

2D: a grid over the search area ABCD in the robot working space (the x-z plane through p_s),
x from x_min^pla to x_max^pla in steps of dx and z from z_min^pla = p_s^z (eq. 10b) up to
z_max^pla in steps of dz, both ends included: the paper's ABCD with dx = 0.1 m, dz = 0.02 m gives
5 x 5 = 25 candidates. 3D: the same grid over a box, with a y axis too.

Units: m, frame base_link.
"""

import numpy as np

from obb_fabric.cell_geometry import (
    GOAL,
    SEARCH_DX,
    SEARCH_DZ,
    SEARCH_X,
    SEARCH_Z,
    START,
    Box3,
)


class SearchAreaError(ValueError):
    """The search area violates eq. 10 ('eq10a' or 'eq10b', in `constraint`) or is empty."""

    def __init__(self, constraint: str, detail: str):
        super().__init__(f'{constraint} violated: {detail}')
        self.constraint = constraint


def axis_values(low: float, high: float, step: float) -> np.ndarray:
    """Return low, low + step, ... up to high (included when on the grid) [m]."""
    if step <= 0:
        raise SearchAreaError('grid', f'step must be > 0 m, got {step}')
    if high < low:
        raise SearchAreaError('grid', f'empty range [{low}, {high}] m')
    count = int(np.floor((high - low) / step + 1e-9)) + 1
    # Rounded to 1 nm so that grid values print as the numbers they stand for.
    return np.round(low + step * np.arange(count), 9)


def grid_candidates(start=START, goal=GOAL, x_range=SEARCH_X,
                    z_max=SEARCH_Z[1], dx=SEARCH_DX, dz=SEARCH_DZ) -> np.ndarray:
    """Return the 2D control-point candidates (B, 3) over ABCD [m, base_link], x-major order.

    x_range = (x_min^pla, x_max^pla); z_max = z_max^pla; z_min^pla = p_s^z and y = p_s^y.
    Raises SearchAreaError when eq. 10 does not hold.
    """
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    x_min, x_max = x_range
    if not start[0] > x_max > x_min > goal[0]:
        raise SearchAreaError('eq10a', f'need p_s^x ({start[0]}) > x_max ({x_max}) > '
                              f'x_min ({x_min}) > p_g^x ({goal[0]}) [m]')
    if not z_max > start[2]:
        raise SearchAreaError('eq10b', f'need z_max ({z_max}) > z_min = p_s^z ({start[2]}) [m]')
    xs = axis_values(x_min, x_max, dx)
    zs = axis_values(start[2], z_max, dz)
    x, z = np.meshgrid(xs, zs, indexing='ij')
    return np.stack([x.ravel(), np.full(x.size, start[1]), z.ravel()], axis=1)


def box_candidates(start, goal, search: Box3, steps) -> np.ndarray:
    """Return the 3D control-point candidates (B, 3) on a grid over `search` [m, base_link].

    steps = (dx, dy, dz) [m]. Raises SearchAreaError when the box leaves eq. 9a's x range or
    lies below p_s (the 3D reading of eq. 10).
    """
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    low, high = np.asarray(search.min_corner, float), np.asarray(search.max_corner, float)
    if not start[0] > high[0] >= low[0] > goal[0]:
        raise SearchAreaError('eq10a', f'need p_s^x ({start[0]}) > x_max ({high[0]}) >= '
                              f'x_min ({low[0]}) > p_g^x ({goal[0]}) [m]')
    if not low[2] >= min(start[2], goal[2]) - 1e-9:
        raise SearchAreaError('eq10b', f'need z_min ({low[2]}) >= min(p_s^z, p_g^z) [m]')
    axes = [axis_values(lo, hi, step) for lo, hi, step in zip(low, high, steps, strict=True)]
    grid = np.meshgrid(*axes, indexing='ij')
    return np.stack([g.ravel() for g in grid], axis=1)
