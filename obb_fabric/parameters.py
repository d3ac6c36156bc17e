"""Settings as dataclasses: one field per setting, with its unit, range and description (no rclpy).

A node's parameters, a training configuration or any other group of settings is one dataclass
(on the base `Settings`) whose fields are made with `param(...)`. From that one definition come:

- the ROS parameters a node declares (`ros_node.declare_dataclass`: the description with its
  unit, the range as the ParameterDescriptor's floating-point or integer range);
- the check of every value (`check_fields`, from `__post_init__`), so a bad YAML value, a
  `-p name:=value` or a `node:param:=value` override names the parameter and its range before
  anything runs;
- a CLI's flags (`add_arguments` and `overrides`, nanoGPT's configurator idea: every field can
  be overridden from the command line, with no flag written by hand);
- the YAML files' tests (every value in config/<node>.yaml is a field, at its default; a
  setting the YAML leaves out takes the field's default).

A new setting is one new field.
"""

import argparse
import dataclasses
import math
import numbers


def param(default, description: str, unit: str = '', low=None, high=None, choices=None,
          flags=(), check=None, any_length: bool = False):
    """Return a dataclass field for one setting.

    default: its value (a tuple for a fixed-length list of numbers); description: what it does;
    unit: SI unit ('' for names and switches, 'count', 'm', 's', ...); low, high: the allowed
    range, inclusive (None: open); choices: the allowed values of a string; flags: extra CLI
    option strings (old names); check: a function(value) raising ValueError for a bad value;
    any_length: a tuple of names whose length may differ from the default's (a topic list).
    """
    metadata = {'description': description, 'unit': unit, 'low': low, 'high': high,
                'choices': tuple(choices) if choices is not None else None,
                'flags': tuple(flags), 'check': check, 'any_length': any_length}
    return dataclasses.field(default=default, metadata=metadata)


def _meta(f: dataclasses.Field) -> dict:
    return f.metadata if 'description' in f.metadata else {
        'description': '', 'unit': '', 'low': None, 'high': None, 'choices': None,
        'flags': (), 'check': None, 'any_length': False}


def kind_of(value) -> type:
    """Return the Python type a setting's value has: bool, int, float, str, tuple or list.

    NumPy numbers count as the Python number they stand for.
    """
    if isinstance(value, bool):
        return bool
    for kind, abstract in ((int, numbers.Integral), (float, numbers.Real)):
        if isinstance(value, abstract):
            return kind
    for kind in (str, tuple, list):
        if isinstance(value, kind):
            return kind
    return type(value)


def describe(f: dataclasses.Field) -> str:
    """Return the field's description with its unit, range or choices."""
    meta = _meta(f)
    text = meta['description']
    if meta['unit']:
        text += f' [{meta["unit"]}]'
    if meta['low'] is not None or meta['high'] is not None:
        low = '-inf' if meta['low'] is None else meta['low']
        high = 'inf' if meta['high'] is None else meta['high']
        text += f' (range {low} .. {high})'
    if meta['choices'] is not None:
        text += f' (one of {", ".join(map(str, meta["choices"]))})'
    return text


def check_value(f: dataclasses.Field, value):
    """Return `value` as the field's type (an int for a float field becomes a float).

    Raises ValueError naming the field when the type, the range or the choices do not hold.
    """
    meta, name = _meta(f), f.name
    if isinstance(f.default, tuple) and all(isinstance(v, str) for v in f.default):
        value = tuple(value) if isinstance(value, list) else value
        size = None if meta['any_length'] else len(f.default)
        if not (isinstance(value, tuple) and all(isinstance(v, str) for v in value)
                and (size is None or len(value) == size)):
            raise ValueError(f'parameter {name}: {size or "a list of"} names, not {value!r}')
        return value
    if isinstance(f.default, tuple):
        if isinstance(value, list):
            value = tuple(value)
        if not (isinstance(value, tuple) and len(value) == len(f.default)
                and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                        and math.isfinite(v) for v in value)):
            raise ValueError(f'parameter {name}: {len(f.default)} finite numbers '
                             f'[{meta["unit"]}], not {value!r}')
        return tuple(float(v) if isinstance(f.default[i], float) else v
                     for i, v in enumerate(value))
    if isinstance(f.default, list):
        if not isinstance(value, (list, tuple)):
            raise ValueError(f'parameter {name}: a list, not {value!r}')
        return list(value)
    kind = kind_of(f.default)       # a NumPy float default is a float setting
    if kind in (int, float) and kind_of(value) in (int, float) and \
            (kind is float or kind_of(value) is int):
        value = kind(value)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        what = {int: 'an integer', float: 'a number', bool: 'a bool (true or false)',
                str: 'a string'}.get(kind, kind.__name__)
        raise ValueError(f'parameter {name}: {what}, not {value!r}')
    if meta['choices'] is not None and value not in meta['choices']:
        raise ValueError(f'parameter {name}: one of {", ".join(map(str, meta["choices"]))}, '
                         f'not {value!r}')
    low, high = meta['low'], meta['high']
    if kind in (int, float) and not ((low is None or value >= low)
                                     and (high is None or value <= high)
                                     and math.isfinite(value)):
        raise ValueError(f'parameter {name}: {value!r} outside [{low}, {high}] '
                         f'{meta["unit"]}'.rstrip())
    if meta['check'] is not None and value:
        try:
            meta['check'](value)
        except ValueError as exc:
            raise ValueError(f'parameter {name}: {exc}') from None
    return value


def check_fields(obj) -> None:
    """Check (and coerce in place) every field of the dataclass instance `obj`."""
    for f in dataclasses.fields(obj):
        object.__setattr__(obj, f.name, check_value(f, getattr(obj, f.name)))


class Settings:
    """Base of a settings dataclass: every value is checked (`check_fields`) when it is made."""

    def __post_init__(self):
        """Reject a value of the wrong type, outside its range or choices, naming the field."""
        check_fields(self)


def from_values(cls, values):
    """Build the dataclass `cls` from a dict or namespace; missing names keep their default."""
    values = values if isinstance(values, dict) else vars(values)
    return cls(**{f.name: values[f.name] for f in dataclasses.fields(cls) if f.name in values})


def field_by_name(cls, name: str) -> dataclasses.Field:
    """Return the field `name` of `cls`; KeyError names the known ones when there is none."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f
    raise KeyError(f'{name!r} is not a parameter (known: '
                   f'{", ".join(f.name for f in dataclasses.fields(cls))})')


def ros_default(value):
    """Return a default as a ROS parameter value: plain Python numbers, a tuple as a list."""
    if isinstance(value, tuple):
        return [ros_default(v) for v in value]
    kind = kind_of(value)
    return kind(value) if kind in (bool, int, float) else value


def ros_specs(cls) -> dict:
    """Return {name: (default, description)} of every field, as ROS parameters."""
    return {f.name: (ros_default(f.default), describe(f)) for f in dataclasses.fields(cls)}


def ros_range(f: dataclasses.Field):
    """Return (low, high) of a numeric field for its ParameterDescriptor, or None if open."""
    meta = _meta(f)
    if kind_of(f.default) not in (int, float) or (meta['low'] is None and meta['high'] is None):
        return None
    return meta['low'], meta['high']


def _flag(name: str) -> str:
    return '--' + name.replace('_', '-')


def add_arguments(parser, cls, skip=(), defaults=None, only=None) -> None:
    """Add one option per field of `cls` to the argparse `parser`, its help from the field.

    Every option defaults to None (= the dataclass default, which the help shows), so
    `overrides(cls, args)` holds only what the command line set. Bools get --x / --no-x.
    skip: field names the caller handles itself; defaults: {name: shown default} where the
    caller's own default differs from the dataclass's; only: just these field names (a CLI
    that shares some of a node's settings).
    """
    defaults = defaults or {}
    for f in dataclasses.fields(cls):
        if f.name in skip or (only is not None and f.name not in only):
            continue
        meta = _meta(f)
        default = defaults.get(f.name, f.default)
        kwargs = {'dest': f.name, 'default': None,
                  'help': f'{describe(f)} (default {default})'.replace('%', '%%')}
        if isinstance(f.default, bool):
            kwargs['action'] = argparse.BooleanOptionalAction
        elif isinstance(f.default, tuple):
            kwargs.update(nargs='*' if meta['any_length'] else len(f.default),
                          metavar=f.name.upper(),
                          type=kind_of(f.default[0]) if f.default else float)
        elif meta['choices'] is not None:
            kwargs['choices'] = meta['choices']
        else:
            kwargs['type'] = kind_of(f.default)
        parser.add_argument(_flag(f.name), *meta['flags'], **kwargs)


def overrides(cls, args, only=None) -> dict:
    """Return {field: value} of the options `add_arguments` added that the command line set.

    only: just these field names (as given to add_arguments).
    """
    values = vars(args)
    return {f.name: values[f.name] for f in dataclasses.fields(cls)
            if values.get(f.name) is not None and (only is None or f.name in only)}
