"""The mass-spring-damper sheet: its rest state, its energy, the predictor and the fit."""

import json

import numpy as np
import pytest

from obb_fabric.cell_geometry import FABRIC_ATTACH_OFFSET, START
from obb_fabric_predictor.baselines import at_rest_observation, cloud_boxes
from obb_fabric_predictor.msd import (
    GRAVITY,
    SEARCH_RANGES,
    SHEET_SIZE,
    MsdParams,
    MsdPredictor,
    MsdSheet,
    fit_msd,
    load_msd,
    save_params,
)
from obb_fabric_predictor.registry import load_predictor
from obb_fabric_predictor.rollout import CAMERA_PERIOD
from obb_fabric_predictor.synthetic import synthetic_dataset

ATTACH = (START + FABRIC_ATTACH_OFFSET)[None]


def _free_forces(sheet):
    """Net force on every node but the clamped row [N]."""
    force = sheet.incidence @ sheet.spring_forces() + sheet.mass * GRAVITY - sheet.b * sheet.v
    return force[:, sheet.nx:]


def test_rest_state_hangs_straight_and_in_equilibrium():
    sheet = MsdSheet(MsdParams(), ATTACH)
    sheet.settle(ATTACH)
    weight = float(sheet.mass[0, 0, 0] * 9.81)
    # Springs balance gravity at every free node, to a small share of one node's weight.
    assert np.abs(_free_forces(sheet)).max() < 0.02 * weight
    assert np.all(sheet.v == 0)
    # It hangs in the y-z plane under the attach point, stretched a little by its weight.
    np.testing.assert_allclose(sheet.x[0, :, 0], ATTACH[0, 0], atol=1e-9)
    box = cloud_boxes(sheet.x)[0]
    np.testing.assert_allclose(box[6], np.pi / 2, atol=1e-6)
    np.testing.assert_allclose(box[4], SHEET_SIZE[0], atol=1e-3)
    assert SHEET_SIZE[1] < box[3] < SHEET_SIZE[1] + 0.05
    np.testing.assert_allclose(box[:2], ATTACH[0, :2], atol=1e-6)


def _swinging(params, seconds=1.0, refine=8):
    """Push a settled sheet's free nodes sideways and let go.

    Returns the energy after every step, the sheet, and the kinetic energy given [J].

    The step is 1/refine of the predictor's: semi-implicit Euler conserves a nearby energy, off
    the true one by O(omega dt) in the stiff stretching modes the swing excites.
    """
    sheet = MsdSheet(params, ATTACH)
    sheet.settle(ATTACH)
    depth = -(sheet.rest[:, 2])                       # 0 at the clamp, down to the height
    sheet.v[0, :, 0] = 1.5 * depth / depth.max()      # a swing towards +x [m/s]
    sheet.v[0, :sheet.nx] = 0.0
    kinetic = 0.5 * sheet.mass[0, 0, 0] * np.sum(sheet.v**2)
    dt = sheet.max_dt / refine
    energies = [sheet.energy()[0]]
    for _ in range(int(seconds / dt)):
        sheet.step(ATTACH, dt)
        energies.append(sheet.energy()[0])
    return np.array(energies), sheet, kinetic


def test_energy_is_conserved_without_damping_and_drag():
    coarse, _, _ = _swinging(MsdParams(damping=0.0, drag=0.0), refine=8)
    fine, sheet, kinetic = _swinging(MsdParams(damping=0.0, drag=0.0), refine=16)
    assert np.ptp(fine) < 0.002 * kinetic
    assert np.ptp(fine) < 0.6 * np.ptp(coarse)     # the integrator's first-order error
    assert np.abs(sheet.x[0, :, 0] - ATTACH[0, 0]).max() > 0.02   # it did swing


def test_damping_and_drag_only_remove_energy():
    energies, _, kinetic = _swinging(MsdParams(damping=2e-4, drag=0.5))
    lost = energies[0] - energies[-1]
    assert 0.9 * kinetic < lost < kinetic            # most of the swing, nothing from the rest
    # Never gains more than the integrator's small oscillation between steps.
    assert np.diff(energies).max() < 0.01 * lost


def test_predictor_at_rest_keeps_the_observed_box_and_follows_a_translation():
    observed_s, observed_pv = at_rest_observation(START)
    future = np.tile(np.concatenate([START, np.zeros(3)]), (2, 6, 1))
    future[1, :, 1] += 0.01 * np.arange(1, 7)      # slow sideways drift along y (in its plane)
    future[1, :, 4] = 0.01 / CAMERA_PERIOD
    boxes = MsdPredictor().rollout(observed_s, observed_pv, future)
    assert boxes.shape == (2, 6, 7)
    np.testing.assert_allclose(boxes[0], np.tile(observed_s[-1], (6, 1)), atol=2e-4)
    shift = boxes[1, :, 1] - boxes[0, :, 1]    # carried along, lagging by under 10 mm
    np.testing.assert_allclose(shift, 0.01 * np.arange(1, 7), atol=0.01)
    assert np.all(np.diff(shift) > 0)


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match='k_bend'):
        MsdSheet(MsdParams(k_bend=-1.0), ATTACH)
    with pytest.raises(ValueError, match='mass_scale'):
        MsdSheet(MsdParams(mass_scale=0.0), ATTACH)


def test_fit_is_seeded_beats_its_start_and_loads_as_a_predictor(tmp_path):
    dataset = synthetic_dataset(6, seed=3, val_fraction=0.0, test_fraction=0.0)
    first, history = fit_msd(dataset, trajectories=2, population=4, generations=2, seed=5,
                             progress=None)
    again, _ = fit_msd(dataset, trajectories=2, population=4, generations=2, seed=5,
                       progress=None)
    assert first == again
    assert len(history) == 8
    default_score = history[0][1]   # generation 0 starts from the defaults
    assert min(h[1] for h in history) <= default_score
    for _, _, params in history:    # every set searched lies inside the documented ranges
        for name, value in params.items():
            low, high = SEARCH_RANGES[name]
            assert low * (1 - 1e-9) <= value <= high * (1 + 1e-9), (name, value)
    seeded, history = fit_msd(dataset, trajectories=2, population=4, generations=1, seed=5,
                              progress=None, init=first)    # an earlier fit joins generation 0
    assert history[1][2] == pytest.approx(first.to_dict(), rel=1e-12)
    assert min(h[1] for h in history) == pytest.approx(history[1][1])
    path = save_params(tmp_path / 'msd.json', first, {'command': 'test'})
    assert json.loads(path.read_text())['params'] == first.to_dict()
    predictor = load_predictor(f'msd:{path}')
    assert predictor.params == first
    with pytest.raises(FileNotFoundError):
        load_msd(tmp_path / 'missing.json')


def test_the_shipped_fit_loads_by_name_in_evaluate_plan_and_trials():
    from obb_fabric_app.trials import _resolve
    from obb_fabric_predictor.msd import PARAM_NAMES, shipped_params
    from obb_fabric_predictor.registry import resolve_model
    assert resolve_model('msd') == 'msd' and _resolve('msd') == 'msd'
    predictor = load_predictor('msd')
    assert isinstance(predictor, MsdPredictor)
    fitted = json.loads(shipped_params().read_text())
    assert set(fitted['params']) == set(PARAM_NAMES)
    assert predictor.params == MsdParams(**fitted['params'])
