"""Fabric point cloud -> fabric OBB state S in R^7 (paper III-A, steps 1-7), no rclpy.

Input: one camera frame, organized (H, W, 3) or unorganized (N, 3) float32 in the camera's
optical frame [m] (NaN = no return), the camera pose T_base_camera (4x4), and the robot
endpoint position [m, base_link] at the capture time.

The paper's order (`fabric_obb_naive`) runs the voxel grid and radius outlier removal over the
whole frame, then extracts the fabric and runs PCA; on a 0.9 MP frame that costs seconds.
`fabric_obb` gives the same result by cropping first: the extraction region (a box around the
endpoint holding every place the hanging fabric can reach) is dilated by the reach of the two
filters, radius + voxel diagonal, so every voxel and every neighbour that decides a fabric
point's fate is computed from the same raw points as on the whole frame. For an organized
cloud the crop box becomes a pixel window (its corners projected with the pinhole model fitted
from the cloud), so only the window's pixels are read.
"""

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from obb_fabric.cell_geometry import (
    CAMERA_DEPTH_RANGE,
    CLAMP_TOOL_OFFSET,
    CLAMP_TOOL_SIZE,
    FABRIC_ATTACH_OFFSET,
    FABRIC_SIZES,
)
from obb_fabric.geometry import box_corners, transform_points
from obb_fabric.obb import obb_corners_3d, obb_from_points
from obb_fabric.parameters import Settings, param
from obb_fabric_perception.camera_model import fit_pinhole
from obb_fabric_perception.cloud_filters import (
    radius_outlier_mask,
    radius_outlier_open3d,
    voxel_grid_open3d,
    voxel_grid_planar,
)

#: Fabric A, size M (paper V-A): width x height incl. the clamped part [m].
FABRIC_A_SIZE = FABRIC_SIZES['M']


@dataclass(frozen=True)
class FabricObbParams(Settings):
    """Thresholds and sizes of the fabric OBB pipeline [m unless named otherwise]."""

    #: Voxel grid leaf size (step 1).
    voxel_size: float = param(0.005, 'voxel grid leaf size (paper III-A step 1)', 'm')
    #: Radius outlier removal: neighbourhood radius, and the fewest other points in it (step 1).
    #: Above two voxel diagonals (17.3 mm here), most verdicts need no tree search.
    outlier_radius: float = param(0.018, 'radius outlier removal: neighbourhood radius', 'm')
    outlier_min_neighbors: int = param(
        6, 'radius outlier removal: fewest other points within the radius')
    #: Fabric width and height, the clamped part included (step 2).
    fabric_width: float = param(FABRIC_A_SIZE[0], 'fabric width along the clamped edge', 'm')
    fabric_height: float = param(FABRIC_A_SIZE[1], 'fabric height, clamped part included', 'm')
    #: Largest swing of the fabric from hanging straight down, either way in x [rad]: with
    #: the fabric height it bounds the extraction region in x.
    max_swing: float = param(
        np.radians(75.0),
        'largest swing of the fabric from vertical, bounds the extraction region',
        'rad')
    #: Margin of the extraction region beyond the fabric's reachable envelope.
    region_margin: float = param(
        0.03, 'margin of the extraction region beyond the fabric envelope', 'm')
    #: Fabric attachment point, clamp tool box center and size, relative to the endpoint.
    attach_offset: tuple = param(
        tuple(FABRIC_ATTACH_OFFSET),
        'fabric attachment point relative to the endpoint, base_link axes',
        'm')
    clamp_offset: tuple = param(
        tuple(CLAMP_TOOL_OFFSET),
        'clamp tool box center relative to the endpoint, base_link axes',
        'm')
    clamp_size: tuple = param(
        tuple(CLAMP_TOOL_SIZE), 'clamp tool box size along base_link x, y, z', 'm')
    #: Margin removed around the clamp tool box (its surface noise and edge pixels).
    clamp_margin: float = param(0.003, 'margin removed around the clamp tool box', 'm')
    #: Margin removed around each known obstacle box (points of the obstacle, not the fabric).
    obstacle_margin: float = param(0.004, 'margin removed around each detected obstacle box', 'm')
    #: Keep only what hangs from the clamp: points connected to the top band of the region
    #: (the `attach_band` below the clamp's lower lip) through cells of this size; an obstacle
    #: not (yet) detected stays out while it is this far from the fabric. 0: off.
    connect_distance: float = param(
        0.02, 'keep the points connected to the clamp through cells of this size (0: off)', 'm')
    attach_band: float = param(
        0.04, 'the seed of that connection: points this far below the clamp lip', 'm')
    #: Fewest fabric points for an OBB at all; below `partial_min_points` it is partial.
    min_points: int = param(30, 'fewest fabric points for an OBB at all')
    partial_min_points: int = param(400, 'fewer fabric points than this: the OBB is partial')
    #: Partial when the OBB's longest extent is below this fraction of the fabric height, or
    #: its second-longest below this fraction of the fabric width (part of it cut off).
    partial_length_fraction: float = param(
        0.7, 'longest OBB extent below this fraction of the fabric height: partial', '1')
    partial_width_fraction: float = param(
        0.8, 'second OBB extent below this fraction of the fabric width: partial', '1')
    #: Partial when an OBB corner projects closer than this to the image border [px].
    border_margin_px: float = param(
        2.0, 'an OBB corner projecting closer than this to the image border: partial', 'px')
    #: The camera's working range along its optical axis (a MotionCam-3D M+'s): partial when
    #: fabric points come within `range_margin` of either end (the rest is out of range).
    min_range: float = param(
        CAMERA_DEPTH_RANGE[0], 'near end of the camera working range along its optical axis', 'm')
    max_range: float = param(
        CAMERA_DEPTH_RANGE[1], 'far end of the camera working range along its optical axis', 'm')
    range_margin: float = param(
        0.01, 'fabric points this close to either end of the working range: partial', 'm')

    def crop_dilation(self) -> float:
        """Return how far the crop must reach beyond the extraction region for equality [m].

        A voxel that loses points to the crop has all its points within a voxel diagonal of
        a cut-off point, so its centroid lies at least `dilation - diagonal` from the region:
        with `dilation > radius + diagonal` it can neither be a fabric point nor a neighbour
        of one. One more voxel keeps clear of rounding.
        """
        return self.outlier_radius + (np.sqrt(3.0) + 1.0) * self.voxel_size


@dataclass
class FabricObbResult:
    """One frame's result: the state (7,) or None with the reason, and what it came from."""

    state: np.ndarray | None
    point_count: int = 0
    partial: bool = False
    #: Why the frame is partial (empty when it is not).
    partial_reasons: tuple = ()
    #: Why there is no state (None when there is one).
    reason: str | None = None
    #: The extracted fabric points P_f (K, 3) [m, base_link].
    points: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))


def extraction_region(endpoint, params: FabricObbParams) -> tuple[np.ndarray, np.ndarray]:
    """Return the box (lower, upper) [m, base_link] in which the fabric can be.

    Centred in y on the attachment point, reaching the fabric's swing either way in x, down by
    the fabric height and up to the clamp tool's lower lip, from which the fabric hangs:
    everything above it is the tool and the robot (its flange and wrist).
    """
    attach = np.asarray(endpoint, float) + np.asarray(params.attach_offset)
    reach_x = params.fabric_height * np.sin(params.max_swing) + params.region_margin
    half_y = 0.5 * params.fabric_width + params.region_margin
    lip = endpoint[2] + params.clamp_offset[2] - 0.5 * params.clamp_size[2]
    lower = np.array([attach[0] - reach_x, attach[1] - half_y,
                      attach[2] - params.fabric_height - params.region_margin])
    upper = np.array([attach[0] + reach_x, attach[1] + half_y, lip])
    return lower, upper


def _in_box(points: np.ndarray, lower, upper) -> np.ndarray:
    # Column by column: a reduction along the rows of an (N, 3) array is several times slower.
    mask = (points[:, 0] >= lower[0]) & (points[:, 0] <= upper[0])
    for i in (1, 2):
        mask &= points[:, i] >= lower[i]
        mask &= points[:, i] <= upper[i]
    return mask


def _crop_mask(planar: np.ndarray, pose: np.ndarray, lower, upper) -> np.ndarray:
    """Return which points, planar (3, N) [camera frame], lie in a base_link box.

    The box is [lower, upper] [m, base_link]. One base_link coordinate at a time, in the
    points' own float32: this runs over the whole pixel window, the pipeline's widest pass.
    """
    x, y, z = planar
    rotation = pose[:3, :3].astype(planar.dtype)
    mask = np.ones(planar.shape[1], dtype=bool)
    coordinate = np.empty_like(x)
    for i in range(3):
        np.multiply(x, rotation[i, 0], out=coordinate)
        coordinate += rotation[i, 1] * y
        coordinate += rotation[i, 2] * z
        mask &= coordinate >= lower[i] - pose[i, 3]
        mask &= coordinate <= upper[i] - pose[i, 3]
    return mask


def fabric_mask(points_base: np.ndarray, endpoint, params: FabricObbParams,
                obstacles=()) -> np.ndarray:
    """Return which points (N, 3) [m, base_link] belong to the fabric P_f (step 2).

    Kept: the points in the extraction region, less the clamp tool box and the obstacle
    boxes, each dilated by its margin. `obstacles` are boxes (min_corner, max_corner)
    [m, base_link].
    """
    endpoint = np.asarray(endpoint, float)
    keep = _in_box(points_base, *extraction_region(endpoint, params))
    clamp_center = endpoint + np.asarray(params.clamp_offset)
    clamp_half = 0.5 * np.asarray(params.clamp_size) + params.clamp_margin
    keep &= ~_in_box(points_base, clamp_center - clamp_half, clamp_center + clamp_half)
    for lower, upper in obstacles:
        keep &= ~_in_box(points_base, np.asarray(lower) - params.obstacle_margin,
                         np.asarray(upper) + params.obstacle_margin)
    return keep


def attached_mask(points: np.ndarray, endpoint, params: FabricObbParams) -> np.ndarray:
    """Return which fabric points (N, 3) [m, base_link] hang from the clamp (step 2).

    Points are binned into cells of `connect_distance`; the cells 26-connected to a cell that
    holds a point within `attach_band` below the clamp's lower lip are kept.
    """
    if params.connect_distance <= 0.0 or len(points) == 0:
        return np.ones(len(points), dtype=bool)
    cells = np.floor((points - points.min(axis=0)) / params.connect_distance).astype(np.int64)
    grid = np.zeros(tuple(cells.max(axis=0) + 1), dtype=bool)
    grid[tuple(cells.T)] = True
    labels, _ = ndimage.label(grid, structure=np.ones((3, 3, 3)))
    point_labels = labels[tuple(cells.T)]
    lip = endpoint[2] + params.clamp_offset[2] - 0.5 * params.clamp_size[2]
    seeds = np.unique(point_labels[points[:, 2] >= lip - params.attach_band])
    return np.isin(point_labels, seeds)


def _finish(fabric: np.ndarray, params: FabricObbParams, camera_pose, pinhole) -> FabricObbResult:
    """Run steps 3-7 on P_f, then decide `partial`."""
    count = len(fabric)
    if count < params.min_points:
        return FabricObbResult(None, count, reason=f'no fabric in the crop region: {count} '
                               f'points after filtering (fewer than {params.min_points})')
    state = obb_from_points(fabric)
    reasons = []
    if count < params.partial_min_points:
        reasons.append(f'only {count} points (fewer than {params.partial_min_points})')
    longest, second = np.sort(state[3:6])[::-1][:2]
    if longest < params.partial_length_fraction * params.fabric_height:
        reasons.append(f'longest extent {longest:.3f} m is short of the fabric height')
    if second < params.partial_width_fraction * params.fabric_width:
        reasons.append(f'second extent {second:.3f} m is short of the fabric width')
    to_camera = np.linalg.inv(camera_pose)
    if pinhole is not None:
        if not pinhole.inside(transform_points(to_camera, obb_corners_3d(state)),
                              params.border_margin_px):
            reasons.append('the box leaves the image')
    depth = transform_points(to_camera, fabric)[:, 2]
    if depth.max() > params.max_range - params.range_margin:
        reasons.append(f'fabric reaches the far end of the working range ({depth.max():.3f} m)')
    if depth.min() < params.min_range + params.range_margin:
        reasons.append(f'fabric reaches the near end of the working range ({depth.min():.3f} m)')
    return FabricObbResult(state, count, bool(reasons), tuple(reasons), points=fabric)


def _check_cloud(cloud: np.ndarray) -> str | None:
    """Return why the cloud cannot be used, or None."""
    if cloud.ndim not in (2, 3) or cloud.shape[-1] != 3:
        return f'cloud must be (N, 3) or (H, W, 3), got shape {cloud.shape}'
    if cloud.size == 0:
        return 'empty cloud'
    return None


def _narrow_window(window: np.ndarray, camera_pose, endpoint, params: FabricObbParams,
                   pinhole, far_depth: float):
    """Return the part (rows, cols) of a pixel window that can hold fabric voxels, or None.

    The fabric is found on a coarse pixel grid (about one sample per voxel footprint at the
    crop's far side, so no surface the voxel grid would keep falls between samples); the part
    is their pixel box grown by the crop's dilation as seen at their nearest depth, so every
    raw point that decides a fabric voxel is in it. None: no narrowing (a coarse image).
    """
    stride = int(max(pinhole.fx, pinhole.fy) * params.voxel_size / far_depth)
    if stride < 2:
        return None
    coarse = window[::stride, ::stride]
    planar = np.ascontiguousarray(np.moveaxis(coarse, -1, 0).reshape(3, -1))
    # The region alone (no tool or obstacle cut): a superset of the fabric, so still safe.
    hits = _crop_mask(planar, camera_pose, *extraction_region(np.asarray(endpoint, float),
                                                              params))
    if not hits.any():
        return None
    near_depth = planar[2, hits].min() - params.crop_dilation()
    if near_depth <= 1e-3:
        return None
    hits = hits.reshape(coarse.shape[:2])
    rows, cols = np.flatnonzero(hits.any(axis=1)), np.flatnonzero(hits.any(axis=0))
    margin = int(np.ceil(max(pinhole.fx, pinhole.fy) * params.crop_dilation() / near_depth
                         + pinhole.residual)) + stride + 2
    return (slice(max(rows[0] * stride - margin, 0), rows[-1] * stride + margin + 1),
            slice(max(cols[0] * stride - margin, 0), cols[-1] * stride + margin + 1))


def fabric_obb(cloud: np.ndarray, camera_pose: np.ndarray, endpoint,
               params: FabricObbParams = FabricObbParams(), obstacles=()) -> FabricObbResult:
    """Return the fabric OBB of one frame, cropping around the endpoint first (fast path).

    `cloud` (H, W, 3) or (N, 3) [m, camera frame]; `camera_pose` T_base_camera (4x4);
    `endpoint` [m, base_link]; `obstacles` boxes (min_corner, max_corner) [m, base_link].
    """
    cloud = np.asarray(cloud)
    problem = _check_cloud(cloud)
    if problem:
        return FabricObbResult(None, reason=problem)
    lower, upper = extraction_region(np.asarray(endpoint, float), params)
    dilation = params.crop_dilation()
    crop_lower, crop_upper = lower - dilation, upper + dilation
    pinhole = fit_pinhole(cloud) if cloud.ndim == 3 else None
    if pinhole is not None:
        corners = transform_points(np.linalg.inv(camera_pose), box_corners(crop_lower, crop_upper))
        window = pinhole.window(corners)
        if window is not None:
            cloud = cloud[window[0], window[1]]
            narrow = _narrow_window(cloud, camera_pose, endpoint, params, pinhole,
                                    corners[:, 2].max())
            if narrow is not None:
                cloud = cloud[narrow]
    planar = np.ascontiguousarray(np.moveaxis(cloud, -1, 0).reshape(3, -1))
    # NaN pixels fail every comparison, so the crop drops them without a separate pass.
    cropped = planar[:, _crop_mask(planar, camera_pose, crop_lower, crop_upper)]
    if cropped.shape[1] == 0:
        reason = _no_finite_reason(planar.T) if not np.isfinite(planar).any() else \
            'no points in the crop region'
        return FabricObbResult(None, reason=reason)
    voxels = voxel_grid_planar(cropped, params.voxel_size)
    voxels_base = transform_points(camera_pose, voxels)
    # Outlier verdicts only where they matter: the voxels extraction keeps.
    candidates = fabric_mask(voxels_base, endpoint, params, obstacles)
    keep = radius_outlier_mask(voxels, params.outlier_radius, params.outlier_min_neighbors,
                               voxels[candidates], params.voxel_size)
    fabric = voxels_base[candidates][keep]
    fabric = fabric[attached_mask(fabric, endpoint, params)]
    return _finish(fabric, params, camera_pose, pinhole)


def _no_finite_reason(points: np.ndarray) -> str:
    """Say why a cloud (..., 3) has no finite point: all NaN (no return), or how many are inf."""
    infinite = int(np.isinf(points).any(axis=-1).sum())
    if not infinite:
        return 'all points NaN'
    return f'no finite point: {infinite} infinite, the others NaN'


def fabric_obb_naive(cloud: np.ndarray, camera_pose: np.ndarray, endpoint,
                     params: FabricObbParams = FabricObbParams(), obstacles=()) -> FabricObbResult:
    """Return the fabric OBB in the paper's order (the reference for `fabric_obb`).

    Open3D's voxel grid and radius outlier removal over the whole frame, then extraction and
    PCA.
    """
    cloud = np.asarray(cloud)
    problem = _check_cloud(cloud)
    if problem:
        return FabricObbResult(None, reason=problem)
    pinhole = fit_pinhole(cloud) if cloud.ndim == 3 else None
    raw = cloud.reshape(-1, 3)
    raw = raw[np.isfinite(raw).all(axis=1)]
    if len(raw) == 0:
        return FabricObbResult(None, reason=_no_finite_reason(cloud))
    voxels = voxel_grid_open3d(raw, params.voxel_size)
    voxels = radius_outlier_open3d(voxels, params.outlier_radius, params.outlier_min_neighbors)
    voxels = transform_points(camera_pose, voxels)
    fabric = voxels[fabric_mask(voxels, endpoint, params, obstacles)]
    fabric = fabric[attached_mask(fabric, endpoint, params)]
    return _finish(fabric, params, camera_pose, pinhole)
