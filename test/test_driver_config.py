"""The bridge's parameters: one dataclass, the node declares from it, the YAML file matches it."""

import dataclasses

import pytest
import yaml

from obb_fabric.parameters import describe, from_values, ros_specs
from obb_fabric.paths import config_dir
from obb_fabric_driver.bridge_params import CELL_STREAM_MODE, BridgeParams
from obb_fabric_driver.cycle_clock import CYCLE_S
from obb_fabric_driver.streaming import SessionConfig
from obb_fabric_driver.trajectory_check import MotionLimits


def yaml_values():
    return yaml.safe_load((config_dir() / 'denso_bridge.yaml').read_text())[
        'denso_bridge']['ros__parameters']


def test_the_yaml_file_holds_every_parameter_at_its_default():
    values = yaml_values()
    specs = ros_specs(BridgeParams)
    assert set(values) == set(specs)
    for name, (default, _) in specs.items():
        assert values[name] == pytest.approx(default), name
    assert from_values(BridgeParams, values) == BridgeParams()


def test_every_parameter_has_a_description_and_numbers_have_units_and_ranges():
    for f in dataclasses.fields(BridgeParams):
        assert f.metadata['description'], f.name
        if isinstance(f.default, (int, float, tuple)) and not isinstance(f.default, bool):
            assert f.metadata['unit'], f.name
            assert f.metadata['unit'] in describe(f)
        if isinstance(f.default, (int, float)) and not isinstance(f.default, bool):
            assert f.metadata['low'] is not None and f.metadata['high'] is not None, f.name


def test_the_defaults_are_those_of_the_algorithms():
    params = BridgeParams()
    assert params.cycle_period == CYCLE_S == SessionConfig().cycle_s
    # Every default is the algorithms' but the stream mode: a cell's bridge streams buffered,
    # the library (and the twin's lockstep) synchronously.
    assert params.session_config() == SessionConfig(stream_mode=CELL_STREAM_MODE)
    assert CELL_STREAM_MODE == 'buffered' and SessionConfig().stream_mode == 'sync'
    assert params.motion_limits() == MotionLimits()


@pytest.mark.parametrize('name, value, says', [
    ('buffer_lead', 0, 'outside [1, 9] count'),
    ('cycle_period', 0.5, 'outside'),
    ('max_speed', float('nan'), 'outside'),
    ('retries', 2.5, 'an integer'),
    ('stream_mode', 'fast', 'one of sync, buffered'),
    ('controller', 'http:1.2.3.4', 'parameter controller'),
    ('stream_connection', 'udp:10.0.0.1:notaport', 'parameter stream_connection'),
    ('workspace_min', (0.0, 1.0), '3 finite numbers [m]'),
    ('dry_run', 'yes', 'a bool'),
])
def test_a_bad_value_is_refused_naming_the_parameter(name, value, says):
    with pytest.raises(ValueError, match=f'parameter {name}') as error:
        from_values(BridgeParams, {name: value})
    assert says in str(error.value)


def test_a_ros_integer_is_taken_where_a_real_is_expected():
    assert from_values(BridgeParams, {'timeout': 2}).timeout == 2.0
