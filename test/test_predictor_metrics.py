import numpy as np
import pytest

from obb_fabric_predictor.metrics import coverage_rate, displacement_error, iou_xz, summarize

# Upright box (theta = pi/2: e_f^x = +z, e_f^z = +x): 0.4 m tall (z), 0.28 m wide (y),
# 0.1 m deep (x), centred at the origin.
BOX = np.array([0.0, 0.0, 0.0, 0.4, 0.28, 0.1, np.pi / 2])


def shifted(dx=0.0, dz=0.0, theta=np.pi / 2):
    s = BOX.copy()
    s[0] += dx
    s[2] += dz
    s[6] = theta
    return s


def test_displacement_is_center_distance():
    assert displacement_error(shifted(0.003, 0.004), BOX) == pytest.approx(0.005)


def test_iou_of_hand_computed_overlaps():
    assert iou_xz(BOX, BOX) == pytest.approx(1.0)
    # Shift by half the depth along x: intersection 0.05 x 0.4, union 2 * 0.04 - 0.02.
    assert iou_xz(shifted(dx=0.05), BOX) == pytest.approx(0.02 / 0.06)
    assert iou_xz(shifted(dx=0.2), BOX) == pytest.approx(0.0)
    # A square turned by 45 degrees about its center against itself upright: the octagon
    # of side-length ratio gives IoU = (2 sqrt 2 - 2) / (4 - 2 sqrt 2) * ... computed directly.
    square = np.array([0, 0, 0, 1.0, 0.28, 1.0, np.pi / 2])
    turned = square.copy()
    turned[6] = np.pi / 4
    octagon = 2 * (np.sqrt(2) - 1)  # area of the regular octagon inscribed in the unit square
    assert iou_xz(turned, square) == pytest.approx(octagon / (2 - octagon))


def test_iou_broadcasts():
    out = iou_xz(np.stack([BOX, shifted(dx=0.05)])[None], BOX)
    assert out.shape == (1, 2)
    np.testing.assert_allclose(out[0], [1.0, 1 / 3])


def test_coverage_counts_points_inside_the_3d_box_ignoring_nan():
    points = np.array([[0.0, 0.0, 0.0], [0.04, 0.1, 0.19], [0.06, 0.0, 0.0],
                       [0.0, 0.15, 0.0], [np.nan, np.nan, np.nan]])
    assert coverage_rate(BOX, points) == pytest.approx(2 / 4)
    # Tilting the box lets the off-axis point out too.
    assert coverage_rate(shifted(theta=np.pi / 2 + 0.5), points) == pytest.approx(1 / 4)


def test_summarize_averages_and_finals():
    obs = np.tile(BOX, (2, 3, 1))
    pred = obs.copy()
    pred[0, :, 0] += [0.0, 0.01, 0.02]
    points = np.zeros((2, 3, 1, 3))
    m = summarize(pred, obs, points)
    assert m['ADE_mm'] == pytest.approx(1000 * 0.03 / 6)
    assert m['FDE_mm'] == pytest.approx(10.0)
    assert m['FIOU'] == pytest.approx((iou_xz(shifted(dx=0.02), BOX) + 1) / 2)
    assert m['APCCR'] == pytest.approx(1.0)
    assert m['steps'] == 6 and m['sequences'] == 2
