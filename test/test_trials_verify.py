"""Smoke version of the calibrated margin's verification (config/scenarios/verify_calibrated.yaml).

The full run (1,000 executions per margin) is the documented command in docs/results.md; this
runs one of its held-out scenes twice per margin (0, the paper's 2-sigma rule, calibrated) on the
cheaper 'v1' twin: the margins, their sources, the bound, one survey and no execution run twice.
"""

import dataclasses

import pytest

from obb_fabric.cell_geometry import CLEARANCE_THRESHOLD
from obb_fabric.paths import config_dir, models_dir
from obb_fabric_app import trials
from obb_fabric_app.trials import Scenario, observe_at_rest, run_scenario
from obb_fabric_planner import risk


def test_the_shipped_model_has_its_calibration():
    data = risk.load_calibration(risk.calibration_path(models_dir() / 'obb_transformer.pt'))
    assert data['n'] >= risk.conformal_rank(data['n'], data['alpha'])
    assert data['card']['command'].startswith('obb-fabric calibrate fit')


def test_verification_smoke_calibrated_against_two_sigma(monkeypatch):
    scenario = Scenario.load(config_dir() / 'scenarios' / 'verify_calibrated.yaml')
    assert len(scenario.cases) >= 20 and scenario.trials * len(scenario.cases) >= 1000
    # The machinery on the cheaper 'v1' twin (CI's budget); the figures are the full run's.
    scenario = dataclasses.replace(scenario, cases=scenario.cases[:1], trials=2, physics='v1')
    surveys = []

    def observe(*args):
        surveys.append(args)
        return observe_at_rest(*args)

    monkeypatch.setattr(trials, 'observe_at_rest', observe)
    lines = []
    report = run_scenario(scenario, progress=lines.append, workers=2)
    assert len(surveys) == 1        # one survey of the scene for its three margins
    assert report['physics'] == 'v1'
    paths = {tuple(r['control']) for r in report['results'] if r['planned']}
    assert report['twin_executions'] == 2 * len(paths)    # a plan two margins share runs once
    zero, auto, calibrated = report['summary']
    # The shipped calibration's margin, or the configured d*_min when it was fitted for another
    # checkpoint than the shipped one (a retrained model shipped before its calibration).
    margin, source = risk.resolve_margin(models_dir() / 'obb_transformer.pt', 'calibrated',
                                         CLEARANCE_THRESHOLD)
    assert calibrated['margin'] == pytest.approx(margin)
    assert calibrated['source'] == source
    assert auto['source'].startswith('auto')
    for row in (zero, auto, calibrated):
        if row['executions']:
            assert row['upper_95'] == pytest.approx(
                risk.clopper_pearson_upper(row['collisions'], row['executions']))
