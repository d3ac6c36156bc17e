"""Obstacle top-surface detection (paper V-C3) on synthetic frames of Table III's boxes."""

import numpy as np
import pytest

from obb_fabric.cell_geometry import PAPER_CASES
from obb_fabric_perception.obstacle import (
    DetectedObstacle,
    LatchedDetection,
    ObstacleParams,
    average_obstacles,
    detect_obstacles,
)
from obb_fabric_perception.synthetic_scene import (
    SheetPose,
    half_resolution_camera,
    obstacle_box,
)

CAMERA = half_resolution_camera()
POSE = CAMERA.pose_array()
PARAMS = ObstacleParams()


@pytest.mark.parametrize('with_fabric', [False, True], ids=['alone', 'behind_fabric'])
@pytest.mark.parametrize('case', [PAPER_CASES[0], PAPER_CASES[2]], ids=lambda c: c.name)
def test_table_iii_obstacle_is_found(case, with_fabric):
    box = obstacle_box(case)
    cloud = CAMERA.render(SheetPose() if with_fabric else None, box)
    found = detect_obstacles(cloud, POSE, PARAMS)
    assert len(found) == 1
    top = found[0]
    # z_max from the plane's median height; the bounds from the top's edges, and where the
    # fabric hides part of the top, from the box's side faces (never from the fabric's plane).
    assert top.z_max == pytest.approx(case.z_max, abs=1e-3)
    assert top.x_min == pytest.approx(case.x_min, abs=3e-3)
    assert top.x_max == pytest.approx(case.x_max, abs=3e-3)
    assert top.y_min == pytest.approx(box[0][1], abs=3e-3)
    assert top.y_max == pytest.approx(box[1][1], abs=3e-3)
    np.testing.assert_allclose(top.min_corner(), [top.x_min, top.y_min, PARAMS.floor_z])
    np.testing.assert_allclose(top.max_corner(), [top.x_max, top.y_max, top.z_max])


def test_no_obstacle_no_detection():
    assert detect_obstacles(CAMERA.render(SheetPose()), POSE, PARAMS) == []
    assert detect_obstacles(np.empty((0, 3)), POSE, PARAMS) == []
    assert detect_obstacles(np.full((20, 30, 3), np.nan), POSE, PARAMS) == []


def test_average_takes_the_median_and_drops_spurious_detections():
    def box(x_min, z_max=-1.348):
        return DetectedObstacle(x_min, x_min + 0.2, 0.35, 0.55, z_max, -2.3, 500)
    frames = [[box(0.170)], [box(0.172), box(-0.5)], [box(0.180, -1.350)]]
    (averaged,) = average_obstacles(frames)
    assert averaged.x_min == pytest.approx(0.172)
    assert averaged.z_max == pytest.approx(-1.348)


def test_a_latched_detection_publishes_the_median_once_found_and_an_empty_result_once():
    box = DetectedObstacle(0.1, 0.3, -0.1, 0.1, -1.35, -2.3, 500)
    moved = DetectedObstacle(0.1, 0.32, -0.1, 0.1, -1.35, -2.3, 700)
    retrying = LatchedDetection(frames=2, retry=True)
    assert retrying.add([]) is None                        # collecting
    assert retrying.add([]) == ([], True)                  # nothing found: published once
    assert not retrying.done
    assert retrying.add([]) is None and retrying.add([]) == ([], False)   # not again
    assert retrying.add([box]) is None
    obstacles, publish = retrying.add([moved])
    assert publish and retrying.done and len(obstacles) == 1
    assert obstacles[0].x_max == pytest.approx(0.31) and obstacles[0].point_count == 600
    retrying.reset()
    assert not retrying.done and retrying.add([box]) is None
    once = LatchedDetection(frames=1, retry=False)
    assert once.add([]) == ([], True) and once.done        # no retry: an empty result ends it


def test_two_boxes_stay_two_where_the_lower_ones_face_lies_beside_the_taller_top():
    # The main job's two boxes in the twin's camera: the lower box's front face lies within
    # side_max_gap of the taller top and far below it; it once widened that top to x 375 mm.
    from obb_fabric_perception.offline import default_camera_pose
    from obb_fabric_sim.cell import SimCell
    boxes = [(-0.05, 0.10, -1.35), (0.17, 0.38, -1.40)]
    cell = SimCell('A', [','.join(map(str, box)) for box in boxes], seed=0)
    found = detect_obstacles(cell.render_cloud(), default_camera_pose(), PARAMS)
    assert len(found) == 2
    for top, (x_min, x_max, z_max) in zip(found, boxes, strict=True):
        assert top.x_min == pytest.approx(x_min, abs=3e-3)
        assert top.x_max == pytest.approx(x_max, abs=3e-3)
        assert top.z_max == pytest.approx(z_max, abs=1e-3)
