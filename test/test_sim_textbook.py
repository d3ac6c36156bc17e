"""The twin's cloth physics ('v2') against textbook results (obb_fabric_sim.validation).

Tolerances are those of `obb-fabric bench sim`; the long runs (every fabric, both convergence
refinements) are marked slow and have a fast version here.
"""

import numpy as np
import pytest

from obb_fabric_sim import validation as V
from obb_fabric_sim.cloth import ClothSheet, physics_by_name
from obb_fabric_sim.fabrics import fabric_by_name

PHYSICS = 'v2'
PHYSICS_NAMES = ('v1', 'v2')


def test_hanging_chain_swing_in_vacuum():
    f = V.swing_frequency('A', PHYSICS, air=False, duration=2.5)
    assert f == pytest.approx(V.textbook_swing_frequency('A', PHYSICS, air=False), rel=0.02)
    assert V.textbook_swing_frequency('A', PHYSICS, air=False) == pytest.approx(0.955, abs=0.002)


@pytest.mark.parametrize('fabric, textbook', [('A', 0.381), ('B', 0.586)])
def test_swing_in_air_carries_the_added_mass(fabric, textbook):
    # The estimate: rho pi b / 4 = 0.26 kg/m^2 of air move with the sheet.
    assert V.textbook_swing_frequency(fabric, PHYSICS) == pytest.approx(textbook, abs=0.002)
    f = V.swing_frequency(fabric, PHYSICS, air=True, duration=4.5 if fabric == 'A' else 3.0)
    assert f == pytest.approx(textbook, rel=0.10)


def test_without_added_mass_the_swing_in_air_is_too_fast():
    # The old twin ('v1'): the air does not change the swing: what the added mass fixes.
    f = V.swing_frequency('A', 'v1', air=True, duration=2.5)
    assert f > 2.0 * V.textbook_swing_frequency('A', PHYSICS)


def test_steady_tilt_of_a_flat_plate():
    tilt = V.steady_tilt('A', PHYSICS)
    assert V.textbook_tilt('A') == pytest.approx(36.4, abs=0.1)
    assert tilt == pytest.approx(V.textbook_tilt('A'), rel=0.05)


def test_peirce_cantilever_converges_to_41_5_degrees():
    # The exact heavy elastica at l = 2c gives 41.49 deg: Peirce's ASTM D1388 angle.
    assert V.cantilever_droop('A', PHYSICS, cells=8, duration=2.0) == pytest.approx(41.5, rel=0.03)


def test_horizontal_clamp_holds_a_stiff_strip_nearly_straight():
    spec = fabric_by_name('B')
    sheet = ClothSheet(spec, np.zeros(3), physics=PHYSICS, hang_axis=(1.0, 0.0, 0.0), ny=8)
    assert np.allclose(sheet.x[1:, :, 2], 0.0)                       # horizontal at rest
    assert sheet.x[-1, 0, 0] == pytest.approx(spec.height - physics_by_name(PHYSICS).clamp_band)


def test_sag_at_rest_under_a_tenth_of_a_percent():
    assert abs(V.rest_sag('A', PHYSICS, duration=0.5)) < 1e-3
    assert V.rest_sag('A', 'v1', duration=0.5) > 3e-3                  # the old twin: 0.4 %


def test_energy_conserved_with_air_and_damping_off():
    assert abs(V.energy_loss_per_period('A', PHYSICS)) < 0.01


def test_clamp_band_is_metres_not_rows():
    spec = fabric_by_name('A')
    band = physics_by_name(PHYSICS).clamp_band
    for ny in (21, 40):
        sheet = ClothSheet(spec, np.zeros(3), physics=PHYSICS, ny=ny)
        assert V.free_hang(sheet) == pytest.approx(spec.height - band)


def test_edge_columns_bend_with_half_the_width():
    # A strip's droop does not depend on how many columns it has (rigidity per unit width).
    droops = [V.cantilever_droop('A', PHYSICS, cells=4, duration=1.5, nx=nx) for nx in (3, 15)]
    assert droops[0] == pytest.approx(droops[1], abs=0.3)
    old = [V.cantilever_droop('A', 'v1', cells=4, duration=1.5, nx=nx) for nx in (3, 15)]
    assert old[0] < old[1] - 2.0            # 'v1': the edges stiffen a narrow strip


def test_case1_clearance_converges_with_the_mesh_quick():
    base = V.case1_clearances('A', PHYSICS)
    nx, ny = V.refined_grid(PHYSICS)
    fine = V.case1_clearances('A', PHYSICS, nx=nx, ny=ny)
    assert np.abs(np.subtract(fine, base)).max() <= 1e-3


@pytest.mark.slow
@pytest.mark.parametrize('fabric', ['A', 'B'])
def test_case1_clearance_converges_with_mesh_and_time_step(fabric):
    runs = V.convergence(fabric, PHYSICS)
    base = np.array(runs.pop('default'))
    for variant, values in runs.items():
        assert np.abs(np.array(values) - base).max() <= 1e-3, variant


@pytest.mark.slow
def test_every_bench_check_within_tolerance():
    failed = [c for c in V.checks(PHYSICS, convergence_fabrics=()) if not c.ok]
    assert not failed


@pytest.mark.parametrize('fabric', ['A', 'B'])
def test_swing_along_case1_follows_the_rigid_hinged_plate(fabric):
    # The peak tilt along case 1 is the rigid hinged plate's (an ODE with the same added mass)
    # within 15 %, and the added mass roughly doubles it against the old twin's. Both peak
    # during the motion (A at 1.06 s, B at 0.86 s of 1.5 s), so the swing stops at the stop.
    from obb_fabric_sim.figures import swing_history
    rigid = V.rigid_plate_swing(fabric, PHYSICS)
    _, tilt, _ = swing_history(fabric, PHYSICS, rate=50.0, after=0.0)
    assert tilt.argmax() < len(tilt) - 1                  # a peak, not the window's end
    assert tilt.max() == pytest.approx(rigid['peak_tilt_deg'], rel=0.15)
    assert rigid['peak_tilt_deg'] > 1.6 * V.rigid_plate_swing(fabric, 'v1')['peak_tilt_deg']


def test_v2_draws_the_factors_at_its_calibrated_size():
    from obb_fabric_sim.cell import SimCell
    drawn = {p: SimCell('A', None, seed=5, camera=None, physics=p).variation for p in PHYSICS_NAMES}
    scale = physics_by_name(PHYSICS).factor_scale
    assert 0.0 < scale < 1.0
    np.testing.assert_allclose(drawn['v2'].attach_offset, scale * drawn['v1'].attach_offset)
    assert np.log(drawn['v2'].bending_factor) == pytest.approx(
        scale * np.log(drawn['v1'].bending_factor))
