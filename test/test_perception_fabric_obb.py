"""Fabric OBB (paper III-A): known sheets in, their OBB out; fast path == paper's order."""

import numpy as np
import pytest

from obb_fabric.cell_geometry import CLAMP_TOOL_OFFSET, CLAMP_TOOL_SIZE, PAPER_CASES, START
from obb_fabric.geometry import transform_points
from obb_fabric.obb import obb_corners_3d, obb_from_points
from obb_fabric_perception.cloud_filters import (
    radius_outlier_mask,
    radius_outlier_open3d,
    voxel_grid,
    voxel_grid_open3d,
)
from obb_fabric_perception.fabric_obb import (
    FabricObbParams,
    extraction_region,
    fabric_mask,
    fabric_obb,
    fabric_obb_naive,
)
from obb_fabric_perception.synthetic_scene import (
    SheetPose,
    half_resolution_camera,
    obstacle_box,
)

CAMERA = half_resolution_camera()
POSE = CAMERA.pose_array()
PARAMS = FabricObbParams()


def expected_obb(sheet: SheetPose) -> np.ndarray:
    """OBB of the dense true sheet less the dilated clamp box, as extraction sees it."""
    points = sheet.surface(401, 281).reshape(-1, 3)
    center = np.asarray(sheet.endpoint) + CLAMP_TOOL_OFFSET
    half = 0.5 * CLAMP_TOOL_SIZE + PARAMS.clamp_margin
    inside = np.all(np.abs(points - center) <= half, axis=1)
    return obb_from_points(points[~inside])


def visible_obb(sheet: SheetPose, obstacle=None) -> np.ndarray:
    """OBB of the sheet's visible part: the noise-free hits in its region, not filtered."""
    cloud = half_resolution_camera(noise=0.0).render(sheet, obstacle)
    points = transform_points(POSE, cloud.reshape(-1, 3))
    boxes = [obstacle] if obstacle else []
    return obb_from_points(points[fabric_mask(points, sheet.endpoint, PARAMS, boxes)])


def sorted_rows(points):
    return points[np.lexsort(points.T)]


def test_obb_of_a_known_box_follows_eqs_1_to_6():
    # A 0.4 x 0.28 x 0.01 box of points whose long axis points down-and-towards -x.
    rng = np.random.default_rng(0)
    tilt = np.radians(30.0)
    long_axis = np.array([np.sin(tilt), 0.0, -np.cos(tilt)])
    thin_axis = np.array([np.cos(tilt), 0.0, np.sin(tilt)])
    u = rng.uniform(-0.5, 0.5, (20000, 3)) * [0.4, 0.28, 0.01]
    center = np.array([0.3, 0.45, -1.25])
    points = center + u[:, :1] * long_axis + u[:, 1:2] * [0.0, 1.0, 0.0] + u[:, 2:] * thin_axis
    state = obb_from_points(points)
    # The first axis signed z > 0 is -long_axis: theta = atan2(cos, -sin) = pi/2 + tilt.
    assert state[6] == pytest.approx(np.pi / 2 + tilt, abs=1e-3)
    np.testing.assert_allclose(state[:3], center, atol=2e-3)
    np.testing.assert_allclose(state[3:6], [0.4, 0.28, 0.01], atol=2e-3)
    # Every point inside the box (eqs 3-5 cover P_f exactly).
    corners = obb_corners_3d(state)
    assert np.all(points.min(0) >= corners.min(0) - 1e-9)


def test_voxel_grid_and_radius_filter_match_open3d():
    rng = np.random.default_rng(1)
    points = rng.normal(0.0, 0.05, (20000, 3)).astype(np.float32)
    ours, theirs = voxel_grid(points, 0.005), voxel_grid_open3d(points, 0.005)
    assert len(ours) == len(theirs)
    np.testing.assert_allclose(sorted_rows(ours), sorted_rows(theirs), atol=1e-12)
    for radius, cells in ((0.012, None), (0.018, 0.005)):
        # With the voxel size given (radius > 2 voxel diagonals), most verdicts come from the
        # occupied cells around each voxel: the same verdicts.
        kept = ours[radius_outlier_mask(ours, radius, 6, voxel_size=cells)]
        reference = radius_outlier_open3d(ours, radius, 6)
        assert 0 < len(kept) < len(ours)
        np.testing.assert_allclose(sorted_rows(kept), sorted_rows(reference), atol=1e-12)


@pytest.mark.parametrize('tilt_deg, bow', [(0.0, 0.0), (25.0, 0.0), (-20.0, 0.0), (20.0, 0.02),
                                           (10.0, -0.015)])
def test_known_sheet_gives_its_obb(tilt_deg, bow):
    sheet = SheetPose(tilt=np.radians(tilt_deg), bow=bow)
    cloud = CAMERA.render(sheet, seed=3)
    result = fabric_obb(cloud, POSE, START, PARAMS)
    assert result.state is not None, result.reason
    assert not result.partial, result.partial_reasons
    # Against the visible sheet: voxel centroids sit up to half a voxel inside its edges.
    visible = visible_obb(sheet)
    np.testing.assert_allclose(result.state[:3], visible[:3], atol=3e-3)
    np.testing.assert_allclose(result.state[3:6], visible[3:6], atol=5e-3)
    assert np.degrees(abs(result.state[6] - visible[6])) < 0.5
    # Against the whole sheet: the clamp tool may hide its top from the camera.
    truth = expected_obb(sheet)
    assert result.state[6] == pytest.approx(truth[6], abs=np.radians(1.0))
    assert result.state[6] == pytest.approx(np.pi / 2 + np.radians(tilt_deg), abs=np.radians(1.5))
    assert truth[3] - 0.025 < result.state[3] < truth[3] + 2e-3
    assert result.state[4] == pytest.approx(sheet.width, abs=8e-3)
    assert result.point_count == len(result.points) > PARAMS.partial_min_points


def test_noise_and_dropouts_keep_the_obb():
    sheet = SheetPose(tilt=np.radians(15.0))
    # The worst structured-light noise of the cell (0.5 mm), 5 % dropouts, flying pixels.
    noisy = half_resolution_camera(noise=0.0005)
    cloud = noisy.render(sheet, seed=5)
    drop = np.random.default_rng(5).random(cloud.shape[:2]) < 0.05
    cloud[drop] = np.nan
    outliers = np.random.default_rng(6).random(cloud.shape[:2]) < 0.002
    cloud[outliers] *= 0.9       # flying pixels in front of the sheet
    result = fabric_obb(cloud, POSE, START, PARAMS)
    visible = visible_obb(sheet)
    np.testing.assert_allclose(result.state[:3], visible[:3], atol=4e-3)
    np.testing.assert_allclose(result.state[3:5], visible[3:5], atol=8e-3)
    assert np.degrees(abs(result.state[6] - visible[6])) < 1.0


def test_cropped_path_equals_the_papers_order_with_an_obstacle_in_view():
    case = PAPER_CASES[0]
    box = obstacle_box(case)
    sheet = SheetPose(endpoint=tuple(START + [-0.05, 0.0, 0.05]), tilt=np.radians(30.0),
                      bow=0.01)
    cloud = CAMERA.render(sheet, box, seed=7)
    fast = fabric_obb(cloud, POSE, sheet.endpoint, PARAMS, [box])
    naive = fabric_obb_naive(cloud, POSE, sheet.endpoint, PARAMS, [box])
    assert fast.state is not None and naive.state is not None
    assert fast.point_count == naive.point_count
    np.testing.assert_allclose(fast.state, naive.state, atol=1e-9)
    np.testing.assert_allclose(sorted_rows(fast.points), sorted_rows(naive.points), atol=1e-9)
    # Not cut out, the obstacle stays out while it is not connected to the fabric; without
    # the connection test its top would join the fabric.
    assert fabric_obb(cloud, POSE, sheet.endpoint, PARAMS).point_count == fast.point_count
    unconnected = FabricObbParams(connect_distance=0.0)
    assert fabric_obb(cloud, POSE, sheet.endpoint, unconnected).point_count > fast.point_count


def test_unorganized_cloud_gives_the_same_obb():
    sheet = SheetPose(tilt=np.radians(20.0))
    cloud = CAMERA.render(sheet, seed=2)
    organized = fabric_obb(cloud, POSE, START, PARAMS)
    flat = fabric_obb(cloud.reshape(-1, 3), POSE, START, PARAMS)
    np.testing.assert_allclose(organized.state, flat.state, atol=1e-9)


def test_fabric_leaving_the_image_is_partial():
    # Keep the image columns up to the middle of the sheet's: the border cuts the sheet.
    sheet = SheetPose()
    cloud = CAMERA.render(sheet)
    points = transform_points(POSE, cloud.reshape(-1, 3))
    columns = np.nonzero(fabric_mask(points, START, PARAMS).reshape(cloud.shape[:2]).any(0))[0]
    cut = cloud[:, :int(columns.mean())]
    result = fabric_obb(cut, POSE, START, PARAMS)
    assert result.state is not None and result.partial
    assert 'the box leaves the image' in result.partial_reasons
    assert not fabric_obb(cloud, POSE, START, PARAMS).partial


def test_fabric_beyond_the_working_range_is_partial():
    sheet = SheetPose()
    cloud = CAMERA.render(sheet)
    depth_middle = np.nanmedian(cloud[..., 2][fabric_mask(
        transform_points(POSE, cloud.reshape(-1, 3)), START, PARAMS).reshape(cloud.shape[:2])])
    cloud[cloud[..., 2] > depth_middle] = np.nan           # what a working range would do
    params = FabricObbParams(max_range=float(depth_middle))
    result = fabric_obb(cloud, POSE, START, params)
    assert result.partial
    assert any('far end of the working range' in r for r in result.partial_reasons)


def test_occluded_lower_part_is_partial():
    sheet = SheetPose()
    cloud = CAMERA.render(sheet)
    lower, _ = extraction_region(START, PARAMS)
    points_z = (cloud @ POSE[:3, :3].T + POSE[:3, 3])[..., 2]
    cloud[points_z < -1.2] = np.nan           # lower two thirds missing
    result = fabric_obb(cloud, POSE, START, PARAMS)
    assert result.state is not None and result.partial
    assert lower[2] < -1.2


@pytest.mark.parametrize('cloud, reason', [
    (np.empty((0, 3), np.float32), 'empty'),
    (np.full((40, 50, 3), np.nan, np.float32), 'NaN'),
    (np.zeros((5, 2), np.float32), 'shape'),
])
def test_bad_clouds_give_no_obb_and_a_reason(cloud, reason):
    for pipeline in (fabric_obb, fabric_obb_naive):
        result = pipeline(cloud, POSE, START, PARAMS)
        assert result.state is None and reason in result.reason


def test_no_fabric_in_the_crop_gives_no_obb():
    cloud = CAMERA.render(None, obstacle_box(PAPER_CASES[0]))
    # The endpoint far from anything the camera sees but the floor and wall.
    result = fabric_obb(cloud, POSE, START + [0.0, 0.0, 0.5], PARAMS)
    assert result.state is None and 'no fabric' in result.reason
