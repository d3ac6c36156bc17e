"""The fake RC8's controller model: one state machine, no sockets.

Everything an RC8 decides lives here; `fake_rc8` is only the b-CAP server in front of it, and
the digital twin and the tests can drive it directly. State: the clients' handles, the servo,
the arm holder, the slave mode (pose type P/J/T x buffered/asynchronous/synchronous), the
send and receive formats, the current errors, ExtSpeed, and the robot: a DENSO VS-087
(`vs087_kinematics`) that tracks its command exactly (no dynamics).

Rules (docs/driver.md has the table and where each comes from):
- only the arm holder may change the servo, the slave mode or the speed while the arm is held;
  with the arm free anyone may switch the servo (DENSO's driver sets @SERVO_ON before TakeArm);
- servo off, an error or leaving slave mode stops the robot where it is, and an error (servo
  off while moving raises E_MOTOR_OFF) also leaves slave mode, as the RC8 does; every later
  slvMove fails with the controller's code (E_NOT_SLAVE_MODE, the current error, E_MOTOR_OFF);
- every commanded pose is checked like the controller does before the robot takes it: inside
  the reach and joint limits, inside the motion space, Cartesian, rotation and joint speed,
  and no figure jump (a P pose whose figure differs from the robot's current one);
- a moving robot whose stream starves for more than `max_empty_cycles` cycles stops with
  E_BUF_EMPTY (0: strict, one empty cycle is fatal);
- a client that goes away (`release_client`: disconnect, expiry) loses its handles, and if it
  held the arm, the arm and the slave mode; a moving robot stops.
Argument types are coerced like the RC8's VariantChangeType (an I4, R8 or BSTR "1" is a
number; BSTR "0" is 0), or rejected with DISP_E_TYPEMISMATCH.

Units: P poses [mm, deg, fig], J [deg], T [mm, unit vectors, fig], positions in base_link.
"""

import logging
import re
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from obb_fabric.cell_geometry import START, TOOL_QUATERNION
from obb_fabric.geometry import pose_matrix
from obb_fabric_driver import bcap_protocol as bp
from obb_fabric_driver import vs087_kinematics as kin
from obb_fabric_driver.bcap_protocol import VT, Variant
from obb_fabric_driver.cycle_clock import CYCLE_S
from obb_fabric_driver.p_pose import MM_PER_M

LOG = logging.getLogger(__name__)

# Controller errors (docs/driver.md says where each comes from). The RC8's own codes, as
# public drivers run against real controllers read them: motor off; joint j's command
# acceleration too large (E_JOINT_ACCEL + j - 1, j = 1..8) and command speed too large
# (E_JOINT_SPEED + j - 1); joint j beyond its software limit (E_JOINT_RANGE + j - 1).
# E_BUF_EMPTY and E_NOT_SLAVE_MODE are in DENSO's own b-Cap.h.
E_MOTOR_OFF = 0x81501003
E_JOINT_ACCEL = 0x84204041
E_JOINT_SPEED = 0x84204051
E_JOINT_RANGE = 0x83204071
# Placeholders of the fake's own (ours, in a range no public DENSO source uses): checks whose
# RC8 codes are not public.
E_WORKSPACE = 0x84FF0001
E_SPEED_LIMIT = 0x84FF0002
E_OUT_OF_REACH = 0x84FF0003
E_FIGURE_JUMP = 0x84FF0004
E_CONNECTION_EXPIRED = 0x84FF0005
E_MOVE_HALTED = 0x84FF0006
ERROR_TEXT = {
    bp.E_BUF_EMPTY: 'Position command buffer is empty.',
    bp.E_NOT_SLAVE_MODE: 'Slave move command was executed while slave mode was off.',
    E_MOTOR_OFF: 'Motor power is off.',
    **{E_JOINT_ACCEL + j: f'Command acceleration of J{j + 1} is too large.' for j in range(8)},
    **{E_JOINT_SPEED + j: f'Command speed of J{j + 1} is too large.' for j in range(8)},
    **{E_JOINT_RANGE + j: f'J{j + 1} is beyond its software limit.' for j in range(8)},
    E_WORKSPACE: 'Command position out of the motion space.',
    E_SPEED_LIMIT: 'Command speed exceeds the limit.',
    E_OUT_OF_REACH: 'Command position out of reach or joint range.',
    E_FIGURE_JUMP: 'Command figure differs from the current figure.',
    E_CONNECTION_EXPIRED: 'The client holding the arm stopped communicating.',
    E_MOVE_HALTED: 'The motion was halted.',
}
#: Slave-mode timing bits of the mode word, and the pose types.
BUFFERED, ASYNC, SYNC = 0x000, 0x100, 0x200
POSE_P, POSE_J, POSE_T = 1, 2, 3
#: Receive-format pose codes (P, J, T, P+J, T+J) and extra bits.
RECV_POSE = {1: ('P',), 2: ('J',), 3: ('T',), 4: ('P', 'J'), 5: ('T', 'J')}
RECV_TIME, RECV_HANDIO, RECV_CURRENT, RECV_MINIIO, RECV_USERIO = 0x10, 0x20, 0x40, 0x100, 0x200
SEND_HANDIO, SEND_MINIIO, SEND_USERIO = 0x20, 0x100, 0x200
#: Values per pose type (the client may add one: DENSO's driver sends 7+1 and 8+1).
POSE_SIZE = {POSE_P: 7, POSE_J: 8, POSE_T: 10}
#: Joint speed limits [rad/s] (DENSO's VS-087 joint_limits.yaml).
JOINT_SPEED_LIMITS = np.array([3.14, 2.88, 3.46, 4.32, 4.32, 6.91])
#: Joint acceleration limits [rad/s^2]: a PLACEHOLDER (ours; DENSO publishes none for the
#: VS-087): each joint may reach its speed limit in two cycles (16 ms). Not lower, because
#: DENSO WAVE's own RC8 slave-mode sample (bCapSlvMove.c, 2013) starts J2 from rest at
#: 0.63 degrees in one cycle (171 rad/s^2). The paper's plans need 4-8 rad/s^2.
JOINT_ACCEL_LIMITS = JOINT_SPEED_LIMITS / 0.016
#: Positions in the command buffer of the buffered (0x00x) modes.
BUFFER_SIZE = 10
#: Current errors the controller keeps (GetCurErrorCount at most this).
MAX_ERRORS = 20
#: Poses `pose_log` keeps.
LOG_SIZE = 1 << 20
#: The cell's tool orientation (cell_geometry.TOOL_QUATERNION, a half turn about x: tool down)
#: in figure 5 (Righty, Above, Flip): the fake's start (RX, RY, RZ [deg], FIG) = (180, 0, 0, 5).
DEFAULT_ORIENTATION = tuple(
    round(v, 9) + 0.0 for v in kin.p_from_pose(pose_matrix(START, TOOL_QUATERNION), 5.0)[3:])
CONTROLLER_VERSION = '2.16.0'
#: Command names as DENSO's driver spells them. The RC8 takes them in any case: DENSO WAVE's
#: own RC8 sample (bCapSlvMove.c) sends "Takearm" and "Givearm", its ROS 2 driver "TakeArm".
ROBOT_COMMANDS = {name.lower(): name for name in (
    'slvMove', 'slvGetMode', 'slvChangeMode', 'HighCurJntEx', 'CurJnt', 'CurPos', 'CurTrn',
    'GetSrvState', 'TakeArm', 'GiveArm', 'Motor', 'ExtSpeed', 'slvSendFormat', 'slvRecvFormat')}
CONTROLLER_COMMANDS = {name.lower(): name for name in (
    'ClearError', 'GetCurErrorCount', 'GetCurErrorInfo', 'GetErrorDescription')}
#: Global variable kinds of the RC8 (name prefix -> VARIANT type, elements).
GLOBALS = {'IO': (VT.BOOL, 0), 'I': (VT.I4, 0), 'F': (VT.R4, 0), 'D': (VT.R8, 0),
           'S': (VT.BSTR, 0), 'V': (VT.ARRAY | VT.R4, 3), 'P': (VT.ARRAY | VT.R4, 7),
           'J': (VT.ARRAY | VT.R4, 8), 'T': (VT.ARRAY | VT.R4, 10)}


def i4(code: int) -> int:
    """Return an HRESULT as a signed 32-bit integer (the I4 of @ERROR_CODE)."""
    code &= 0xFFFFFFFF
    return code - (1 << 32) if code & 0x80000000 else code


# --- argument coercion (the RC8's VariantChangeType) -------------------------------------

def _scalar(variant: Variant):
    if not isinstance(variant, Variant):
        return variant
    if variant.is_array:
        if variant.vt == VT.ARRAY | VT.UI1 or not variant.value:
            raise bp.BcapError(bp.DISP_E_TYPEMISMATCH, 'array where a value was expected')
        first = variant.value[0]
        return _scalar(first)
    if variant.vt in (VT.EMPTY, VT.NULL):
        raise bp.BcapError(bp.DISP_E_TYPEMISMATCH, 'empty where a value was expected')
    return variant.value


def as_number(variant) -> float:
    """Return a number from an integer, real, BOOL or numeric BSTR VARIANT (first array element)."""
    value = _scalar(variant)
    if isinstance(value, bool):
        return -1.0 if value else 0.0
    if isinstance(value, str):
        try:
            return float(value.strip())
        except ValueError:
            raise bp.BcapError(bp.DISP_E_TYPEMISMATCH, f'{value!r} is not a number') from None
    if isinstance(value, (int, float)) and np.isfinite(value):
        return float(value)
    raise bp.BcapError(bp.DISP_E_TYPEMISMATCH, f'{value!r} is not a number')


def as_int(variant) -> int:
    """Return an integer (see `as_number`); a real must be integral."""
    value = as_number(variant)
    if value != int(value):
        raise bp.BcapError(bp.DISP_E_TYPEMISMATCH, f'{value} is not an integer')
    return int(value)


def as_text(variant) -> str:
    """Return a string from a BSTR or a number."""
    value = _scalar(variant)
    if isinstance(value, (str, int, float)) and not isinstance(value, bool):
        return str(value)
    raise bp.BcapError(bp.DISP_E_TYPEMISMATCH, f'{value!r} is not a string')


def as_numbers(variant) -> list:
    """Return the numbers of a numeric array or a VARIANT array of numbers."""
    if not isinstance(variant, Variant) or not variant.is_array or variant.vt == VT.ARRAY | VT.UI1:
        raise bp.BcapError(bp.DISP_E_TYPEMISMATCH, 'a pose must be an array of numbers')
    if variant.vt == VT.ARRAY | VT.VARIANT:
        return [as_number(v) for v in variant.value]
    return [as_number(Variant(variant.vt & ~VT.ARRAY, v)) for v in variant.value]


def as_int_list(variant) -> list:
    """Integers of an array, or a one-element list of a scalar."""
    if isinstance(variant, Variant) and variant.is_array:
        return [int(x) for x in as_numbers(variant)]
    return [as_int(variant)]


# --- clients and deferred replies ----------------------------------------------------------

@dataclass(eq=False)
class Client:
    """One b-CAP client (a TCP connection or a UDP peer), as the controller sees it.

    wdt_s [s]: ServiceStart's WDT (keep-alive interval, and how long an arm holder may stay
    silent); invoke_timeout_s [s]: longest call; last_seen [s]: when last heard, on the
    server's controller clock (wall time, or simulation time when the owner paces it).
    """

    name: str
    wdt_s: float = 0.0
    invoke_timeout_s: float = 180.0
    last_seen: float = field(default_factory=time.monotonic)


class Deferred:
    """A reply the control cycle gives later (a synchronous slvMove)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._result = None
        self._callback = None

    def then(self, callback) -> None:
        """Call `callback(hresult, value)` once resolved (at once if it already is)."""
        with self._lock:
            if self._result is None:
                self._callback = callback
                return
        callback(*self._result)

    def resolve(self, hresult: int, value) -> None:
        """Resolve with an HRESULT and a reply value."""
        with self._lock:
            if self._result is not None:
                return
            self._result = (hresult, value)
            callback = self._callback
        if callback is not None:
            callback(hresult, value)


@dataclass
class _Handle:
    kind: str       # 'controller', 'robot', 'variable'
    client: Client
    payload: object = None
    index: int = 0  # the ID of a global variable


@dataclass
class _Target:
    """A checked command: joints [rad] and the flange pose (4x4, base_link, m)."""

    q: np.ndarray
    pose: np.ndarray
    #: The P pose the robot reports: the command itself for a P command (no round-off).
    p: tuple
    fig: int


class Rc8Controller:
    """The RC8 state machine and its VS-087 (thread-safe; the server calls in from any thread).

    cycle_s [s]: control cycle; workspace_min_m, workspace_max_m [m, base_link]: motion space
    of the flange; max_speed_m_s [m/s], max_rotation_deg_s [deg/s]: largest commanded flange
    speeds; initial_position_m [m, base_link] and orientation (RX, RY, RZ [deg], FIG): where
    the robot starts; max_empty_cycles: cycles without a pose tolerated while moving;
    on_pose(t_s, position_m): called with every position the robot takes (cycle thread).
    """

    def __init__(self, cycle_s: float = CYCLE_S, workspace_min_m=(-0.8, -0.2, -1.4),
                 workspace_max_m=(0.8, 1.2, -0.5), max_speed_m_s: float = 2.0,
                 max_rotation_deg_s: float = 360.0, initial_position_m=START,
                 orientation=DEFAULT_ORIENTATION, type_name: str = 'VS-087',
                 max_empty_cycles: int = 0, on_pose=None):
        self.cycle_s = cycle_s
        self._ws_min = np.asarray(workspace_min_m, float)
        self._ws_max = np.asarray(workspace_max_m, float)
        self._max_step_m = max_speed_m_s * cycle_s
        self._max_turn_rad = np.radians(max_rotation_deg_s) * cycle_s
        self._max_joint_step = JOINT_SPEED_LIMITS * cycle_s
        self._max_joint_step_change = JOINT_ACCEL_LIMITS * cycle_s**2
        self.type_name = type_name
        self.on_pose = on_pose
        self.max_empty_cycles = max_empty_cycles
        start = kin.pose_from_p([*np.asarray(initial_position_m, float) * MM_PER_M,
                                 *orientation[:3]])
        self._q = kin.inverse(start, np.zeros(6), fig=int(orientation[3]))
        self._flange = kin.forward(self._q)
        self._fig = kin.figure(self._q)
        self._p = (*map(float, np.asarray(initial_position_m, float) * MM_PER_M),
                   *map(float, orientation))
        self._lock = threading.RLock()
        self._pose_arrived = threading.Condition(self._lock)
        self._handles = {}
        self._next_handle = 1
        self._globals = {}
        self._servo = False
        self._holder = None
        self._mode = 0
        self._send_format = 0
        self._recv_format = POSE_P
        self._timestamp_us = False
        self._ext_speed = [100.0, 100.0, 100.0]
        self._errors = []
        self._moving = False
        self._empty_run = 0
        self._hold_cycles = 0
        self._step = np.zeros(6)  # joint change of the last command taken [rad per cycle]
        self._buffer = []
        self._latest = None
        self._sync = None  # (target, Deferred) of a synchronous slvMove
        self._motion = None  # (path, Deferred) of a Robot_Move
        self._motion_done = []
        self._tick = 0
        # The newest poses only (bounded: 2**20 cycles = 2.3 h at 8 ms).
        self._log_t, self._log_pose = deque(maxlen=LOG_SIZE), deque(maxlen=LOG_SIZE)
        self.moves = 0
        #: Control cycles that found no pose while the robot was moving.
        self.missed_cycles = 0

    # --- clients and handles ---------------------------------------------------------------
    def service_start(self, client: Client, option: str) -> None:
        """ServiceStart: WDT [ms] (at least 80) and InvokeTimeout [ms] from the option string."""
        wdt = _option(option, 'WDT')
        timeout = _option(option, 'InvokeTimeout')
        if (wdt is not None and wdt < 80) or (timeout is not None and timeout < 80):
            raise bp.BcapError(bp.E_INVALIDARG, 'WDT and InvokeTimeout are at least 80 ms')
        client.wdt_s = wdt / 1000.0 if wdt is not None else 0.0
        client.invoke_timeout_s = timeout / 1000.0 if timeout is not None else 180.0

    def release_client(self, client: Client, expired: bool = False) -> None:
        """Forget a client that went away: its handles; its arm and mode (the robot stops)."""
        with self._lock:
            self._handles = {h: v for h, v in self._handles.items() if v.client is not client}
            if self._holder is client:
                self._end_motion(E_CONNECTION_EXPIRED if expired else E_MOVE_HALTED)
                if expired and (self._mode or self._moving):
                    self._set_error(E_CONNECTION_EXPIRED)
                elif self._mode and self._moving:
                    self._set_error(bp.E_BUF_EMPTY)
                self._leave_mode()
                self._holder = None

    def holds_arm(self, client: Client) -> bool:
        """Tell whether `client` holds the arm."""
        return self._holder is client

    def _new_handle(self, client, kind, payload=None, index=0) -> Variant:
        with self._lock:
            if len(self._handles) >= 1000:  # BCAP_OBJECT_MAX of DENSO's server
                raise bp.BcapError(bp.E_MAX_OBJECT)
            handle = self._next_handle
            self._next_handle = self._next_handle % 0x7FFFFFFF + 1
            self._handles[handle] = _Handle(kind, client, payload, index)
            return Variant(VT.I4, handle)

    def _handle(self, client, handle, kind) -> _Handle:
        entry = self._handles.get(as_int(handle))
        if entry is None or entry.kind != kind or entry.client is not client:
            raise bp.BcapError(bp.E_HANDLE)
        return entry

    def connect(self, client, name, provider, machine, option) -> Variant:
        """Controller_Connect -> controller handle (I4)."""
        for arg in (name, provider, machine, option):
            if not _empty(arg):
                as_text(arg)
        return self._new_handle(client, 'controller')

    def get_robot(self, client, controller, name, option) -> Variant:
        """Controller_GetRobot -> robot handle (I4); the one robot answers to any name."""
        self._handle(client, controller, 'controller')
        return self._new_handle(client, 'robot')

    def get_names(self, client, controller, kind: str) -> Variant:
        """Controller_GetRobotNames / GetTaskNames / ... -> BSTR array."""
        self._handle(client, controller, 'controller')
        return Variant(VT.ARRAY | VT.BSTR, ('Arm',) if kind == 'robot' else ())

    def get_variable(self, client, owner, name, scope: str) -> Variant:
        """Open a variable (Controller_/Robot_GetVariable) -> handle (I4); unknown: E_INVALIDARG."""
        self._handle(client, owner, scope)
        text = as_text(name).upper()
        index = 0
        if scope == 'controller' and not text.startswith('@'):
            kind, index = _global_name(text)
            text = kind
        with self._lock:
            self._read(scope, text, index)  # unknown names fail here
        return self._new_handle(client, 'variable', (scope, text), index)

    def release(self, client, handle, kind: str) -> None:
        """Controller_Disconnect / Robot_Release / Variable_Release."""
        entry = self._handle(client, handle, kind)
        with self._lock:
            self._handles = {h: v for h, v in self._handles.items() if v is not entry}

    def get_value(self, client, handle) -> Variant:
        """Variable_GetValue."""
        entry = self._handle(client, handle, 'variable')
        with self._lock:
            return self._read(*entry.payload, entry.index)

    def put_value(self, client, handle, value) -> None:
        """Variable_PutValue."""
        entry = self._handle(client, handle, 'variable')
        with self._lock:
            self._write(client, *entry.payload, entry.index, value)

    def get_id(self, client, handle) -> Variant:
        """Variable_GetID: the index of a global variable."""
        return Variant(VT.I4, self._handle(client, handle, 'variable').index)

    def put_id(self, client, handle, value) -> None:
        """Variable_PutID: point a global variable handle at another index."""
        entry = self._handle(client, handle, 'variable')
        if entry.payload[1] not in GLOBALS:
            raise bp.BcapError(bp.E_NOTIMPL)
        index = as_int(value)
        if not 0 <= index < 10000:
            raise bp.BcapError(bp.E_INVALIDARG)
        entry.index = index

    # --- variables ---------------------------------------------------------------------------
    def _read(self, scope: str, name: str, index: int = 0) -> Variant:
        if scope == 'robot':
            angles = self._angles()
            values = {
                '@CURRENT_POSITION': lambda: self._p_variant(),
                '@HIGH_CURRENT_POSITION': lambda: self._p_variant(),
                '@CURRENT_ANGLE': lambda: Variant(VT.ARRAY | VT.R8, angles),
                '@HIGH_CURRENT_ANGLE': lambda: Variant(VT.ARRAY | VT.R8, angles),
                '@CURRENT_TRANS': lambda: Variant(VT.ARRAY | VT.R8, self._t_pose()),
                '@SERVO_ON': lambda: Variant(VT.BOOL, self._servo),
                '@TYPE_NAME': lambda: Variant(VT.BSTR, self.type_name),
                '@SPEED': lambda: Variant(VT.R4, 100.0), '@ACCEL': lambda: Variant(VT.R4, 100.0),
                '@DECEL': lambda: Variant(VT.R4, 100.0),
                '@EXTSPEED': lambda: Variant(VT.R4, self._ext_speed[0]),
            }
        else:
            if name in GLOBALS:
                vt, size = GLOBALS[name]
                default = {VT.BOOL: False, VT.I4: 0, VT.R4: 0.0, VT.R8: 0.0, VT.BSTR: ''}
                stored = self._globals.get((name, index))
                if stored is None:
                    stored = Variant(vt, (0.0,) * size if size else default[vt])
                return stored
            values = {
                '@ERROR_CODE': lambda: Variant(VT.I4, i4(self.error_code)),
                '@EMERGENCY_STOP': lambda: Variant(VT.BOOL, False),
                '@MODE': lambda: Variant(VT.I4, 3), '@LOCK': lambda: Variant(VT.BOOL, False),
                '@VERSION': lambda: Variant(VT.BSTR, CONTROLLER_VERSION),
                '@CURRENT_TIME': lambda: Variant(VT.DATE, bp.unix_to_ole(time.time())),
            }
        if name not in values:
            raise bp.BcapError(bp.E_INVALIDARG, f'no variable {name}')
        return values[name]()

    def _write(self, client, scope: str, name: str, index: int, value) -> None:
        if scope == 'robot' and name == '@SERVO_ON':
            self._set_servo(client, as_number(value) != 0)
        elif scope == 'robot' and name == '@EXTSPEED':
            self._set_speed(client, [as_number(value)])
        elif scope == 'controller' and name == '@ERROR_CODE':
            if as_int(value) == 0:
                self._errors.clear()
        elif scope == 'controller' and name in GLOBALS:
            vt, size = GLOBALS[name]
            if size:
                numbers = as_numbers(value)
                if len(numbers) != size:
                    raise bp.BcapError(bp.E_INVALIDARG, f'{name} takes {size} values')
                stored = Variant(vt, tuple(numbers))
            elif vt == VT.BSTR:
                stored = Variant(vt, as_text(value))
            elif vt == VT.BOOL:
                stored = Variant(vt, as_number(value) != 0)
            else:
                stored = Variant(vt, as_int(value) if vt == VT.I4 else as_number(value))
            self._globals[(name, index)] = stored
        else:
            raise bp.BcapError(bp.E_ACCESSDENIED, f'{name} is read-only')

    def _check_holder(self, client) -> None:
        """While the arm is held, only its holder may change servo, mode and speed."""
        if self._holder is not None and self._holder is not client:
            raise bp.BcapError(bp.E_ACCESSDENIED, 'another client holds the arm')

    def _set_servo(self, client, on: bool) -> None:
        self._check_holder(client)
        if on and self._errors:
            raise bp.BcapError(self.error_code)
        if not on and self._servo and (self._mode or self._moving):
            self._stop_motion()
            self._set_error(E_MOTOR_OFF)
        self._servo = on

    def _set_speed(self, client, values) -> None:
        self._check_holder(client)
        if not values or not all(0 < v <= 100 for v in values[:3]):
            raise bp.BcapError(bp.E_INVALIDARG, 'speed, accel and decel are 0 < % <= 100')
        self._ext_speed[:len(values[:3])] = values[:3]

    # --- errors ------------------------------------------------------------------------------
    @property
    def error_code(self) -> int:
        """The latest current error (0: none)."""
        return self._errors[0][0] if self._errors else 0

    def raise_error(self, code: int, text: str = '') -> None:
        """Enter an error (the robot stops where it is); also for fault injection."""
        with self._lock:
            self._set_error(code, text)

    def _set_error(self, code: int, text: str = '') -> None:
        code &= 0xFFFFFFFF
        text = text or ERROR_TEXT.get(code, f'Controller error {bp.hresult_name(code)}.')
        self._errors.insert(0, (code, text))  # GetCurErrorInfo(0) is the newest
        del self._errors[MAX_ERRORS:]
        self._leave_mode()  # an error ends slave mode: later slvMoves get E_NOT_SLAVE_MODE
        LOG.info('fake RC8 error 0x%08X: %s', code, text)

    def _stop_motion(self) -> None:
        self._moving = False
        self._buffer, self._latest, self._hold_cycles = [], None, 0
        self._step = np.zeros(6)
        self._pose_arrived.notify_all()

    def _leave_mode(self) -> None:
        self._mode = 0
        self._stop_motion()

    def controller_execute(self, client, controller, command, param) -> Variant | None:
        """Run Controller_Execute: ClearError, GetCurErrorCount, GetCurErrorInfo(i), ...

        and GetErrorDescription(code).
        """
        self._handle(client, controller, 'controller')
        command = as_text(command)
        command = CONTROLLER_COMMANDS.get(command.lower(), command)
        with self._lock:
            if command == 'ClearError':
                self._errors.clear()
                return None
            if command == 'GetCurErrorCount':
                return Variant(VT.I4, len(self._errors))
            if command == 'GetCurErrorInfo':
                index = 0 if _empty(param) else as_int(param)
                if not self._errors and index == 0:
                    return _error_info(0, '')
                if not 0 <= index < len(self._errors):
                    raise bp.BcapError(bp.E_INVALIDARG, f'no current error {index}')
                return _error_info(*self._errors[index])
            if command == 'GetErrorDescription':
                code = as_int(param) & 0xFFFFFFFF
                text = ERROR_TEXT.get(code) or bp.HRESULT_NAMES.get(code)
                return Variant(VT.BSTR, text or f'Error 0x{code:08X}.')
        raise bp.BcapError(bp.E_NOTIMPL, f'Controller_Execute {command}')

    # --- robot commands ------------------------------------------------------------------------
    def robot_execute(self, client, robot, command, param):
        """Robot_Execute; -> a reply Variant, None, or a `Deferred` (synchronous slvMove)."""
        self._handle(client, robot, 'robot')
        command = as_text(command)
        command = ROBOT_COMMANDS.get(command.lower(), command)
        with self._lock:
            if command == 'slvMove':
                return self._slv_move(client, param)
            if command == 'slvGetMode':
                return Variant(VT.I4, self._mode)
            if command == 'slvChangeMode':
                return self._change_mode(client, as_int(param))
            if command in ('HighCurJntEx', 'CurJnt', 'CurPos', 'CurTrn'):
                return self._current(command)
            if command == 'GetSrvState':
                return Variant(VT.I4, int(self._servo))
            if self._mode:
                raise bp.BcapError(bp.E_SLAVE_MODE_FORBIDDEN, command)
            handler = {'TakeArm': self._take_arm, 'GiveArm': self._give_arm,
                       'Motor': self._motor, 'ExtSpeed': self._ext_speed_command,
                       'slvSendFormat': self._send_format_command,
                       'slvRecvFormat': self._recv_format_command}.get(command)
            if handler is None:
                raise bp.BcapError(bp.E_NOTIMPL, f'Robot_Execute {command}')
            return handler(client, param)

    def robot_halt(self, client, robot) -> None:
        """Robot_Halt from any client (DENSO's driver halts on its monitoring connection).

        It stops the robot: a Robot_Move ends with E_MOVE_HALTED, a slave-mode stream is left.
        """
        self._handle(client, robot, 'robot')
        with self._lock:
            if self._mode:
                self._leave_mode()
            self._end_motion(E_MOVE_HALTED)

    def robot_move(self, client, robot, comp, pose, option) -> Deferred:
        """Robot_Move in normal mode; -> a Deferred answered when the robot arrives.

        comp 1: PTP (joints interpolated), 2: CP (a straight line, the orientation turned
        evenly); pose: a BSTR such as "@P P(x, y, z, rx, ry, rz, fig)", "J(j1, .., j6)",
        "T(...)", a global variable "@E J1" (DENSO's RC8 sample), or a VARIANT array [values,
        type (1 P, 2 J, 3 T: UNVERIFIED), pass]. Speed:
        ExtSpeed % of the joint speed limits (PTP) or of 250 mm/s and 60 deg/s (CP).
        """
        self._handle(client, robot, 'robot')
        comp = as_int(comp)
        with self._lock:
            if self._mode:
                raise bp.BcapError(bp.E_SLAVE_MODE_FORBIDDEN, 'Robot_Move')
            if self._holder is not client:
                raise bp.BcapError(bp.E_ACCESSDENIED, 'Robot_Move needs the arm (TakeArm)')
            if not self._servo:
                raise bp.BcapError(E_MOTOR_OFF)
            if self._errors:
                raise bp.BcapError(self.error_code)
            if comp not in (1, 2):
                raise bp.BcapError(bp.E_NOTIMPL, f'Robot_Move interpolation {comp}')
            kind, values = _move_pose(pose, lambda kind, index: self._read(
                'controller', kind, index).value)
            path = self._move_path(comp, kind, values)
            deferred = Deferred()
            self._motion = (path, deferred)
            return deferred

    def _move_path(self, comp: int, kind: str, values) -> list:
        """Plan the per-cycle targets [(q, pose, fig)] of a Robot_Move (lock held)."""
        speed = self._ext_speed[0] / 100.0
        if kind == 'J':
            q1 = np.radians(values[:6])
            pose1 = kin.forward(q1) if kin.within_limits(q1) else None
            fig = kin.figure(q1)
        else:
            pose1 = kin.pose_from_p(values[:6]) if kind == 'P' else _pose_from_t(values)
            size = 7 if kind == 'P' else 10
            fig = int(values[size - 1]) if len(values) >= size else self._fig
            try:
                q1 = kin.inverse(pose1, self._q, fig=fig)
            except kin.KinematicsError as exc:
                raise bp.BcapError(E_OUT_OF_REACH, str(exc)) from None
        if pose1 is None:
            raise bp.BcapError(E_OUT_OF_REACH, 'Command joint angle out of range.')
        self._check_workspace(pose1)
        if comp == 1:
            seconds = float(np.max(np.abs(q1 - self._q) / (JOINT_SPEED_LIMITS * speed)))
            n = max(1, int(np.ceil(seconds / self.cycle_s)))
            qs = [self._q + (q1 - self._q) * (i / n) for i in range(1, n + 1)]
            return [(q, kin.forward(q), kin.figure(q)) for q in qs]
        p0, p1 = self._flange[:3, 3], pose1[:3, 3]
        axis, angle = _axis_angle(self._flange[:3, :3].T @ pose1[:3, :3])
        seconds = max(np.linalg.norm(p1 - p0) / (0.25 * speed),
                      np.degrees(angle) / (60.0 * speed))
        n = max(1, int(np.ceil(seconds / self.cycle_s)))
        path, q = [], self._q
        for i in range(1, n + 1):
            pose = np.eye(4)
            pose[:3, :3] = self._flange[:3, :3] @ _rotation(axis, angle * i / n)
            pose[:3, 3] = p0 + (p1 - p0) * (i / n)
            try:
                q = kin.inverse(pose, q, fig=fig)
            except kin.KinematicsError as exc:
                raise bp.BcapError(E_OUT_OF_REACH, f'CP path: {exc}') from None
            path.append((q, pose, fig))
        return path

    def _end_motion(self, code: int) -> None:
        """End a Robot_Move with `code` (lock held; its reply goes out after the lock)."""
        if self._motion is not None:
            self._motion_done.append((self._motion[1], code))
            self._motion = None

    def _take_arm(self, client, param):
        if self._holder not in (None, client):
            raise bp.BcapError(bp.E_ACCESSDENIED, 'another client holds the arm')
        if not _empty(param):
            values = as_int_list(param)
            if values[0] != 0:
                raise bp.BcapError(bp.E_INVALIDARG, 'the VS-087 has arm group 0 only')
        self._holder = client

    def _give_arm(self, client, param):
        if self._holder is client:
            self._holder = None
        elif self._holder is not None:
            raise bp.BcapError(bp.E_ACCESSDENIED, 'another client holds the arm')

    def _motor(self, client, param):
        self._set_servo(client, as_int_list(param)[0] != 0)

    def _ext_speed_command(self, client, param):
        self._set_speed(client, as_numbers(param) if isinstance(param, Variant) and
                        param.is_array else [as_number(param)])

    def _send_format_command(self, client, param):
        fmt = as_int(param)
        if fmt & ~(SEND_HANDIO | SEND_MINIIO | SEND_USERIO):
            raise bp.BcapError(bp.E_INVALIDARG, f'send format 0x{fmt:X}')
        if fmt & SEND_USERIO:
            raise bp.BcapError(bp.E_NOTIMPL, 'user I/O is not modelled')
        self._send_format = fmt

    def _recv_format_command(self, client, param):
        values = as_int_list(param) + [0]
        fmt, unit = values[0], values[1]
        extra = RECV_TIME | RECV_HANDIO | RECV_CURRENT | RECV_MINIIO | RECV_USERIO
        if fmt & 0xF not in RECV_POSE or fmt & ~(0xF | extra) or unit not in (0, 1):
            raise bp.BcapError(bp.E_INVALIDARG, f'receive format 0x{fmt:X}, unit {unit}')
        if fmt & RECV_USERIO:
            raise bp.BcapError(bp.E_NOTIMPL, 'user I/O is not modelled')
        self._recv_format, self._timestamp_us = fmt, bool(unit)

    def _change_mode(self, client, mode: int):
        self._pose_arrived.notify_all()  # an owner in lockstep re-checks the mode
        if self._holder is not client:
            raise bp.BcapError(bp.E_ACCESSDENIED, 'slvChangeMode needs the arm (TakeArm)')
        if mode == 0:
            self._leave_mode()
            return None
        if mode & 0xFF not in POSE_SIZE or mode & ~0xFF not in (BUFFERED, ASYNC, SYNC):
            raise bp.BcapError(bp.E_INVALIDARG, f'slave mode 0x{mode:X}')
        if not self._servo:
            raise bp.BcapError(E_MOTOR_OFF)
        if self._errors:
            raise bp.BcapError(self.error_code)
        self._leave_mode()
        self._mode = mode
        return None

    def _slv_move(self, client, param):
        """SlvMove (lock held): checks in the RC8's order, then the mode's timing."""
        if not self._mode:
            raise bp.BcapError(bp.E_NOT_SLAVE_MODE)
        if self._holder is not client:
            raise bp.BcapError(bp.E_ACCESSDENIED)
        if self._errors:
            raise bp.BcapError(self.error_code)
        if not self._servo:
            raise bp.BcapError(E_MOTOR_OFF)
        values = self._pose_values(param)
        self.moves += 1
        timing = self._mode & ~0xFF
        if timing == SYNC:
            if self._sync is not None:
                raise bp.BcapError(bp.E_BUF_FULL)
            deferred = Deferred()
            self._sync = (values, deferred)
            self._pose_arrived.notify_all()
            return deferred
        if timing == ASYNC:
            self._latest = values
            return self._state()
        if len(self._buffer) >= BUFFER_SIZE:
            raise bp.BcapError(bp.E_BUF_FULL)
        self._buffer.append(values)
        if len(self._buffer) == BUFFER_SIZE:
            return Success(bp.S_BUF_FULL, self._state())
        return self._state()

    def _pose_values(self, param) -> np.ndarray:
        """Return the pose of a slvMove argument: an array, or [array, I/O values] with I/O."""
        if isinstance(param, Variant) and param.vt == VT.ARRAY | VT.VARIANT and param.value \
                and isinstance(param.value[0], Variant) and param.value[0].is_array:
            expected = 1 + bool(self._send_format & SEND_MINIIO) + \
                bool(self._send_format & SEND_HANDIO)
            if len(param.value) != expected:
                raise bp.BcapError(bp.E_INVALIDARG, f'slvMove takes {expected} values')
            for extra in param.value[1:]:
                as_int(extra)
            param = param.value[0]
        values = np.asarray(as_numbers(param), float)
        size = POSE_SIZE[self._mode & 0xFF]
        if len(values) not in (size, size + 1) and not (
                self._mode & 0xFF == POSE_J and 6 <= len(values) <= size + 1):
            raise bp.BcapError(bp.E_INVALIDARG, f'slvMove takes {size} (+1) values')
        return values

    # --- the control cycle -------------------------------------------------------------------
    def hold_cycle(self) -> None:
        """Let the next empty cycle pass (the controller still had a pose: fault injection)."""
        with self._lock:
            self._hold_cycles += 1

    def run_cycle(self, t_s: float) -> None:
        """Run one control cycle at controller time `t_s` [s] (its clock counts real cycles)."""
        applied, deferred = None, None
        with self._lock:
            self._tick = max(self._tick + 1, int(round(t_s / self.cycle_s)))
            sync, self._sync = self._sync, None
            if self._mode and not self._errors:
                timing = self._mode & ~0xFF
                if timing == SYNC:
                    values = sync[0] if sync else None
                elif timing == ASYNC:
                    values, self._latest = self._latest, None
                else:
                    values = self._buffer.pop(0) if self._buffer else None
                applied = self._take(values, t_s)
            elif self._motion is not None:
                applied = self._step_motion(t_s)
            done, self._motion_done = self._motion_done, []
            if sync is not None:
                deferred = sync[1]
                code = self.error_code or (bp.S_OK if self._mode else bp.E_NOT_SLAVE_MODE)
                if not self._servo and not self.error_code:
                    code = E_MOTOR_OFF
                reply = (code, self._state())
        if deferred is not None:
            deferred.resolve(*reply)
        for waiting, code in done:
            waiting.resolve(code, None)
        if applied is not None and self.on_pose is not None:
            self.on_pose(t_s, applied)

    def _step_motion(self, t: float):
        """One cycle of a Robot_Move (lock held); -> the position taken [m] or None."""
        if self._errors or not self._servo:
            self._end_motion(self.error_code or E_MOTOR_OFF)
            return None
        path = self._motion[0]
        q, pose, fig = path.pop(0)
        self._q, self._flange, self._fig = q, pose, fig
        self._p = tuple(kin.p_from_pose(pose, fig))
        self._log_t.append(t)
        self._log_pose.append(self._p)
        if not path:
            self._end_motion(bp.S_OK)
        return pose[:3, 3].copy()

    def wait_for_sync_pose(self, timeout_s: float) -> bool:
        """Wait up to `timeout_s` [s, wall] for the client's next pose in synchronous mode.

        For an owner on simulated time: call it before `run_cycle` so the cycle runs in
        lockstep with the client. Returns at once outside synchronous slave mode or with an
        error; False when the pose did not come.
        """
        with self._pose_arrived:
            return self._pose_arrived.wait_for(
                lambda: (self._sync is not None or self._errors
                         or (self._mode & ~0xFF) != SYNC), timeout_s)

    def _take(self, values, t: float):
        """Check a commanded pose and move the robot to it (lock held); -> position [m] or None."""
        if values is None:
            if self._hold_cycles:
                self._hold_cycles -= 1
            elif self._moving:
                self.missed_cycles += 1
                self._empty_run += 1
                if self._empty_run > self.max_empty_cycles:
                    self._set_error(bp.E_BUF_EMPTY)
            return None
        self._empty_run = 0
        try:
            target = self._target(values)
        except bp.BcapError as exc:
            self._set_error(exc.hresult, exc.message)
            return None
        step = float(np.linalg.norm(target.pose[:3, 3] - self._flange[:3, 3]))
        self._moving = bool(step > 1e-9 or np.any(np.abs(target.q - self._q) > 1e-9))
        self._step = target.q - self._q
        self._q, self._flange, self._p, self._fig = target.q, target.pose, target.p, target.fig
        self._log_t.append(t)
        self._log_pose.append(self._p_pose())
        return target.pose[:3, 3].copy()

    def _target(self, values) -> _Target:
        """Joints and pose of a command, after the controller's checks (raises BcapError)."""
        kind = self._mode & 0xFF
        if kind == POSE_J:
            q = np.radians(values[:6])
            if not kin.within_limits(q):
                j = int(np.argmax((q < kin.JOINT_LIMITS[:, 0]) | (q > kin.JOINT_LIMITS[:, 1])))
                raise bp.BcapError(E_JOINT_RANGE + j)
            pose, fig = kin.forward(q), kin.figure(q)
        else:
            if kind == POSE_P:
                pose, fig = kin.pose_from_p(values[:6]), int(values[6])
            else:
                pose, fig = _pose_from_t(values), int(values[9])
            if not np.all(np.isfinite(pose)):
                raise bp.BcapError(E_OUT_OF_REACH)
            self._check_workspace(pose)
            if fig != self._fig:
                raise bp.BcapError(E_FIGURE_JUMP)
            try:
                q = kin.inverse(pose, self._q, fig=fig)
            except kin.KinematicsError as exc:
                raise bp.BcapError(E_OUT_OF_REACH, str(exc)) from None
        self._check_workspace(pose)
        position = pose[:3, 3]
        if np.linalg.norm(position - self._flange[:3, 3]) > self._max_step_m:
            raise bp.BcapError(E_SPEED_LIMIT)
        if kin.rotation_angle(pose, self._flange) > self._max_turn_rad:
            raise bp.BcapError(E_SPEED_LIMIT, 'Command rotation speed exceeds the limit.')
        too_fast = np.abs(q - self._q) > self._max_joint_step
        if np.any(too_fast):
            raise bp.BcapError(E_JOINT_SPEED + int(np.argmax(too_fast)))
        # Over consecutive commands (a cycle a tolerant controller let pass empty is no
        # stop); from rest after a stop or on entering slave mode.
        jerked = np.abs(q - self._q - self._step) > self._max_joint_step_change
        if np.any(jerked):
            raise bp.BcapError(E_JOINT_ACCEL + int(np.argmax(jerked)))
        p = tuple(map(float, values[:7])) if kind == POSE_P else \
            tuple(kin.p_from_pose(pose, fig))
        return _Target(q, pose, p, fig)

    def _check_workspace(self, pose) -> None:
        position = pose[:3, 3]
        if np.any(position < self._ws_min) or np.any(position > self._ws_max):
            raise bp.BcapError(E_WORKSPACE)

    # --- the robot's state -------------------------------------------------------------------
    def _angles(self) -> tuple:
        return (*np.degrees(self._q), 0.0, 0.0)

    def _p_pose(self) -> tuple:
        return self._p

    def _p_variant(self) -> Variant:
        return Variant(VT.ARRAY | VT.R8, self._p_pose())

    def _t_pose(self) -> tuple:
        f = self._flange
        return (*(f[:3, 3] * MM_PER_M), *f[:3, 1], *f[:3, 2], float(self._fig))

    def _current(self, command: str) -> Variant:
        if command == 'HighCurJntEx':  # [time stamp, J1..J8] (DENSO's driver drops the first)
            stamp = self._tick * self.cycle_s * 1e3
            return Variant(VT.ARRAY | VT.R8, (stamp, *self._angles()))
        if command == 'CurJnt':
            return Variant(VT.ARRAY | VT.R8, self._angles())
        if command == 'CurPos':
            return self._p_variant()
        return Variant(VT.ARRAY | VT.R8, self._t_pose())

    def _state(self) -> Variant:
        """Build the slvMove reply in the receive format."""
        fmt = self._recv_format
        values = []
        for part in RECV_POSE[fmt & 0xF]:
            values += {'P': self._p_pose, 'J': self._angles, 'T': self._t_pose}[part]()
        pose = Variant(VT.ARRAY | VT.R8, tuple(values))
        if not fmt & (RECV_TIME | RECV_HANDIO | RECV_CURRENT | RECV_MINIIO):
            return pose
        items = []
        if fmt & RECV_TIME:
            stamp = self._tick * self.cycle_s * (1e6 if self._timestamp_us else 1e3)
            items.append(Variant(VT.I4, i4(int(round(stamp)))))
        items.append(pose)
        if fmt & RECV_MINIIO:
            items.append(Variant(VT.I4, 0))
        if fmt & RECV_HANDIO:
            items.append(Variant(VT.I4, 0))
        if fmt & RECV_CURRENT:
            items.append(Variant(VT.ARRAY | VT.R8, (0.0,) * 8))
        return Variant(VT.ARRAY | VT.VARIANT, tuple(items))

    # --- what tests and the twin read --------------------------------------------------------
    def commanded_endpoint(self) -> np.ndarray:
        """Latest commanded flange position [m, base_link] (thread-safe)."""
        with self._lock:
            return self._flange[:3, 3].copy()

    def joints(self) -> np.ndarray:
        """Return the robot's joint angles [rad] (6,)."""
        with self._lock:
            return self._q.copy()

    def pose_log(self) -> tuple[np.ndarray, np.ndarray]:
        """Every pose the robot took (the newest LOG_SIZE): times [s] (K,), P poses (K, 7)."""
        with self._lock:
            return np.array(self._log_t), np.array(self._log_pose).reshape(-1, 7)

    @property
    def slave_mode(self) -> int:
        """The slave mode word (0: not in slave mode)."""
        return self._mode

    @property
    def arm_taken(self) -> bool:
        """True while a client holds the arm."""
        return self._holder is not None

    @property
    def servo_on(self) -> bool:
        """True while the servo is on."""
        return self._servo

    def handle_count(self, client: Client | None = None) -> int:
        """Count the handles open (of one client, or all)."""
        with self._lock:
            return sum(client is None or h.client is client for h in self._handles.values())


@dataclass(frozen=True)
class Success:
    """A success reply with an HRESULT other than S_OK (S_BUF_FULL)."""

    hresult: int
    value: Variant


def _empty(param) -> bool:
    """Return whether `param` is no argument: none, VT_EMPTY, VT_NULL or a blank BSTR.

    DENSO WAVE's RC8 samples send "" for none (Takearm "", CurJnt "").
    """
    return param is None or (isinstance(param, Variant) and (
        param.vt in (VT.EMPTY, VT.NULL) or (param.vt == VT.BSTR and not param.value.strip())))


def _error_info(code: int, text: str) -> Variant:
    return Variant(VT.ARRAY | VT.VARIANT, (Variant(VT.I4, i4(code)), Variant(VT.BSTR, text)))


def _option(text: str, key: str) -> float | None:
    """Read a numeric `KEY=value` of a ServiceStart option string (None when absent)."""
    for part in text.split(','):
        name, _, value = part.partition('=')
        if name.strip().lower() == key.lower() and value.strip():
            try:
                return float(value)
            except ValueError:
                raise bp.BcapError(bp.E_INVALIDARG, f'{key}={value!r}') from None
    return None


def _global_name(text: str) -> tuple[str, int]:
    """('I', 3) of 'I3'; ('I', 0) of the wildcard 'I*' DENSO's driver opens."""
    for kind in sorted(GLOBALS, key=len, reverse=True):
        if text.startswith(kind):
            rest = text[len(kind):]
            if rest == '*':
                return kind, 0
            if rest.isdigit():
                return kind, int(rest)
    raise bp.BcapError(bp.E_INVALIDARG, f'no variable {text}')


def _move_pose(pose, stored) -> tuple[str, np.ndarray]:
    """('P' | 'J' | 'T', values) of a Robot_Move pose (BSTR or [values, type, pass]).

    stored(kind, index): the values of global variable P, J or T `index` ("@E J1").
    """
    if isinstance(pose, Variant) and pose.vt == VT.BSTR:
        match = re.fullmatch(r'\s*(?:@\w+\s+)?([PJT])\s*\(([^)]*)\)\s*', pose.value, re.I)
        variable = re.fullmatch(r'\s*(?:@\w+\s+)?([PJT])(\d+)\s*', pose.value, re.I)
        if variable is not None:
            kind = variable.group(1).upper()
            values = np.array(stored(kind, int(variable.group(2))), float)
        elif match is None:
            raise bp.BcapError(bp.E_INVALIDARG, f'pose {pose.value!r}')
        else:
            kind = match.group(1).upper()
            try:
                values = np.array([float(x) for x in match.group(2).split(',')])
            except ValueError:
                raise bp.BcapError(bp.E_INVALIDARG, f'pose {pose.value!r}') from None
    elif isinstance(pose, Variant) and pose.vt == VT.ARRAY | VT.VARIANT and \
            len(pose.value) >= 2:
        kind = {1: 'P', 2: 'J', 3: 'T'}.get(as_int(pose.value[1]))
        if kind is None:
            raise bp.BcapError(bp.E_INVALIDARG, 'pose type 1 (P), 2 (J) or 3 (T)')
        values = np.array(as_numbers(pose.value[0]))
    else:
        raise bp.BcapError(bp.DISP_E_TYPEMISMATCH, 'a pose is a BSTR or [values, type, pass]')
    need = {'P': 6, 'J': 6, 'T': 9}[kind]
    if not need <= len(values) <= need + 2 or not np.all(np.isfinite(values)):
        raise bp.BcapError(bp.E_INVALIDARG, f'a {kind} pose takes {need} or more values')
    return kind, values


def _axis_angle(rotation: np.ndarray) -> tuple[np.ndarray, float]:
    """Axis (3,) and angle [rad] of a 3x3 rotation."""
    angle = float(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0)))
    if angle < 1e-9:
        return np.array([0.0, 0.0, 1.0]), 0.0
    if np.pi - angle < 1e-6:  # a half turn: the axis from the symmetric part
        axis = np.sqrt(np.maximum((np.diag(rotation) + 1) / 2, 0.0))
        signs = np.sign(rotation[0, 1:3]) if axis[0] > 1e-6 else [1.0, np.sign(rotation[1, 2])]
        axis[1:] *= np.where(np.asarray(signs) == 0, 1.0, signs)
        return axis / np.linalg.norm(axis), angle
    axis = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0],
                     rotation[1, 0] - rotation[0, 1]]) / (2 * np.sin(angle))
    return axis, angle


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: the 3x3 rotation about a unit `axis` by `angle` [rad]."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def _pose_from_t(values) -> np.ndarray:
    """4x4 pose [m] of a T pose: X, Y, Z [mm], O (tool y axis), A (tool z axis), FIG."""
    o, a = np.asarray(values[3:6], float), np.asarray(values[6:9], float)
    if abs(np.linalg.norm(o) - 1) > 1e-3 or abs(np.linalg.norm(a) - 1) > 1e-3 or \
            abs(o @ a) > 1e-3:
        raise bp.BcapError(E_OUT_OF_REACH, 'T pose vectors are not orthonormal.')
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = np.cross(o, a), o, a
    pose[:3, 3] = np.asarray(values[:3], float) / MM_PER_M
    return pose
