"""The denso_bridge node's parameters: one dataclass, the only place they are defined (no rclpy).

Each field of `BridgeParams` is a ROS parameter of the same name, made with the project's
settings machinery (`obb_fabric.parameters.param`: unit, range or choices, description, a
check). The node declares them with `ros_node.declare_dataclass`, which checks every value;
test_driver_config checks config/denso_bridge.yaml against the same dataclass. The bridge's
algorithms take `session_config()` (streaming.SessionConfig) and `motion_limits()`
(trajectory_check.MotionLimits).
"""

from dataclasses import dataclass

from obb_fabric.parameters import Settings, param
from obb_fabric_driver.bcap_client import parse_connection
from obb_fabric_driver.cycle_clock import CYCLE_S
from obb_fabric_driver.streaming import POSE_TYPES, STREAM_MODES, SessionConfig
from obb_fabric_driver.trajectory_check import MotionLimits

_LIMITS = MotionLimits()
_SESSION = SessionConfig()

#: The stream mode a cell gets (docs/driver.md, "The default stream mode"): buffered, because
#: a synchronous stream to a controller that is strict about one late cycle aborts on any
#: host stall longer than a cycle (31-56 of 72-84 streams in 10 minutes here at SCHED_FIFO),
#: where 6 queued poses aborted none; the price is 48 ms of lag. The library's
#: SessionConfig and the twin (lockstep) stay synchronous.
CELL_STREAM_MODE = 'buffered'

#: Cycles a splice request takes from the motion monitor to the streaming loop (the service
#: call and the loop's next poll), counted in `BridgeParams.splice_margin`.
SPLICE_REQUEST_CYCLES = 2


def _param(default, unit, description, low=None, high=None, choices=None, address=False):
    return param(default, description, unit, low, high, choices=choices,
                 check=parse_connection if address else None)


@dataclass(frozen=True)
class BridgeParams(Settings):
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
    stream_mode: str = _param(CELL_STREAM_MODE, '', "buffered (a cell's default): paced by "
                              'the bridge, buffer_lead poses queued (0x001), so a host stall '
                              'of up to buffer_lead cycles never starves the controller; sync: '
                              "one pose per controller cycle (0x201, DENSO's driver), for a "
                              'real-time host that never stalls a cycle',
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

    def poses_ahead(self) -> int:
        """Return the poses sent and not yet run by the arm [count].

        Buffered: its buffer_lead queued + the one in flight; sync: the one in flight.
        """
        return self.buffer_lead + 1 if self.stream_mode == 'buffered' else 1

    def splice_margin(self) -> float:
        """Return how far ahead of where the arm is a splice point must lie to be taken [s].

        The poses this bridge has sent and the arm has not yet reached (poses_ahead), its
        splice_lead_cycles, and SPLICE_REQUEST_CYCLES for the request to reach the streaming
        loop: 88 ms for the buffered default, 40 ms synchronous (the twin). The motion
        monitor's splice_margin defaults to this.
        """
        cycles = self.poses_ahead() + self.splice_lead_cycles + SPLICE_REQUEST_CYCLES
        return round(cycles * self.cycle_period, 9)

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
