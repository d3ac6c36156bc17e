"""Voxel grid and radius outlier removal (paper III-A step 1), in NumPy/SciPy and in Open3D.

Both implementations share Open3D's semantics, so that the cropped fast path and the paper's
whole-frame chain give the same points:
- voxel grid: a point p falls in the cell floor((p - VOXEL_ANCHOR) / size) and each occupied
  cell becomes the mean of its points. The grid is anchored at a fixed point (as PCL's
  VoxelGrid is anchored at the frame's origin) rather than at the cloud's minimum (as Open3D's
  `voxel_down_sample` is), so that cropping a cloud does not shift the grid;
- radius outlier removal: a point is kept when more than `min_neighbors` points, itself
  included, lie strictly within `radius` of it (Open3D's `remove_radius_outlier`).
"""

import numpy as np
from scipy.spatial import cKDTree

#: Corner of the voxel grid, below any point a camera sees [m, in the cloud's own frame].
VOXEL_ANCHOR = np.array([-100.0, -100.0, -100.0])
#: The grid's opposite bound (Open3D's trace down-sampling needs both) [m].
VOXEL_BOUND = np.array([100.0, 100.0, 100.0])
# Cells per axis are below 2**21 for any voxel above 0.1 mm, so one int64 holds a cell index.
_CELL_BITS = 21


def voxel_grid(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Return the voxel centroids (M, 3) float64 of finite points (N, 3) [m]."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        return np.empty((0, 3))
    cells = np.floor((points - VOXEL_ANCHOR) / voxel_size).astype(np.int64)
    keys = (cells[:, 0] << (2 * _CELL_BITS)) | (cells[:, 1] << _CELL_BITS) | cells[:, 2]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    sums = np.stack([np.bincount(inverse, weights=points[:, i], minlength=len(counts))
                     for i in range(3)], axis=1)
    return sums / counts[:, None]


def radius_outlier_mask(points: np.ndarray, radius: float, min_neighbors: int,
                        queries: np.ndarray | None = None) -> np.ndarray:
    """Return the keep mask of radius outlier removal over points (N, 3) [m].

    The verdict is given for `queries` (Q, 3) when given (their neighbours counted among
    `points`, which must hold the queries themselves), else for every point. A point is kept
    when its (min_neighbors + 1)-th nearest point, itself included, is closer than `radius`:
    the same test as counting, and several times faster than a ball query.
    """
    queries = points if queries is None else queries
    if len(queries) == 0 or len(points) <= min_neighbors:
        return np.zeros(len(queries), dtype=bool)
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    distances, _ = tree.query(queries, k=[min_neighbors + 1],
                              distance_upper_bound=np.nextafter(radius, np.inf), workers=-1)
    return distances[:, 0] < radius


def voxel_grid_open3d(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Open3D's voxel grid with the same anchor as `voxel_grid`; returns (M, 3) [m]."""
    import open3d as o3d
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    down, _, _ = cloud.voxel_down_sample_and_trace(voxel_size, VOXEL_ANCHOR, VOXEL_BOUND)
    return np.asarray(down.points)


def radius_outlier_open3d(points: np.ndarray, radius: float, min_neighbors: int) -> np.ndarray:
    """Open3D's radius outlier removal; returns the kept points (K, 3) [m]."""
    import open3d as o3d
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    kept, _ = cloud.remove_radius_outlier(int(min_neighbors), float(radius))
    return np.asarray(kept.points)
