"""Which settings dataclass holds each node's parameters, and the check of `node:param:=value`.

`obb-fabric bringup` and `demo` check every override against the node's dataclass
(obb_fabric.parameters) before any node starts, so a typo in a name or a value out of range is
one error line naming it instead of a node dying after the graph came up.
"""

import dataclasses
import importlib
import math

import yaml

from obb_fabric.parameters import check_value, field_by_name

#: Node name -> its parameters' dataclass, 'module:Class'.
NODE_PARAMS = {
    'transport_planner': 'obb_fabric_planner.transport_planner_params:TransportPlannerParams',
    'motion_monitor': 'obb_fabric_planner.monitor_params:MonitorParams',
    'fabric_predictor': 'obb_fabric_predictor.fabric_predictor_params:FabricPredictorParams',
    'denso_bridge': 'obb_fabric_driver.bridge_params:BridgeParams',
    'endpoint_adapter': 'obb_fabric.endpoint_adapter_node:EndpointAdapterParams',
    'bag_player': 'obb_fabric.bag_player_node:BagPlayerParams',
    'bag_recorder': 'obb_fabric.bag_recorder_node:BagRecorderParams',
    'sim_cell': 'obb_fabric_sim.sim_cell_node:SimCellParams',
    'fabric_perception': 'obb_fabric_perception.parameter_specs:FabricPerceptionParams',
    'obstacle_detector': 'obb_fabric_perception.parameter_specs:ObstacleDetectorParams',
}
#: Parameters every ROS node has.
ROS_PARAMETERS = {'use_sim_time'}


def params_class(node: str):
    """Return the parameters dataclass of `node`, or None if it has none."""
    if node not in NODE_PARAMS:
        return None
    module, name = NODE_PARAMS[node].split(':')
    return getattr(importlib.import_module(module), name)


def check_override(item: str, nodes) -> None:
    """Raise ValueError unless 'NODE:NAME:=VALUE' names a node of `nodes` and a valid value.

    The value is read as YAML, as `-p` reads it; a node without a dataclass is checked by name
    only (it declares its parameters itself).
    """
    node, sep, rest = item.partition(':')
    name, assign, text = rest.partition(':=')
    if not (sep and assign and node and name):
        raise ValueError(f'{item!r}: expected NODE:PARAM:=VALUE')
    if node not in nodes:
        raise ValueError(f'{item!r}: no node {node!r} in this graph ({", ".join(nodes)})')
    cls = params_class(node)
    if cls is None or name in ROS_PARAMETERS:
        return
    try:
        check_value(field_by_name(cls, name), yaml.safe_load(text))
    except (KeyError, ValueError, yaml.YAMLError) as exc:
        raise ValueError(f'{item!r}: {node}: {str(exc).strip(chr(34))}') from None


def check_overrides(overrides, nodes) -> None:
    """Check every override (check_override); raise ValueError for the first bad one."""
    for item in overrides:
        check_override(item, list(nodes))


def _same(a, b) -> bool:
    """Tell equal settings apart from different ones; numbers to 1e-9 (YAML rounds them)."""
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
    return a == b


def yaml_defaults_match(node: str, values: dict) -> list:
    """Return the differences between a node's YAML values and its dataclass defaults.

    Every value the YAML holds must be a parameter at its default; one it leaves out takes the
    default (so a new parameter is one new field).
    """
    cls = params_class(node)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    problems = [f'{name}: not a parameter' for name in sorted(set(values) - set(fields))]
    for name in sorted(set(values) & set(fields)):
        value = check_value(fields[name], values[name])
        if not _same(value, check_value(fields[name], fields[name].default)):
            problems.append(f'{name}: YAML {value!r}, default {fields[name].default!r}')
    return problems
