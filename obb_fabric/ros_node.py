"""What every obb_fabric node's `main()` shares: parameters from YAML, spin, clean shutdown."""

import dataclasses
import math
import pathlib
import sys
from types import SimpleNamespace

import yaml

from obb_fabric.network import apply_network_defaults
from obb_fabric.parameters import describe, from_values, ros_default, ros_range
from obb_fabric.paths import config_dir


def default_parameter_args() -> list[str]:
    """Return `--params-file` arguments for every YAML file in config/, in name order.

    Each file holds one node's parameters under its node name, so the same files serve a
    console script, the in-process bring-up and the launch file.
    """
    args = []
    for path in sorted(config_dir().glob('*.yaml')):
        args += ['--params-file', str(path)]
    return args


def config_parameters(config=None) -> dict:
    """Node name -> its parameters, from every config/*.yaml (or those of folder `config`)."""
    nodes = {}
    for path in sorted(pathlib.Path(config or config_dir()).glob('*.yaml')):
        for name, section in (yaml.safe_load(path.read_text()) or {}).items():
            nodes.setdefault(name, {}).update(section.get('ros__parameters', {}))
    return nodes


def ros_args_with_defaults(args: list[str] | None, extra: list[str] = ()) -> list[str]:
    """Prepend the default parameter files (then `extra` ROS args) to `args`.

    The user's own --ros-args come later, so they win over the YAML files. Also applies the
    default network surface (obb_fabric.network: this machine only), as every rclpy.init of
    the project comes right after this.
    """
    apply_network_defaults()
    args = list(sys.argv if args is None else args)
    program, rest = (args[:1], args[1:]) if args else ([], [])
    return program + ['--ros-args', *default_parameter_args(), *extra, '--'] + rest


def declare_parameters(node, specs: dict) -> SimpleNamespace:
    """Declare `specs` = {name: (default, description)} on `node`; return their values.

    The description should name the unit. Values come from the YAML files or the command
    line when given there, else from the default.
    """
    from rcl_interfaces.msg import ParameterDescriptor
    values = {}
    for name, (default, description) in specs.items():
        descriptor = ParameterDescriptor(description=description)
        values[name] = node.declare_parameter(name, default, descriptor).value
    return SimpleNamespace(**values)


def declare_dataclass(node, cls):
    """Declare every field of the settings dataclass `cls` (obb_fabric.parameters) on `node`.

    Each parameter gets the field's description with its unit, and its range as the
    ParameterDescriptor's floating-point or integer range, so that rclpy itself refuses an
    out-of-range value set later. Returns the `cls` instance built from the declared values
    (YAML, command line, else the defaults), checked: a bad value raises SystemExit naming
    the node, the parameter and what it must be.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    values = {}
    for f in dataclasses.fields(cls):
        descriptor = ParameterDescriptor(description=describe(f))
        bounds = ros_range(f)
        if bounds is not None:
            low, high = bounds
            if isinstance(f.default, float):
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=-math.inf if low is None else float(low),
                    to_value=math.inf if high is None else float(high))]
            else:
                descriptor.integer_range = [IntegerRange(
                    from_value=-2**63 if low is None else int(low),
                    to_value=2**63 - 1 if high is None else int(high))]
        try:
            values[f.name] = node.declare_parameter(f.name, ros_default(f.default),
                                                    descriptor).value
        except Exception as exc:  # noqa: BLE001 (rclpy's range and type errors)
            raise SystemExit(f'{node.get_name()}: parameter {f.name}: {exc}') from None
    try:
        return from_values(cls, values)
    except ValueError as exc:
        raise SystemExit(f'{node.get_name()}: {exc}') from None


def run(node_class, args: list[str] | None = None, multithreaded: bool = False) -> int:
    """Init rclpy with the default parameters, spin one node until shutdown, clean up."""
    import rclpy
    from rclpy.executors import (
        ExternalShutdownException,
        MultiThreadedExecutor,
        SingleThreadedExecutor,
    )

    rclpy.init(args=ros_args_with_defaults(args))
    node = None
    executor = MultiThreadedExecutor() if multithreaded else SingleThreadedExecutor()
    try:
        node = node_class()
        executor.add_node(node)
        # Spin in short slices rather than `spin()`: a multithreaded executor idle in its wait
        # did not always notice the shutdown that SIGTERM requests.
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=2.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
