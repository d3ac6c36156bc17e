"""The denso_bridge node's parameters: one dataclass, the only place they are defined (no rclpy).

Each field of `BridgeParams` is a ROS parameter of the same name; its metadata holds the unit,
the allowed range or choices and the description. The node declares its parameters from
`ros_specs()` and builds itself from `BridgeParams.from_values`, which checks every range;
test_driver_config checks config/denso_bridge.yaml against the same dataclass. The bridge's
algorithms take `session_config()` (streaming.SessionConfig) and `motion_limits()`
(trajectory_check.MotionLimits).
"""

import dataclasses
import math
from dataclasses import dataclass

from obb_fabric_driver.bcap_client import parse_connection
from obb_fabric_driver.cycle_clock import CYCLE_S
from obb_fabric_driver.streaming import POSE_TYPES, STREAM_MODES, SessionConfig
from obb_fabric_driver.trajectory_check import MotionLimits

_LIMITS = MotionLimits()
_SESSION = SessionConfig()


def _param(default, unit: str, description: str, low=None, high=None, choices=None,
           address: bool = False):
    """Return a field with its unit, range [low, high] (None: open), choices, description."""
    metadata = {'unit': unit, 'description': description, 'low': low, 'high': high,
                'choices': choices, 'address': address}
    return dataclasses.field(default=default, metadata=metadata)


@dataclass(frozen=True)
class BridgeParams:
    """Every parameter of the denso_bridge node (SI units; frames named)."""

    controller: str = _param('tcp:127.0.0.1:5007', '', 'b-CAP address of the RC8, '
                             'tcp|udp:ip:port (the bridge talks to this address only)',
                             address=True)
    timeout: float = _param(_SESSION.timeout_s, 's', 'reply timeout of ordinary b-CAP calls',
                            1e-3, 60.0)
    retries: int = _param(_SESSION.retries, 'count', 'UDP re-sends of ordinary calls', 0, 7)
    cycle_period: float = _param(CYCLE_S, 's', 'controller control cycle (8 ms on RC8/RC9; '
                                 "DENSO's driver refuses any other)", 1e-3, 0.1)
    cycle_timeout: float = _param(_SESSION.cycle_timeout_s, 's', 'hard limit on one slvMove '
                                  'reply; more is a fault (stop). The twin, slower than real '
                                  'time, needs seconds', 1e-3, 60.0)
    motion_retries: int = _param(_SESSION.motion_retries, 'count',
                                 'UDP re-sends of a slvMove within cycle_timeout', 0, 7)
    stream_connection: str = _param('', '', 'second b-CAP address for the motion session, '
                                    'e.g. udp:ip:port beside tcp for monitoring, as '
                                    "DENSO's driver does (empty: stream on controller)",
                                    address=True)
    pose_type: str = _param(_SESSION.pose_type, '', 'streamed pose type: P (Cartesian) or J '
                            '(joints from the VS-087 model)', choices=tuple(POSE_TYPES))
    stream_mode: str = _param(_SESSION.stream_mode, '', 'sync: one pose per controller cycle, '
                              'paced by the controller (0x201); buffered: paced by the '
                              'bridge, buffer_lead poses queued (0x001)',
                              choices=tuple(STREAM_MODES))
    buffer_lead: int = _param(_SESSION.buffer_lead, 'count', 'poses kept queued in buffered '
                              'mode (= cycles of lag, and of lateness tolerated)', 1, 9)
    max_buf_full_retries: int = _param(_SESSION.max_buf_full_retries, 'count',
                                       'E_BUF_FULL replies in a row tolerated (the pose is '
                                       're-sent)', 0, 10000)
    settle_cycles: int = _param(_SESSION.settle_cycles, 'count', 'cycles the goal pose is '
                                'held before leaving slave mode', 0, 10000)
    workspace_min: tuple = _param(_LIMITS.workspace_min, 'm', 'workspace box lower corner '
                                  '(x, y, z, base_link): every streamed pose must lie inside')
    workspace_max: tuple = _param(_LIMITS.workspace_max, 'm', 'workspace box upper corner '
                                  '(x, y, z, base_link)')
    max_speed: float = _param(_LIMITS.max_speed, 'm/s', 'largest endpoint speed of the '
                              'resampled stream', 1e-3, 2.0)
    max_accel: float = _param(_LIMITS.max_accel, 'm/s^2', 'largest endpoint acceleration of '
                              'the resampled stream', 1e-3, 100.0)
    start_tolerance: float = _param(_LIMITS.start_tolerance, 'm', 'largest distance of the '
                                    "first pose from the robot's position", 0.0, 0.1)
    end_speed: float = _param(_LIMITS.end_speed, 'm/s', 'largest endpoint speed at the first '
                              'and last samples', 0.0, 1.0)
    dry_run: bool = _param(False, 'bool', 'validate and report only, never move (every goal)')
    execute_from_topic: bool = _param(False, 'bool', 'execute PlannedTrajectory messages from '
                                      'the topic (only those stamped after the bridge '
                                      'started); off: the action is the command channel')
    poll_period: float = _param(0.1, 's', 'period of @CURRENT_POSITION polls while idle',
                                1e-3, 10.0)
    status_period: float = _param(1.0, 's', 'period of /robot/status', 1e-2, 60.0)
    feedback_every: int = _param(10, 'count', 'action feedback every this many cycles',
                                 1, 10000)
    trajectory_topic: str = _param('planner/trajectory', '', 'PlannedTrajectory input topic')
    endpoint_topic: str = _param('robot/endpoint', '', 'EndpointState output topic')
    status_topic: str = _param('robot/status', '', 'DiagnosticArray output topic')
    action_name: str = _param('execute_trajectory', '', 'ExecuteTrajectory action name')
    frame_id: str = _param('base_link', '', 'frame of trajectories and endpoint states')
    splice_service: str = _param('splice_trajectory', '', 'SpliceTrajectory service: a new '
                                 'tail or a stop for the running goal (issue 15)')
    splice_lead_cycles: int = _param(2, 'count', 'a splice must start at least this many '
                                     'cycles after the next pose to send', 1, 1000)
    splice_timeout: float = _param(0.5, 's', 'how long a splice request waits for the stream '
                                   'to take it', 1e-3, 10.0)

    def __post_init__(self):
        """Check every value against its type, range, choices or address form."""
        for f in dataclasses.fields(self):
            _check(f, getattr(self, f.name))

    @classmethod
    def from_values(cls, values) -> 'BridgeParams':
        """Build from a dict or namespace of parameter values (lists become tuples)."""
        values = values if isinstance(values, dict) else vars(values)
        kwargs = {}
        for f in dataclasses.fields(cls):
            if f.name in values:
                value = values[f.name]
                kwargs[f.name] = tuple(value) if isinstance(value, list) else value
        return cls(**kwargs)

    def session_config(self) -> SessionConfig:
        """Return the b-CAP session the node opens."""
        return SessionConfig(
            connection=self.controller, timeout_s=self.timeout, retries=self.retries,
            cycle_s=self.cycle_period, cycle_timeout_s=self.cycle_timeout,
            motion_retries=self.motion_retries, max_buf_full_retries=self.max_buf_full_retries,
            settle_cycles=self.settle_cycles, stream_connection=self.stream_connection,
            pose_type=self.pose_type, stream_mode=self.stream_mode,
            buffer_lead=self.buffer_lead)

    def motion_limits(self) -> MotionLimits:
        """Return the limits every trajectory is checked against before any motion."""
        return MotionLimits(
            workspace_min=self.workspace_min, workspace_max=self.workspace_max,
            max_speed=self.max_speed, max_accel=self.max_accel,
            start_tolerance=self.start_tolerance, end_speed=self.end_speed)


def _check(f: dataclasses.Field, value) -> None:
    meta = f.metadata
    name = f.name
    if isinstance(f.default, tuple):
        if not (isinstance(value, tuple) and len(value) == len(f.default)
                and all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)):
            raise ValueError(f'parameter {name}: {len(f.default)} finite numbers [{meta["unit"]}]'
                             f', not {value!r}')
        return
    kind = type(f.default)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        what = {int: 'an integer', float: 'a number', bool: 'a bool', str: 'a string'}[kind]
        raise ValueError(f'parameter {name}: {what}, not {value!r}')
    if meta['choices'] is not None and value not in meta['choices']:
        raise ValueError(f'parameter {name}: one of {", ".join(meta["choices"])}, '
                         f'not {value!r}')
    if meta['address'] and value:
        try:
            parse_connection(value)
        except ValueError as exc:
            raise ValueError(f'parameter {name}: {exc}') from None
    low, high = meta['low'], meta['high']
    if kind in (int, float) and not (
            (low is None or value >= low) and (high is None or value <= high)
            and math.isfinite(value)):
        raise ValueError(f'parameter {name}: {value!r} outside [{low}, {high}] {meta["unit"]}')


def describe(f: dataclasses.Field) -> str:
    """Return the parameter's description with its unit and range, as the node declares it."""
    meta = f.metadata
    text = meta['description']
    if meta['unit']:
        text += f' [{meta["unit"]}]'
    if meta['low'] is not None or meta['high'] is not None:
        text += f' (range {meta["low"]} .. {meta["high"]})'
    if meta['choices'] is not None:
        text += f' (one of {", ".join(meta["choices"])})'
    return text


def ros_specs() -> dict:
    """Return {name: (default, description)} for `ros_node.declare_parameters`."""
    return {f.name: (list(f.default) if isinstance(f.default, tuple) else f.default, describe(f))
            for f in dataclasses.fields(BridgeParams)}
