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


def voxel_grid(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Return the voxel centroids (M, 3) float64 of finite points (N, 3) [m]."""
    return voxel_grid_planar(np.asarray(points).T, voxel_size)


def voxel_grid_planar(planar: np.ndarray, voxel_size: float) -> np.ndarray:
    """Return the voxel centroids (M, 3) float64 of finite points given as planar (3, N) [m].

    Planar, because NumPy's loops over an (N, 3) array run 3 elements at a time and are
    several times slower. Each point's key is its cell's linear index (over the points'
    bounding cells) with the point's own index in the low bits: one SIMD sort of these keys
    groups the cells, keeps each cell's points in their input order, and gives the permutation
    without an argsort.
    """
    planar = np.asarray(planar)
    count = planar.shape[1]
    if count == 0:
        return np.empty((0, 3))
    floors = []
    for i in range(3):
        # Open3D's double arithmetic (a float32 coordinate minus a float64 anchor is computed in
        # float64), in place: floor((p - anchor) / size), an exact integer in float64.
        scaled = planar[i] - VOXEL_ANCHOR[i]
        scaled /= voxel_size
        floors.append(np.floor(scaled, out=scaled))
    low = [float(f.min()) for f in floors]
    dims = [int(f.max() - lo) + 1 for f, lo in zip(floors, low, strict=True)]
    bits = max(int(count - 1).bit_length(), 1)
    if dims[0] * dims[1] * dims[2] >= 1 << (62 - bits):
        raise ValueError(f'cloud spans {dims} voxels of {voxel_size} m: too many to index')
    # The cell's linear index, still exact in float64, converted once.
    linear = floors[0] - low[0]
    linear *= dims[1]
    linear += floors[1]
    linear -= low[1]
    linear *= dims[2]
    linear += floors[2]
    linear -= low[2]
    keys = linear.astype(np.int64)
    keys <<= bits
    keys |= np.arange(count, dtype=np.int64)
    keys.sort()
    order = keys & ((1 << bits) - 1)
    keys >>= bits
    starts = np.flatnonzero(keys[1:] != keys[:-1]) + 1
    starts = np.concatenate(([0], starts))
    counts = np.diff(starts, append=count)
    sums = np.stack([np.add.reduceat(planar[i][order], starts, dtype=np.float64)
                     for i in range(3)], axis=1)
    return sums / counts[:, None]


def radius_outlier_mask(points: np.ndarray, radius: float, min_neighbors: int,
                        queries: np.ndarray | None = None,
                        voxel_size: float | None = None) -> np.ndarray:
    """Return the keep mask of radius outlier removal over points (N, 3) [m].

    The verdict is given for `queries` (Q, 3) when given (their neighbours counted among
    `points`, which must hold the queries themselves), else for every point. A point is kept
    when its (min_neighbors + 1)-th nearest point, itself included, is closer than `radius`:
    the same test as counting, and several times faster than a ball query.

    When `points` are the centroids of `voxel_grid(..., voxel_size)` in the grid's own frame
    and the radius exceeds two voxel diagonals, a centroid in any of the 26 cells around a
    query's cell is certainly within the radius; a query with enough such cells is kept
    without a tree search, and only the rest are searched. Same verdicts, far fewer searches.
    """
    queries = points if queries is None else queries
    keep = np.zeros(len(queries), dtype=bool)
    if len(queries) == 0 or len(points) <= min_neighbors:
        return keep
    undecided = np.arange(len(queries))
    if voxel_size is not None and radius > 2.0 * np.sqrt(3.0) * voxel_size * (1.0 + 1e-9):
        keep = _neighbour_cells(points, queries, voxel_size) >= min_neighbors
        undecided = np.flatnonzero(~keep)
    if len(undecided):
        tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
        distances, _ = tree.query(queries[undecided], k=[min_neighbors + 1],
                                  distance_upper_bound=np.nextafter(radius, np.inf),
                                  workers=-1)
        keep[undecided] = distances[:, 0] < radius
    return keep


def _neighbour_cells(centroids: np.ndarray, queries: np.ndarray, voxel_size: float):
    """Return, per query centroid, how many of the 26 cells around its cell are occupied."""
    cells = np.floor((centroids.T - VOXEL_ANCHOR[:, None]) / voxel_size).astype(np.int64)
    asked = np.floor((queries.T - VOXEL_ANCHOR[:, None]) / voxel_size).astype(np.int64)
    low = cells.min(axis=1) - 1
    dims = cells.max(axis=1) - low + 2
    occupied = np.zeros(tuple(dims), dtype=bool)
    occupied[tuple(cells - low[:, None])] = True
    i, j, k = asked - low[:, None]
    # One flat index, then each neighbour cell is a constant offset from it.
    flat = (i * dims[1] + j) * dims[2] + k
    occupied = occupied.ravel()
    counts = np.zeros(len(queries), dtype=np.int64)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            for dk in (-1, 0, 1):
                if di or dj or dk:
                    counts += occupied[flat + ((di * dims[1] + dj) * dims[2] + dk)]
    return counts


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
