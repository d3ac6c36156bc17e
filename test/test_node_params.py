"""Each node's config/<node>.yaml equals its parameters' dataclass, and overrides are checked."""

import dataclasses

import pytest
import yaml

from obb_fabric.paths import config_dir
from obb_fabric_app.node_params import (
    NODE_PARAMS,
    check_overrides,
    params_class,
    yaml_defaults_match,
)

NODES = ['transport_planner', 'fabric_predictor', 'denso_bridge', 'sim_cell', 'bag_player']


@pytest.mark.parametrize('node', sorted(n for n in NODE_PARAMS
                                         if (config_dir() / f'{n}.yaml').is_file()))
def test_every_yaml_value_is_a_parameter_at_its_default(node):
    values = yaml.safe_load((config_dir() / f'{node}.yaml').read_text())[node]['ros__parameters']
    assert yaml_defaults_match(node, values) == []


@pytest.mark.parametrize('node', sorted(NODE_PARAMS))
def test_every_parameter_has_a_description(node):
    assert all(f.metadata['description'] for f in dataclasses.fields(params_class(node)))


def test_a_yaml_may_leave_a_parameter_out_but_not_name_an_unknown_one():
    assert yaml_defaults_match('bag_player', {'rate': 1.0}) == []
    assert yaml_defaults_match('bag_player', {'rate': 2.0, 'speed': 1}) == [
        'speed: not a parameter', 'rate: YAML 2.0, default 1.0']


def test_every_node_with_a_yaml_has_a_dataclass():
    with_yaml = {p.stem for p in config_dir().glob('*.yaml')}
    assert {'transport_planner', 'fabric_predictor', 'denso_bridge', 'endpoint_adapter',
            'sim_cell', 'motion_monitor', 'fabric_perception', 'obstacle_detector'} <= \
        with_yaml & set(NODE_PARAMS)


def test_good_overrides_pass():
    check_overrides(['transport_planner:search:=paper', 'fabric_predictor:threads:=2',
                     'denso_bridge:cycle_timeout:=5.0', 'transport_planner:use_sim_time:=true',
                     'sim_cell:gust_direction:=[0.0, 1.0, 0.0]'], NODES)


@pytest.mark.parametrize('item, words', [
    ('transport_planner:serch:=paper', "'serch' is not a parameter"),
    ('transport_planner:search:=grid', 'parameter search: one of scene, paper'),
    ('fabric_predictor:threads:=0', r'parameter threads: 0 outside \[1, 64\] count'),
    ('denso_bridge:controller:=serial:COM1', 'parameter controller'),
    ('planner:search:=paper', "no node 'planner' in this graph"),
    ('transport_planner:search=paper', 'expected NODE:PARAM:=VALUE'),
    ('bag_player:rate:=-1', 'parameter rate'),
])
def test_bad_overrides_are_named(item, words):
    with pytest.raises(ValueError, match=words):
        check_overrides([item], NODES)


def test_bringup_refuses_a_bad_override_before_any_node_starts(capsys):
    from obb_fabric_app.cli import main
    assert main(['bringup', '--sim', '-p', 'transport_planner:prune:=maybe']) == 1
    assert 'parameter prune: a bool' in capsys.readouterr().err
