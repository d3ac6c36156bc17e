"""The twin's static scene: box obstacles from the paper's 2D description, and the floor.

The paper describes an obstacle by x_min, x_max and z_max in the working plane (Table III); the
twin makes it a box standing on the floor: OBSTACLE_HEIGHT tall, its y extent the footprint of
obstacle A (x width over 0.15 m) or B, centred on the working plane y = p_s^y.
"""

import numpy as np

from obb_fabric.cell_geometry import (
    OBSTACLE_A_SIZE,
    OBSTACLE_B_SIZE,
    OBSTACLE_HEIGHT,
    PAPER_CASES,
    START,
    ObstacleCase,
)
from obb_fabric_sim.cloth import Box

#: An x width above this makes a 2D obstacle the paper's obstacle A, else B [m].
_A_OR_B_WIDTH = 0.5 * (OBSTACLE_A_SIZE[0] + OBSTACLE_B_SIZE[0])
#: Floor height when no obstacle gives one: the Table III obstacles' floor [m, base_link].
DEFAULT_FLOOR_Z = PAPER_CASES[0].z_floor


def parse_obstacle(text: str | None) -> ObstacleCase | None:
    """'none', a paper case name ('case1'..'case4', 'fig10') or 'XMIN,XMAX,ZMAX' in metres."""
    if text is None or text == 'none':
        return None
    for case in PAPER_CASES:
        if case.name == text:
            return case
    try:
        x_min, x_max, z_max = (float(v) for v in text.split(','))
    except ValueError:
        names = ', '.join(c.name for c in PAPER_CASES)
        raise ValueError(f'obstacle {text!r}: expected none, {names} or XMIN,XMAX,ZMAX [m]') \
            from None
    if not x_min < x_max:
        raise ValueError(f'obstacle {text!r}: x_min must be below x_max')
    return ObstacleCase('custom', x_min, x_max, z_max)


def obstacle_box(case: ObstacleCase) -> Box:
    """Return the 3D box of a 2D obstacle description [m, base_link]."""
    depth = OBSTACLE_A_SIZE[1] if case.x_max - case.x_min > _A_OR_B_WIDTH else OBSTACLE_B_SIZE[1]
    y = START[1]
    return Box((case.x_min, y - depth / 2, case.z_max - OBSTACLE_HEIGHT),
               (case.x_max, y + depth / 2, case.z_max))


def floor_height(case: ObstacleCase | None) -> float:
    """Height of the floor [m, base_link]: under the obstacle, or the paper's by default."""
    return DEFAULT_FLOOR_Z if case is None else case.z_floor


def box_triangles(box: Box):
    """Return a closed triangle mesh of a box: vertices (8, 3) float32, triangles (12, 3) int32."""
    lo, hi = box.min_corner, box.max_corner
    corners = np.array([[(hi if i & 1 else lo)[0], (hi if i & 2 else lo)[1],
                         (hi if i & 4 else lo)[2]] for i in range(8)], dtype=np.float32)
    faces = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                      [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]],
                     dtype=np.int32)
    return corners, faces
