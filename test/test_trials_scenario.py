"""Scenario files of `obb-fabric trials`: known keys load, unknown ones are named."""

import pytest

from obb_fabric.trials import Scenario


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
