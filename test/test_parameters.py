"""Settings dataclasses (obb_fabric.parameters): checks, ROS declaration, CLI flags from fields."""

import argparse
import dataclasses
import re

import pytest

from obb_fabric.parameters import (
    add_arguments,
    check_fields,
    describe,
    from_values,
    overrides,
    param,
    ros_specs,
)
from obb_fabric_predictor import cli as predictor_cli
from obb_fabric_predictor.config import ModelConfig, TrainConfig


@dataclasses.dataclass(frozen=True)
class Example:
    """Settings of every kind."""

    rate: float = param(10.0, 'publish rate', 'Hz', 0.5, 100.0)
    count: int = param(3, 'repeats', 'count', 1, flags=('--repeats',))
    mode: str = param('fast', 'how', choices=('fast', 'slow'))
    corner: tuple = param((0.0, 1.0, 2.0), 'a corner', 'm')
    enabled: bool = param(True, 'on or off')

    def __post_init__(self):
        check_fields(self)


def test_values_are_checked_and_named():
    assert Example(rate=2).rate == 2.0 and isinstance(Example(rate=2).rate, float)
    assert from_values(Example, {'corner': [1, 2, 3]}).corner == (1, 2, 3)
    for bad, words in (({'rate': 0.1}, 'rate: 0.1 outside [0.5, 100.0] Hz'),
                       ({'count': 1.5}, 'count: an integer'),
                       ({'mode': 'medium'}, 'mode: one of fast, slow'),
                       ({'corner': (1.0, 2.0)}, 'corner: 3 finite numbers'),
                       ({'enabled': 'yes'}, 'enabled: a bool')):
        with pytest.raises(ValueError, match=re.escape(words)):
            from_values(Example, bad)


def test_descriptions_carry_unit_and_range():
    rate = dataclasses.fields(Example)[0]
    assert describe(rate) == 'publish rate [Hz] (range 0.5 .. 100.0)'
    assert ros_specs(Example)['corner'] == ([0.0, 1.0, 2.0], 'a corner [m]')


def test_cli_flags_come_from_the_fields():
    parser = argparse.ArgumentParser()
    add_arguments(parser, Example)
    args = parser.parse_args(['--rate', '5', '--repeats', '7', '--no-enabled',
                              '--corner', '1', '2', '3'])
    assert overrides(Example, args) == {'rate': 5.0, 'count': 7, 'enabled': False,
                                        'corner': [1.0, 2.0, 3.0]}
    assert from_values(Example, overrides(Example, args)).corner == (1.0, 2.0, 3.0)
    assert overrides(Example, parser.parse_args([])) == {}


def test_every_training_setting_is_a_train_flag():
    """A new ModelConfig or TrainConfig field is an `obb-fabric train` option with no other edit."""
    parser = argparse.ArgumentParser()
    predictor_cli.register(parser.add_subparsers(dest='verb'),
                           argparse.ArgumentParser().add_subparsers())
    train = parser._subparsers._group_actions[0].choices['train']
    dests = {a.dest for a in train._actions}
    for cls in (ModelConfig, TrainConfig):
        assert {f.name for f in dataclasses.fields(cls)} <= dests
    args = train.parse_args(['--data', 'd', '--out', 'o', '--model', 'lstm', '--epochs', '3',
                             '--lr', '0.001', '--threads', '1', '--residual'])
    assert ModelConfig(**overrides(ModelConfig, args)) == ModelConfig(kind='lstm',
                                                                       residual=True)
    assert TrainConfig(**overrides(TrainConfig, args)) == TrainConfig(
        max_epochs=3, learning_rate=0.001, num_threads=1)


def test_declared_ranges_are_enforced_by_rclpy():
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from obb_fabric.ros_node import declare_dataclass
    context = rclpy.Context()
    rclpy.init(args=['--ros-args', '-p', 'rate:=20.0'], context=context)
    try:
        node = Node('parameters_test', context=context)
        values = declare_dataclass(node, Example)
        assert values == Example(rate=20.0)
        descriptor = node.describe_parameter('rate')
        assert descriptor.floating_point_range[0].from_value == 0.5
        assert descriptor.description == 'publish rate [Hz] (range 0.5 .. 100.0)'
        assert node.describe_parameter('count').integer_range[0].from_value == 1
        result = node.set_parameters([Parameter('rate', value=500.0)])[0]
        assert not result.successful and node.get_parameter('rate').value == 20.0
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_an_out_of_range_override_stops_the_node_naming_it():
    import rclpy
    from rclpy.node import Node

    from obb_fabric.ros_node import declare_dataclass
    context = rclpy.Context()
    rclpy.init(args=['--ros-args', '-p', 'rate:=0.1'], context=context)
    try:
        node = Node('parameters_test_bad', context=context)
        with pytest.raises(SystemExit, match='parameters_test_bad: parameter rate'):
            declare_dataclass(node, Example)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
