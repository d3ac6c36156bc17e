"""DENSO's slave-mode handshake and the 8 ms streaming loop, with its stop-safe policy.

Pure (b-CAP client only, no ROS). `DensoSession` holds one b-CAP session with the controller
and runs DENSO's handshake (shared/reference/bcap.md): ServiceStart -> Controller_Connect ->
GetRobot -> @TYPE_NAME -> @CURRENT_POSITION, then for motion ClearError -> @SERVO_ON ->
slvSendFormat -> slvRecvFormat -> TakeArm -> slvChangeMode 0x201 (synchronous, P pose) ->
slvMove every cycle -> slvChangeMode 0 -> GiveArm. ClearError comes after the position read
(DENSO's driver clears first) so that only a motion command, never an idle session or a
position poll, clears a controller error.

`run_trajectory` validates a trajectory against the robot's position before any motion, then
streams one P pose per control cycle. In synchronous mode the controller paces the loop: each
slvMove returns on its cycle and the next pose goes out at once. Stop-safe policy:
- cancel: a controlled stop along the planned path (bounded deceleration), then leave;
- E_BUF_FULL: the pose was not taken; re-send it, at most `max_buf_full_retries` in a row;
- any other fault (timeout, failure HRESULT, lost link, garbage that never resolves, an
  exception): stop streaming at once (the controller halts the robot when its buffer runs
  dry), leave slave mode and give the arm back if the link still works, read GetCurErrorInfo,
  and send nothing further.
"""

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from obb_fabric_driver import bcap_protocol as bp
from obb_fabric_driver import vs087_kinematics as kin
from obb_fabric_driver.bcap_client import DEFAULT_SERVICE_OPTION, BcapClient
from obb_fabric_driver.cycle_clock import CYCLE_S, DeadlinePacer, realtime_section
from obb_fabric_driver.p_pose import orientation, p_pose, position_m
from obb_fabric_driver.trajectory_check import (
    MotionLimits,
    Trajectory,
    TrajectoryRejected,
    braking_stream,
    plan_stream,
)

LOG = logging.getLogger(__name__)
#: slvRecvFormat: timestamp, then P pose and joints (what DENSO's driver forces); unit 1 = us.
RECV_PJ_WITH_TIMESTAMP = 0x0014
TIMESTAMP_US = 1
#: slvChangeMode pose types and timings: 0x201 = P pose, synchronous (the call returns on
#: the controller cycle); 0x001 = P pose, buffered (the call returns at once).
POSE_TYPES = {'P': 0x001, 'J': 0x002}
STREAM_MODES = {'sync': 0x200, 'buffered': 0x000}
SLAVE_SYNC_P = 0x0201


@dataclass(frozen=True)
class SessionConfig:
    """How to reach and drive the controller.

    connection: `tcp|udp:ip:port`; timeout_s [s]: reply timeout of ordinary calls; retries:
    UDP re-sends of ordinary calls; cycle_s [s]: the control cycle (8 ms on RC8);
    cycle_timeout_s [s]: hard limit on one slvMove (more is a fault); motion_retries: UDP
    re-sends of a slvMove within that limit; max_buf_full_retries: E_BUF_FULL replies in a
    row tolerated (the pose is sent again; DENSO's driver also carries on after one);
    leave_timeout_s [s]: how long to keep trying to leave slave mode while the controller
    answers E_BUSY_PROC; settle_cycles: cycles the goal is held before leaving;
    stream_connection: '' (stream on `connection`) or a second address (`udp:ip:port`) for
    the motion session, as DENSO's driver streams over UDP and monitors over TCP;
    pose_type: 'P' (Cartesian) or 'J' (joints from the VS-087 model, `vs087_kinematics`);
    stream_mode: 'sync' (one pose per reply, paced by the controller) or 'buffered' (the
    bridge paces itself and keeps `buffer_lead` poses queued in the controller, so a bridge
    late by up to that many cycles does not starve it; the robot lags by as many cycles).
    """

    connection: str = 'tcp:127.0.0.1:5007'
    timeout_s: float = 3.0
    retries: int = 5
    cycle_s: float = CYCLE_S
    cycle_timeout_s: float = 0.05
    motion_retries: int = 3
    max_buf_full_retries: int = 25
    leave_timeout_s: float = 1.0
    settle_cycles: int = 3
    robot_name: str = 'Arm'
    provider: str = 'CaoProv.DENSO.VRC'
    machine: str = 'localhost'
    service_option: str = DEFAULT_SERVICE_OPTION
    stream_connection: str = ''
    pose_type: str = 'P'
    stream_mode: str = 'sync'
    buffer_lead: int = 6  # 48 ms: no abort in the 10-minute soak here (docs/driver.md)

    def __post_init__(self):
        """Reject unknown pose types and stream modes."""
        if self.pose_type not in POSE_TYPES:
            raise ValueError(f'pose_type {self.pose_type!r}: one of {sorted(POSE_TYPES)}')
        if self.stream_mode not in STREAM_MODES:
            raise ValueError(f'stream_mode {self.stream_mode!r}: one of {sorted(STREAM_MODES)}')
        if self.buffer_lead < 1:
            raise ValueError('buffer_lead must be at least 1 cycle')

    @property
    def slave_mode(self) -> int:
        """The slvChangeMode word of this configuration."""
        return POSE_TYPES[self.pose_type] | STREAM_MODES[self.stream_mode]


class DensoSession:
    """One b-CAP session with an RC8: connect, read state, enter and leave slave mode."""

    def __init__(self, config: SessionConfig):
        self.config = config
        self.client = self.streamer = None
        self.controller = self.robot = self.stream_robot = None
        self.type_name = ''
        self.in_slave_mode = False
        self.arm_taken = False
        self._stamp_raw = None
        self._stamp_us = 0

    @property
    def alive(self) -> bool:
        """True while the links to the controller work."""
        return (self.client is not None and self.client.alive and self.streamer is not None
                and self.streamer.alive)

    def open(self) -> 'DensoSession':
        """ServiceStart, Controller_Connect, GetRobot, @TYPE_NAME (no motion, no state change)."""
        cfg = self.config
        self.client = BcapClient(cfg.connection, cfg.timeout_s, cfg.retries, cfg.service_option)
        try:
            self.client.open()
            self.controller = self.client.controller_connect('', cfg.provider, cfg.machine)
            self.robot = self.client.controller_get_robot(self.controller, cfg.robot_name)
            self.type_name = self.client.read_variable(self.robot, '@TYPE_NAME')
            self.streamer, self.stream_robot = self.client, self.robot
            if cfg.stream_connection:
                self.streamer = BcapClient(cfg.stream_connection, cfg.timeout_s, cfg.retries,
                                           cfg.service_option).open()
                controller = self.streamer.controller_connect('', cfg.provider, cfg.machine)
                self.stream_robot = self.streamer.controller_get_robot(controller,
                                                                       cfg.robot_name)
        except BaseException:
            self.close()
            raise
        return self

    def __enter__(self) -> 'DensoSession':
        """Open the session."""
        return self.open()

    def __exit__(self, *exc) -> None:
        """Leave slave mode if needed and release everything."""
        self.close()

    def close(self) -> None:
        """Leave slave mode (if in it), release every handle, stop the service."""
        if self.client is not None:
            self.leave_slave_mode()
            if self.streamer is not None and self.streamer is not self.client:
                self.streamer.close()
            self.client.close()
            self.client = self.streamer = None

    def current_pose(self) -> list:
        """Read the robot's P pose from @CURRENT_POSITION [mm, deg, fig]."""
        return [float(x) for x in self.client.read_variable(self.robot, '@CURRENT_POSITION')]

    def current_joints(self) -> np.ndarray:
        """Read the robot's joints from @CURRENT_ANGLE [rad] (6,)."""
        angles = self.client.read_variable(self.robot, '@CURRENT_ANGLE')
        return np.radians([float(x) for x in angles[:6]])

    def enter_slave_mode(self) -> None:
        """ClearError, @SERVO_ON, slvSendFormat, slvRecvFormat, TakeArm, slvChangeMode.

        The first two on the command connection, the rest on the streaming one (DENSO's
        driver likewise takes the arm on its motion session).
        """
        client, robot = self.client, self.robot
        client.controller_execute(self.controller, 'ClearError')
        client.write_variable(robot, '@SERVO_ON', True)
        streamer, robot = self.streamer, self.stream_robot
        streamer.robot_execute(robot, 'slvSendFormat', 0)
        streamer.robot_execute(robot, 'slvRecvFormat', [RECV_PJ_WITH_TIMESTAMP, TIMESTAMP_US])
        streamer.robot_execute(robot, 'TakeArm', [0, 1])
        self.arm_taken = True
        streamer.robot_execute(robot, 'slvChangeMode', self.config.slave_mode)
        self.in_slave_mode = True

    def move(self, values) -> tuple[float, list]:
        """SlvMove one pose (P or J values); -> (controller time [s], the robot's P pose).

        The timestamp is the controller's clock, unwrapped, so it only grows during a session.
        """
        cfg = self.config
        retries = cfg.motion_retries if self.streamer.endpoint.protocol == 'udp' else 0
        reply = self.streamer.robot_execute(
            self.stream_robot, 'slvMove', bp.Variant(bp.VT.ARRAY | bp.VT.R8, tuple(values)),
            timeout_s=cfg.cycle_timeout_s / (1 + retries), deadline_s=cfg.cycle_timeout_s,
            retries=retries)
        if not isinstance(reply, list) or len(reply) != 2 or not isinstance(reply[0], int) \
                or not isinstance(reply[1], list) or len(reply[1]) < 7:
            raise bp.ProtocolError(f'slvMove reply {reply!r} is not [timestamp, pose]')
        # The I4 microsecond stamp wraps every 71 min (35 min signed): unwrap it.
        raw = reply[0] & 0xFFFFFFFF
        if self._stamp_raw is None:
            self._stamp_us = raw
        else:
            self._stamp_us += (raw - self._stamp_raw) & 0xFFFFFFFF
        self._stamp_raw = raw
        return self._stamp_us * 1e-6, reply[1][:7]

    def _retry_busy(self, command: str, param) -> None:
        """Robot_Execute, retried while the controller is still busy with an earlier call."""
        give_up = time.monotonic() + self.config.leave_timeout_s
        while True:
            try:
                self.streamer.robot_execute(self.stream_robot, command, param)
                return
            except bp.BusyError:
                if time.monotonic() > give_up:
                    raise
                time.sleep(self.config.cycle_s)

    def leave_slave_mode(self) -> list:
        """Leave slave mode (slvChangeMode 0), then GiveArm; best effort; -> errors met."""
        errors = []
        for needed, command, param in ((self.in_slave_mode, 'slvChangeMode', 0),
                                       (self.arm_taken, 'GiveArm', None)):
            if not needed:
                continue
            if not self.alive:
                errors.append(f'{command} not sent: link lost')
                continue
            try:
                self._retry_busy(command, param)
            except (bp.BcapError, bp.ProtocolError) as exc:
                errors.append(f'{command} failed: {exc}')
        self.in_slave_mode = self.arm_taken = False
        return errors

    def error_info(self) -> str:
        """Read the controller's current errors, joined by '; ' ('' if none or unreachable).

        As DENSO's driver does: GetCurErrorCount, then GetCurErrorInfo(i) for each.
        """
        if self.client is None or not self.client.alive:
            return ''
        execute = self.client.controller_execute
        try:
            count = execute(self.controller, 'GetCurErrorCount')
            infos = [execute(self.controller, 'GetCurErrorInfo', i) for i in range(count)]
        except bp.NotImplementedBcapError:  # an older controller: the current error only
            try:
                infos = [execute(self.controller, 'GetCurErrorInfo')]
            except (bp.BcapError, bp.ProtocolError) as exc:
                return f'GetCurErrorInfo failed: {exc}'
        except (bp.BcapError, bp.ProtocolError, TypeError) as exc:
            return f'GetCurErrorInfo failed: {exc}'
        texts = []
        for info in infos:
            if isinstance(info, list) and info and isinstance(info[0], int):
                code = info[0] & 0xFFFFFFFF
                if code:
                    texts.append(f'0x{code:08X} ' + ' '.join(str(x) for x in info[1:]))
            elif info:
                texts.append(str(info))
        return '; '.join(t.strip() for t in texts)


@dataclass
class StreamResult:
    """What a streamed trajectory did.

    success: the whole stream was sent and the robot stopped at its goal; reason: why it
    ended; faulted: a fault stopped the stream (not a rejection or a cancel);
    controller_error: GetCurErrorInfo text after a fault; sent (n, 3) [m]: commanded
    positions; received (n, 7): P poses the controller reported; reply_times (n,) [s,
    monotonic]: when each reply was received; send_times (n,) [s, monotonic]: when each
    accepted pose went out (encoded); controller_times (n,) [s]: the replies' timestamps.
    """

    success: bool
    reason: str
    faulted: bool = False
    controller_error: str = ''
    planned: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    sent: list = field(default_factory=list)
    received: list = field(default_factory=list)
    reply_times: list = field(default_factory=list)
    send_times: list = field(default_factory=list)
    controller_times: list = field(default_factory=list)
    leave_errors: list = field(default_factory=list)

    @property
    def poses_sent(self) -> int:
        """Number of poses the controller took."""
        return len(self.sent)

    def periods(self) -> np.ndarray:
        """Intervals between consecutive replies [s]."""
        return np.diff(np.asarray(self.reply_times))

    def turnarounds(self) -> np.ndarray:
        """Return the bridge's own time per cycle: a reply received to the next pose sent [s]."""
        return np.asarray(self.send_times[1:]) - np.asarray(self.reply_times[:-1])


def _describe(exc: BaseException) -> str:
    if isinstance(exc, bp.LinkLostError):
        return f'link to the controller lost ({exc})'
    if isinstance(exc, bp.BcapTimeoutError):
        return f'timeout ({exc})'
    if isinstance(exc, bp.BcapError):
        return f'controller error {exc}'
    return f'{type(exc).__name__}: {exc}'


def run_trajectory(session: DensoSession, traj: Trajectory, limits: MotionLimits, *,
                   dry_run: bool = False, should_cancel=None, on_cycle=None,
                   splicer=None) -> StreamResult:
    """Validate `traj` against the robot's position, then stream it (unless `dry_run`).

    should_cancel() -> bool is polled every cycle; on_cycle(k, commanded_m, reported_pose,
    controller_time_s) runs after each accepted pose and must return within a fraction of
    a cycle. With pose_type 'J' every pose is turned into joints (the VS-087 model, seeded
    with the robot's joints, in its figure) before any motion; one out of reach rejects it.
    splicer: a `splice.StreamSplicer` through which another thread may replace the rest of
    the stream while it runs (a new tail or a stop; issue 15), polled before every pose.
    """
    cfg = session.config
    try:
        start = session.current_pose()
        orient = orientation(start)
        seed = session.current_joints() if cfg.pose_type == 'J' else None
    except (bp.BcapError, bp.ProtocolError, ValueError) as exc:
        return StreamResult(False, f'cannot read the robot position: {_describe(exc)}')
    try:
        planned = plan_stream(traj, position_m(start), limits, cfg.cycle_s, cfg.settle_cycles)
        command = _commands(planned, orient, seed)
    except TrajectoryRejected as exc:
        return StreamResult(False, f'rejected before any motion: {exc}')
    if dry_run:
        return StreamResult(True, f'dry run: valid, {len(planned)} poses over '
                            f'{traj.duration:.3f} s, nothing sent', planned=planned)
    result = StreamResult(False, '', planned=planned)
    fault = None
    stream = _stream_buffered if cfg.stream_mode == 'buffered' else _stream
    if splicer is not None:
        splicer.begin(traj, planned)
    try:
        with realtime_section():  # no garbage collection pause inside the stream
            session.enter_slave_mode()
            stream(session, planned, _mover(session, command), limits, result,
                   should_cancel or (lambda: False), on_cycle, splicer)
    except Exception as exc:  # any failure: stop, whatever it was
        fault = exc
    finally:
        if splicer is not None:
            splicer.end()
        result.leave_errors = session.leave_slave_mode()
    if fault is not None:
        result.faulted = True
        result.reason = _describe(fault)
        result.controller_error = session.error_info()
        LOG.error('streaming stopped after %d poses: %s; controller: %s',
                  result.poses_sent, result.reason, result.controller_error or 'no error')
    elif not result.reason:
        result.success = True
        result.reason = f'completed: {result.poses_sent} poses'
    return result


def _commands(planned: np.ndarray, orient: tuple, seed):
    """Return a function position [m] (3,) -> slvMove values: a P pose, or (seed given) joints.

    For joints, every planned pose is solved up front (raising TrajectoryRejected when one is
    out of reach); positions off the plan (a braking stop) are solved on the way.
    """
    if seed is None:
        return lambda position: p_pose(position, orient)
    fig = int(orient[3])
    cache = {}
    q = np.asarray(seed, float)
    for k, position in enumerate(planned):
        try:
            q = kin.inverse(kin.pose_from_p(p_pose(position, orient)), q, fig=fig)
        except kin.KinematicsError as exc:
            raise TrajectoryRejected(f'pose {k}: {exc}') from None
        cache[tuple(position)] = q
    last = [q]

    def joints(position):
        q = cache.get(tuple(position))
        if q is None:
            q = kin.inverse(kin.pose_from_p(p_pose(position, orient)), last[0], fig=fig)
        last[0] = q
        return [*np.degrees(q), 0.0, 0.0]
    return joints


def _mover(session, command):
    """Return move(position) -> (stamp, reported), or None for a tolerated E_BUF_FULL.

    E_BUF_FULL means the pose was not taken; more than `max_buf_full_retries` in a row
    raise it (a fault).
    """
    limit = session.config.max_buf_full_retries
    full_in_row = 0

    def move(position):
        nonlocal full_in_row
        try:
            reply = session.move(command(position))
        except bp.BufferFullError:
            full_in_row += 1
            if full_in_row > limit:
                raise
            return None
        full_in_row = 0
        return reply
    return move


def _braking(planned, k, limits, cycle_s, result) -> np.ndarray:
    """Return the controlled stop from pose k - 1 along the plan (a cancel), noted in `result`."""
    result.reason = 'cancelled: stopped along the path'
    return braking_stream(planned, k - 1, limits.max_accel, cycle_s)


def _record(session, result, k, position, stamp, reported, on_cycle) -> None:
    result.sent.append(position)
    result.received.append(reported)
    result.reply_times.append(session.streamer.last_reply_at)
    result.send_times.append(session.streamer.last_sent_at)
    result.controller_times.append(stamp)
    if on_cycle is not None:
        on_cycle(k, position, reported, stamp)


def _spliced(splicer, k, stream, planned) -> tuple:
    """Return (stream, planned), replaced by a splice the splicer hands over before pose k.

    While braking for a cancel no splice is taken (the splicer refuses what is pending).
    """
    if splicer is None:
        return stream, planned
    if stream is not planned:
        splicer.end()
        return stream, planned
    stream = splicer.poll(k, planned)
    return stream, stream


def _stream(session, planned, move, limits, result, should_cancel, on_cycle,
            splicer=None) -> None:
    """Stream synchronously: one pose per controller cycle (a fault raises)."""
    stream, k = planned, 0
    while k < len(stream):
        stream, planned = _spliced(splicer, k, stream, planned)
        if stream is planned and should_cancel():
            stream, k = _braking(planned, k, limits, session.config.cycle_s, result), 0
            continue
        reply = move(stream[k])
        if reply is None:
            continue  # E_BUF_FULL: the pose was not taken, send it again
        _record(session, result, k, stream[k], *reply, on_cycle)
        k += 1


def _stream_buffered(session, planned, move, limits, result, should_cancel, on_cycle,
                     splicer=None) -> None:
    """Buffered: keep `buffer_lead` poses queued, paced on the bridge's own 8 ms deadlines.

    How many poses the controller has taken comes from its own clock (the last reply's
    stamp, plus the cycles since that reply), so the queue neither drains nor overflows when
    the two clocks drift; a bridge late by up to `buffer_lead` cycles catches up without
    starving the controller. S_BUF_FULL (taken, now full) or E_BUF_FULL (not taken) wait for
    the next cycle. A fault raises.
    """
    cfg = session.config
    pacer = DeadlinePacer(cfg.cycle_s)
    stream, k, first_stamp, last_stamp = planned, 0, None, None
    skipped = 0

    def queued() -> float:
        if first_stamp is None:
            return k
        since = (time.monotonic() - session.streamer.last_reply_at) / cfg.cycle_s
        return k - min(k, (last_stamp - first_stamp) / cfg.cycle_s + since)
    while k < len(stream):
        if stream is planned and should_cancel():
            stream, k = _braking(planned, k, limits, cfg.cycle_s, result), 0
            first_stamp = None
            continue
        # One pose per deadline, one more per deadline the bridge was too late for, and a
        # top-up when the queue runs low; never more than lead + 1 queued.
        budget = cfg.buffer_lead if first_stamp is None else 1 + pacer.missed - skipped
        skipped, sent = pacer.missed, 0
        while k < len(stream) and queued() < cfg.buffer_lead + 1 and (
                sent < budget or queued() < cfg.buffer_lead - 1):
            sent += 1
            stream, planned = _spliced(splicer, k, stream, planned)
            reply = move(stream[k])
            if reply is None:
                break  # E_BUF_FULL: try again next cycle
            last_stamp = reply[0]
            if first_stamp is None:
                first_stamp = last_stamp
            _record(session, result, k, stream[k], *reply, on_cycle)
            k += 1
            if session.streamer.last_hresult == bp.S_BUF_FULL:
                break
        pacer.wait()
    time.sleep((cfg.buffer_lead + 1) * cfg.cycle_s)  # let the controller run its queue out
