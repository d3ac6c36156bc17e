"""Scenario files of `obb-fabric trials`: known keys load, unknown ones are named."""

import pytest

from obb_fabric_app.trials import Scenario


def test_a_scenario_file_sets_its_fields(tmp_path):
    path = tmp_path / 's.yaml'
    path.write_text('cases: [case2, fig10]\nprecision: bfloat16\nmargins: [0.0, auto]\n')
    scenario = Scenario.load(path)
    assert scenario.cases == ('case2', 'fig10') and scenario.margins == (0.0, 'auto')
    assert scenario.precision == 'bfloat16' and scenario.trials == Scenario().trials


def test_an_unknown_key_is_named(tmp_path):
    path = tmp_path / 's.yaml'
    path.write_text('cases: [case1]\nmargin: 0.02\n')
    with pytest.raises(ValueError, match=r"unknown scenario keys \['margin'\]"):
        Scenario.load(path)


def test_a_case_may_hold_several_obstacles(tmp_path):
    from obb_fabric_app.trials import case_name, case_obstacles
    path = tmp_path / 's.yaml'
    path.write_text("cases: [case1, ['0.18,0.30,-1.345', '-0.10,0.0,-1.335']]\n"
                    'search: paper\non_no_safe_candidate: fail\n')
    scenario = Scenario.load(path)
    assert scenario.search == 'paper' and scenario.on_no_safe_candidate == 'fail'
    single, pair = scenario.cases
    assert [o.name for o in case_obstacles(single)] == ['case1']
    obstacles = case_obstacles(pair)
    assert [(o.x_min, o.x_max, o.z_max) for o in obstacles] == [(0.18, 0.30, -1.345),
                                                                 (-0.10, 0.0, -1.335)]
    assert case_name(pair) == '0.18,0.30,-1.345 + -0.10,0.0,-1.335'


def test_the_shipped_placements_cover_the_path():
    from obb_fabric.paths import config_dir
    from obb_fabric_app.trials import case_obstacles
    scenario = Scenario.load(config_dir() / 'scenarios' / 'placements.yaml')
    obstacles = [case_obstacles(c) for c in scenario.cases]
    assert len(obstacles) >= 10 and scenario.trials * len(obstacles) >= 200
    assert any(len(o) == 2 for o in obstacles)
    centres = [(b.x_min + b.x_max) / 2 for o in obstacles for b in o]
    assert min(centres) < -0.05 and max(centres) > 0.2      # near the goal and the start


def test_a_scenario_names_the_twin_physics_or_gets_a_clear_error(tmp_path):
    from obb_fabric_app.trials import run_scenario
    path = tmp_path / 's.yaml'
    path.write_text('physics: v1\ncases: [case1]\n')
    assert Scenario.load(path).physics == 'v1'
    with pytest.raises(ValueError, match="unknown twin physics 'v9'"):
        run_scenario(Scenario(physics='v9'), progress=None)
    with pytest.raises(ValueError, match='not supported with the monitor'):
        run_scenario(Scenario(physics='v2', monitor=True), progress=None)


def test_trials_runs_a_slice_of_the_cases_or_says_why_not(capsys):
    from obb_fabric.paths import config_dir
    from obb_fabric_app.cli import main
    verify = str(config_dir() / 'scenarios' / 'verify_calibrated.yaml')
    assert main(['trials', '--scenario', verify, '--cases', '20:99']) == 1
    assert 'the scenario has 25 cases' in capsys.readouterr().err
    assert main(['trials', '--scenario', verify, '--cases', 'all']) == 1
    assert 'expected FIRST:END' in capsys.readouterr().err
