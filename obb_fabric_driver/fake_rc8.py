"""A fake DENSO RC8 controller: a b-CAP server over TCP and UDP for tests and the digital twin.

It behaves like an RC8 for everything the bridge uses (shared/reference/bcap.md): handles,
`@SERVO_ON`, TakeArm/GiveArm, slvSendFormat/slvRecvFormat, slvChangeMode/slvGetMode, slvMove
in buffered, asynchronous and synchronous P-pose modes on its own control cycle (8 ms), the
"position command buffer is empty" error when the stream starves while the robot moves,
workspace and speed limits raising controller errors, ClearError and GetCurErrorInfo, the robot
and controller variables, and S_EXECUTING keep-alives and E_BUSY_PROC like the real service.

The fake robot tracks its command exactly: the commanded P pose is the robot's pose. P-pose
X, Y, Z [mm] in the robot base frame = base_link position [m] * 1000, so `commanded_endpoint()`
[m, base_link] and the `on_pose(t_s, position_m)` callback give the twin its robot endpoint.
It has no kinematics: J and T poses are not implemented and `@CURRENT_ANGLE` is a fixed pose.

Fault hooks for tests (`inject`): kill the controller mid-stream, garbage bytes before or
instead of a reply, an error reply, slow replies, E_BUF_FULL. It binds to loopback by default.
"""

import argparse
import logging
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from obb_fabric.cell_geometry import START
from obb_fabric_driver import bcap_protocol as bp
from obb_fabric_driver.bcap_protocol import VT, FuncId, Variant
from obb_fabric_driver.cycle_clock import PACERS, make_realtime
from obb_fabric_driver.p_pose import MM_PER_M, P_POSE_SIZE, position_m

LOG = logging.getLogger(__name__)

# Controller errors of the fake's limits. UNVERIFIED placeholders: the RC8's own codes for
# "out of motion space" and "speed limit" were not found in public sources.
E_WORKSPACE = 0x84204051
E_SPEED_LIMIT = 0x84204052
ERROR_TEXT = {
    bp.E_BUF_EMPTY: 'Position command buffer is empty.',
    E_WORKSPACE: 'Command position out of the motion space.',
    E_SPEED_LIMIT: 'Command speed exceeds the limit.',
}
#: Slave-mode timing bits of the mode word.
BUFFERED, ASYNC, SYNC = 0x000, 0x100, 0x200
_POSE_TYPE_P = 1
_RECV_TIMESTAMP = 0x10
#: Tool pointing down, figure 5: the fake's default orientation (RX, RY, RZ [deg], FIG).
DEFAULT_ORIENTATION = (180.0, 0.0, 180.0, 5.0)
#: @CURRENT_ANGLE of the fake (it has no kinematics) [deg, J1..J8].
HOME_ANGLES = (0.0, 30.0, 90.0, 0.0, 60.0, 0.0, 0.0, 0.0)
BUFFER_SIZE = 10
GARBAGE = b'\x00\x01\xff\xff\x7f\x00\x04garbage\x01\x02'
FAULT_KINDS = ('kill', 'garbage', 'garbage_only', 'error', 'slow', 'buf_full')


@dataclass
class Fault:
    """A fault injected into slvMove calls number after_moves+1 .. after_moves+count.

    kind: 'kill' (the controller dies: every socket reset, no reply), 'garbage' (garbage bytes
    before the reply), 'garbage_only' (garbage instead of the reply), 'error' (reply `hresult`
    and enter that error state), 'slow' (reply `delay_s` [s] late), 'buf_full' (E_BUF_FULL, the
    pose is not taken).
    """

    kind: str
    after_moves: int = 0
    count: int = 1
    hresult: int = bp.E_FAIL
    delay_s: float = 0.0
    garbage: bytes = GARBAGE

    def hits(self, move_number: int) -> bool:
        """Tell whether it applies to the `move_number`-th slvMove (1-based)."""
        return self.after_moves < move_number <= self.after_moves + self.count


@dataclass
class _Reply:
    hresult: int = bp.S_OK
    value: object = None
    delay_s: float = 0.0
    prefix: bytes = b''
    replace: bytes | None = None
    kill: bool = False
    #: The control cycle will answer (a synchronous slvMove).
    deferred: bool = False


@dataclass
class _Pending:
    """A synchronous slvMove waiting for the next control cycle to answer it."""

    pose: np.ndarray
    conn: object
    packet: bp.Packet
    reply: _Reply


class _Connection:
    """One client (a TCP socket or a UDP peer): one request runs at a time.

    Requests run in the receiving thread; a synchronous slvMove is answered by the control
    cycle and a slow reply by a timer thread, and any request arriving meanwhile gets
    E_BUSY_PROC, as on the real service.
    """

    def __init__(self, server, send, sock=None):
        self.server = server
        self.send = send
        self.sock = sock
        self.wdt_s = 0.0
        self.invoke_timeout_s = 180.0
        self.busy = False
        self.current_serial = 0
        self.replies = {}  # serial -> reply bytes, for UDP retries

    def submit(self, packet: bp.Packet) -> None:
        """Run a request, or answer E_BUSY_PROC while another one runs."""
        if packet.reserved and packet.reserved in self.replies:
            self.send(self.replies[packet.reserved])  # a UDP retry of an answered call
            return
        if packet.reserved and packet.reserved == self.current_serial:
            return  # a UDP retry of the call still running
        if self.busy:
            self.send(bp.encode_packet(packet.serial, bp.E_BUSY_PROC))
            return
        self.busy = True
        self.current_serial = packet.serial
        reply = self.server.execute(self, packet)
        if not reply.deferred:
            self.finish(packet, reply)

    def finish(self, packet: bp.Packet, reply: _Reply) -> None:
        """Answer a request now, or from a timer thread when its reply is delayed."""
        if reply.kill:
            self.server.kill()
        elif reply.delay_s > 0:
            threading.Thread(target=self._answer_late, args=(packet, reply), daemon=True).start()
        else:
            self._send_reply(packet, reply)

    def _answer_late(self, packet: bp.Packet, reply: _Reply) -> None:
        """Wait out an injected delay, sending S_EXECUTING every WDT, then answer."""
        delay = reply.delay_s
        if delay > self.invoke_timeout_s:
            delay, reply = self.invoke_timeout_s, _Reply(bp.E_TIMEOUT)
        end = time.monotonic() + delay
        try:
            while (left := end - time.monotonic()) > 0:
                if self.wdt_s and left > self.wdt_s:
                    time.sleep(self.wdt_s)
                    self.send(bp.encode_packet(packet.serial, bp.S_EXECUTING))
                else:
                    time.sleep(left)
        except OSError:
            pass
        self._send_reply(packet, reply)

    def _send_reply(self, packet: bp.Packet, reply: _Reply) -> None:
        if reply.replace is not None:
            data = reply.replace
        else:
            args = [] if reply.value is None else [reply.value]
            try:
                data = bp.encode_packet(packet.serial, reply.hresult, args)
            except bp.ProtocolError:
                data = bp.encode_packet(packet.serial, bp.E_UNEXPECTED)
            self.replies[packet.serial] = data
            if len(self.replies) > 16:
                self.replies.pop(next(iter(self.replies)))
            data = reply.prefix + data
        self.busy = False  # before sending: the client may send its next request at once
        try:
            self.send(data)
        except OSError:
            pass  # the client went away


def _i4(code: int) -> int:
    """Return an HRESULT as a signed 32-bit integer (the I4 of @ERROR_CODE)."""
    return struct.unpack('<i', struct.pack('<I', code & 0xFFFFFFFF))[0]


def _option(text: str, key: str, default: float) -> float:
    """Read a numeric `KEY=value` from a ServiceStart option string."""
    for part in text.split(','):
        name, _, value = part.partition('=')
        if name.strip().lower() == key.lower() and value.strip():
            return float(value)
    return default


class FakeRc8:
    """The fake controller. Use as a context manager or call start() and stop().

    host, port: where TCP and UDP listen (port 0: a free port, see `.port`); cycle_s [s]:
    control cycle; workspace_min_m, workspace_max_m [m, base_link]: the controller's motion
    space; max_speed_m_s [m/s]: largest commanded endpoint speed; initial_position_m
    [m, base_link]; pacing: 'deadline' or the naive 'sleep' (benchmark baseline);
    max_empty_cycles: cycles without a pose tolerated while moving before E_BUF_EMPTY (0: none,
    the strict RC8 behaviour; a loaded test machine may need 1-2, the benchmark counts them);
    on_pose(t_s, position_m): called on every pose the robot takes (from the cycle thread);
    self_paced: run the control cycle on a thread (False: the owner calls `run_cycle`).
    """

    def __init__(self, host: str = '127.0.0.1', port: int = 5007, udp: bool = True,
                 cycle_s: float = 0.008, workspace_min_m=(-0.8, -0.2, -1.4),
                 workspace_max_m=(0.8, 1.2, -0.5), max_speed_m_s: float = 2.0,
                 initial_position_m=START, orientation=DEFAULT_ORIENTATION,
                 type_name: str = 'VS-087', pacing: str = 'deadline', max_empty_cycles: int = 0,
                 on_pose=None, self_paced: bool = True):
        self.host, self._port, self._udp_enabled = host, port, udp
        self.cycle_s = cycle_s
        self._ws_min = np.asarray(workspace_min_m, float) * MM_PER_M
        self._ws_max = np.asarray(workspace_max_m, float) * MM_PER_M
        self._max_step_mm = max_speed_m_s * MM_PER_M * cycle_s
        self.type_name = type_name
        self._pacer = PACERS[pacing](cycle_s)
        self.on_pose = on_pose
        self._self_paced = self_paced
        self._max_empty = max_empty_cycles
        self._empty_run = 0
        self._lock = threading.RLock()
        self._pose_arrived = threading.Condition(self._lock)
        self._pose = np.array([*np.asarray(initial_position_m, float) * MM_PER_M, *orientation])
        self._servo = False
        self._arm_owner = None
        self._mode = 0
        self._recv_format = _POSE_TYPE_P
        self._timestamp_us = False
        self._ext_speed = 100.0
        self._error = 0
        self._error_text = ''
        self._moving = False
        self._sync_waiter = None
        self._latest = None
        self._buffer = []
        self._hold_cycles = 0
        self._handles = {}
        self._next_handle = 1
        self._faults = []
        self._log_t, self._log_pose = [], []
        self._t0 = time.perf_counter()
        self._tick = 0
        self.moves = 0
        #: Control cycles that found no pose while the robot was moving (missed by the client).
        self.missed_cycles = 0
        self.killed = False
        self._running = False
        self._sockets = []
        self._connections = []
        self._threads = []

    # --- life cycle --------------------------------------------------------------------------
    @property
    def port(self) -> int:
        """The port TCP (and UDP) listen on."""
        return self._port

    def start(self) -> 'FakeRc8':
        """Bind, then start the listener and control-cycle threads."""
        tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        tcp.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        tcp.bind((self.host, self._port))
        tcp.listen(4)
        self._port = tcp.getsockname()[1]
        self._sockets.append(tcp)
        self._running = True
        self._spawn(self._accept, tcp)
        if self._udp_enabled:
            udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            udp.bind((self.host, self._port))
            self._sockets.append(udp)
            self._spawn(self._serve_udp, udp)
        self._t0 = time.perf_counter()
        if self._self_paced:
            self._spawn(self._run_cycles)
        return self

    def _spawn(self, target, *args) -> None:
        thread = threading.Thread(target=target, args=args, daemon=True, name='fake_rc8')
        thread.start()
        self._threads.append(thread)

    def stop(self) -> None:
        """Close every socket and stop every thread."""
        self._running = False
        self._close_sockets(reset=False)
        for thread in self._threads:
            thread.join(timeout=1.0)

    def __enter__(self) -> 'FakeRc8':
        """Start the server."""
        return self.start()

    def __exit__(self, *exc) -> None:
        """Stop the server."""
        self.stop()

    def kill(self) -> None:
        """Kill the controller: every connection reset, nothing answered any more.

        The robot keeps its cycle, so a stream that was moving starves (E_BUF_EMPTY) and stops.
        """
        self.killed = True
        self._close_sockets(reset=True)

    def _close_sockets(self, reset: bool) -> None:
        for conn in list(self._connections):
            if conn.sock is not None and reset:
                try:  # linger 0: close() sends RST, like a controller that lost power
                    conn.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER,
                                         struct.pack('ii', 1, 0))
                except OSError:
                    pass
            self._drop(conn)
        for sock in self._sockets:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
        self._sockets.clear()

    def _drop(self, conn: _Connection) -> None:
        """Forget a client that went away: release its handles and the arm (robot stops)."""
        with self._lock:
            if conn not in self._connections:
                return
            self._connections.remove(conn)
            self._handles = {h: v for h, v in self._handles.items() if v[1] is not conn}
            if self._arm_owner is conn:
                if self._mode and self._moving:
                    self._set_error(bp.E_BUF_EMPTY)
                self._mode, self._arm_owner, self._moving = 0, None, False
                self._pose_arrived.notify_all()
        if conn.sock is not None:
            conn.sock.close()

    # --- transports --------------------------------------------------------------------------
    def _accept(self, listener: socket.socket) -> None:
        while self._running:
            try:
                sock, addr = listener.accept()
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            lock = threading.Lock()

            def send(data, sock=sock, lock=lock):
                with lock:
                    sock.sendall(data)
            conn = _Connection(self, send, sock)
            with self._lock:
                self._connections.append(conn)
            self._spawn(self._serve_tcp, conn)

    def _serve_tcp(self, conn: _Connection) -> None:
        stream = bp.PacketStream()
        try:
            while data := conn.sock.recv(65536):
                for packet in stream.feed(data):
                    conn.submit(packet)
        except OSError:
            pass
        self._drop(conn)

    def _serve_udp(self, sock: socket.socket) -> None:
        peers = {}
        while self._running:
            try:
                data, addr = sock.recvfrom(65536)
            except OSError:
                return
            conn = peers.get(addr)
            if conn is None or conn not in self._connections:
                conn = _Connection(self, lambda d, a=addr: sock.sendto(d, a))
                peers[addr] = conn
                with self._lock:
                    self._connections.append(conn)
            for packet in bp.decode_datagram(data):
                conn.submit(packet)

    # --- requests ----------------------------------------------------------------------------
    def inject(self, kind: str, after_moves: int = 0, count: int = 1, **kw) -> Fault:
        """Inject a fault into upcoming slvMove calls (see `Fault`); counted from now."""
        if kind not in FAULT_KINDS:
            raise ValueError(f'fault kind {kind!r} not one of {FAULT_KINDS}')
        fault = Fault(kind, self.moves + after_moves, count, **kw)
        with self._lock:
            self._faults.append(fault)
        return fault

    def execute(self, conn: _Connection, packet: bp.Packet) -> _Reply:
        """Run one request (called from the connection's worker)."""
        args = [bp.from_variant(a) for a in packet.args]
        try:
            return self._dispatch(conn, packet, args)
        except bp.BcapError as exc:
            return _Reply(exc.hresult)
        except (IndexError, TypeError, ValueError, AttributeError, KeyError) as exc:
            LOG.debug('bad arguments to %s: %s', packet.code, exc)
            return _Reply(bp.E_INVALIDARG)
        except Exception:  # a bug here must not kill the connection's thread
            LOG.exception('fake_rc8 failed on function %s', packet.code)
            return _Reply(bp.E_UNEXPECTED)

    def _dispatch(self, conn, packet, args) -> _Reply:
        func = packet.code
        if func == FuncId.SERVICE_START:
            option = args[0] if args else ''
            wdt_ms = _option(option, 'WDT', 0.0)
            conn.wdt_s = max(wdt_ms, 80.0) / 1000.0 if wdt_ms else 0.0  # 80 ms at least
            conn.invoke_timeout_s = _option(option, 'InvokeTimeout', 180000.0) / 1000.0
            return _Reply()
        if func == FuncId.SERVICE_STOP:
            with self._lock:
                self._handles = {h: v for h, v in self._handles.items() if v[1] is not conn}
            return _Reply()
        if func == FuncId.CONTROLLER_CONNECT:
            return _Reply(value=self._new_handle('controller', conn, 'RC8'))
        if func == FuncId.CONTROLLER_GET_ROBOT:
            self._handle(args[0], 'controller')
            return _Reply(value=self._new_handle('robot', conn, args[1] or 'Arm'))
        if func == FuncId.CONTROLLER_GET_ROBOT_NAMES:
            return _Reply(value=Variant(VT.ARRAY | VT.BSTR, ('Arm',)))
        if func in (FuncId.CONTROLLER_GET_VARIABLE, FuncId.ROBOT_GET_VARIABLE):
            scope = 'controller' if func == FuncId.CONTROLLER_GET_VARIABLE else 'robot'
            self._handle(args[0], scope)
            self._read_variable(scope, args[1])  # unknown names fail here
            return _Reply(value=self._new_handle('variable', conn, (scope, args[1])))
        if func in (FuncId.CONTROLLER_DISCONNECT, FuncId.ROBOT_RELEASE, FuncId.VARIABLE_RELEASE):
            kind = {FuncId.CONTROLLER_DISCONNECT: 'controller', FuncId.ROBOT_RELEASE: 'robot',
                    FuncId.VARIABLE_RELEASE: 'variable'}[func]
            self._handle(args[0], kind)
            with self._lock:
                del self._handles[args[0]]
            return _Reply()
        if func == FuncId.VARIABLE_GET_VALUE:
            return _Reply(value=self._read_variable(*self._handle(args[0], 'variable')))
        if func == FuncId.VARIABLE_PUT_VALUE:
            self._write_variable(*self._handle(args[0], 'variable'), args[1])
            return _Reply()
        if func == FuncId.CONTROLLER_EXECUTE:
            self._handle(args[0], 'controller')
            return _Reply(value=self._controller_command(args[1], args[2]))
        if func == FuncId.ROBOT_EXECUTE:
            self._handle(args[0], 'robot')
            return self._robot_command(conn, packet, args[1], args[2])
        raise bp.BcapError(bp.E_NOTIMPL)

    def _new_handle(self, kind: str, conn, payload) -> int:
        with self._lock:
            handle = self._next_handle
            self._next_handle += 1
            self._handles[handle] = (kind, conn, payload)
            return handle

    def _handle(self, handle, kind: str):
        with self._lock:
            entry = self._handles.get(handle)
        if entry is None or entry[0] != kind:
            raise bp.BcapError(bp.E_HANDLE)
        return entry[2]

    # --- variables ---------------------------------------------------------------------------
    def _read_variable(self, scope: str, name: str):
        name = name.upper()
        with self._lock:
            if scope == 'robot':
                values = {
                    '@CURRENT_POSITION': Variant(VT.ARRAY | VT.R8, tuple(self._pose)),
                    '@HIGH_CURRENT_POSITION': Variant(VT.ARRAY | VT.R8, tuple(self._pose)),
                    '@CURRENT_ANGLE': Variant(VT.ARRAY | VT.R8, HOME_ANGLES),
                    '@HIGH_CURRENT_ANGLE': Variant(VT.ARRAY | VT.R8, HOME_ANGLES),
                    '@SERVO_ON': Variant(VT.BOOL, self._servo),
                    '@TYPE_NAME': Variant(VT.BSTR, self.type_name),
                    '@SPEED': Variant(VT.R4, 100.0), '@ACCEL': Variant(VT.R4, 100.0),
                    '@DECEL': Variant(VT.R4, 100.0), '@EXTSPEED': Variant(VT.R4, self._ext_speed),
                }
            else:
                values = {
                    '@ERROR_CODE': Variant(VT.I4, _i4(self._error)),
                    '@EMERGENCY_STOP': Variant(VT.BOOL, False),
                    '@MODE': Variant(VT.I4, 3), '@LOCK': Variant(VT.BOOL, False),
                }
        if name not in values:
            raise bp.BcapError(bp.E_INVALIDARG)
        return values[name]

    def _write_variable(self, scope: str, name: str, value) -> None:
        name = name.upper()
        with self._lock:
            if scope == 'robot' and name == '@SERVO_ON':
                if value and self._error:
                    raise bp.BcapError(self._error)
                self._servo = bool(value)
            elif scope == 'robot' and name == '@EXTSPEED':
                self._ext_speed = float(value)
            elif scope == 'controller' and name == '@ERROR_CODE':
                if value == 0:
                    self._clear_error()
            else:
                raise bp.BcapError(bp.E_ACCESSDENIED)

    # --- commands ----------------------------------------------------------------------------
    def _set_error(self, code: int) -> None:
        """Enter an error state (lock held): the robot stops where it is."""
        self._error = code
        self._pose_arrived.notify_all()
        self._error_text = ERROR_TEXT.get(code, f'Controller error {bp.hresult_name(code)}.')
        self._moving = False
        LOG.info('fake_rc8 error 0x%08X: %s', code, self._error_text)

    def _clear_error(self) -> None:
        self._error, self._error_text = 0, ''

    def _controller_command(self, command: str, param):
        if command == 'ClearError':
            with self._lock:
                self._clear_error()
            return None
        if command == 'GetCurErrorInfo':
            with self._lock:
                return Variant(VT.ARRAY | VT.VARIANT,
                               (Variant(VT.I4, _i4(self._error)),
                                Variant(VT.BSTR, self._error_text)))
        raise bp.BcapError(bp.E_NOTIMPL)

    def _robot_command(self, conn, packet, command: str, param) -> _Reply:
        with self._lock:
            if command == 'slvMove':
                return self._slv_move(conn, packet, param)
            if command == 'slvGetMode':
                return _Reply(value=self._mode)
            if command == 'slvChangeMode':
                return self._change_mode(conn, int(param))
            if self._mode:
                raise bp.BcapError(bp.E_SLAVE_MODE_FORBIDDEN)
            if command == 'TakeArm':
                if self._arm_owner not in (None, conn):
                    raise bp.BcapError(bp.E_ACCESSDENIED)
                self._arm_owner = conn
            elif command == 'GiveArm':
                if self._arm_owner is conn:
                    self._arm_owner = None
            elif command == 'Motor':
                on = param[0] if isinstance(param, list) else param
                self._write_variable('robot', '@SERVO_ON', bool(on))
            elif command == 'ExtSpeed':
                self._ext_speed = float(param[0] if isinstance(param, list) else param)
            elif command == 'slvSendFormat':
                if int(param) != 0:
                    raise bp.BcapError(bp.E_NOTIMPL)  # the fake takes poses without I/O
            elif command == 'slvRecvFormat':
                fmt, unit = (param + [0])[:2] if isinstance(param, list) else (param, 0)
                if int(fmt) & ~_RECV_TIMESTAMP != _POSE_TYPE_P:
                    raise bp.BcapError(bp.E_NOTIMPL)  # the fake answers P poses only
                self._recv_format, self._timestamp_us = int(fmt), bool(unit)
            else:
                raise bp.BcapError(bp.E_NOTIMPL)
            return _Reply()

    def _change_mode(self, conn, mode: int) -> _Reply:
        self._pose_arrived.notify_all()  # an owner in lockstep re-checks the mode
        if self._arm_owner not in (None, conn):
            raise bp.BcapError(bp.E_ACCESSDENIED)  # another client holds the arm
        if mode == 0:
            self._mode, self._moving, self._buffer, self._latest = 0, False, [], None
            return _Reply()
        if mode & 0xFF not in (1, 2, 3) or mode & ~0xFF not in (BUFFERED, ASYNC, SYNC):
            raise bp.BcapError(bp.E_INVALIDARG)
        if mode & 0xFF != _POSE_TYPE_P:
            raise bp.BcapError(bp.E_NOTIMPL)  # no kinematics for J and T poses
        if self._arm_owner is not conn or not self._servo:
            raise bp.BcapError(bp.E_ACCESSDENIED)
        if self._error:
            raise bp.BcapError(self._error)
        self._mode, self._moving, self._buffer, self._latest = mode, False, [], None
        return _Reply()

    def _slv_move(self, conn, packet, pose) -> _Reply:
        """Run slvMove (lock held): checks, faults, then the mode's timing."""
        if not self._mode:
            raise bp.BcapError(bp.E_NOT_SLAVE_MODE)
        if self._arm_owner is not conn:
            raise bp.BcapError(bp.E_ACCESSDENIED)
        if self._error:
            raise bp.BcapError(self._error)
        if not isinstance(pose, list) or len(pose) != P_POSE_SIZE:
            raise bp.BcapError(bp.E_INVALIDARG)
        self.moves += 1
        fault = next((f for f in self._faults if f.hits(self.moves)), None)
        extra = {}
        if fault is not None:
            if fault.kind == 'kill':
                return _Reply(kill=True)
            if fault.kind == 'error':
                self._set_error(fault.hresult)
                return _Reply(fault.hresult)
            if fault.kind == 'buf_full':
                self._hold_cycles += 1  # the controller still holds a pose for this cycle
                return _Reply(bp.E_BUF_FULL)
            extra = {'garbage': {'prefix': fault.garbage},
                     'garbage_only': {'replace': fault.garbage},
                     'slow': {'delay_s': fault.delay_s}}[fault.kind]
        pose = np.asarray(pose, float)
        timing = self._mode & ~0xFF
        if timing == SYNC:
            if self._sync_waiter is not None:
                raise bp.BcapError(bp.E_BUF_FULL)
            self._sync_waiter = _Pending(pose, conn, packet, _Reply(**extra))
            self._pose_arrived.notify_all()
            return _Reply(deferred=True)
        if timing == ASYNC:
            self._latest = pose
        elif len(self._buffer) >= BUFFER_SIZE:
            return _Reply(bp.E_BUF_FULL)
        else:
            self._buffer.append(pose)
        return _Reply(value=self._state_value(), **extra)

    def _state_value(self) -> Variant:
        """Build the slvMove reply in the receive format: P pose, timestamp if asked."""
        pose = Variant(VT.ARRAY | VT.R8, tuple(self._pose))
        if not self._recv_format & _RECV_TIMESTAMP:
            return pose
        t = self._tick * self.cycle_s * (1e6 if self._timestamp_us else 1e3)
        return Variant(VT.ARRAY | VT.VARIANT, (Variant(VT.I4, _i4(int(round(t)))), pose))

    # --- the control cycle -------------------------------------------------------------------
    def _run_cycles(self) -> None:
        while self._running:
            self.run_cycle(self._pacer.wait() - self._t0)

    def run_cycle(self, t_s: float) -> None:
        """Run one control cycle at controller time `t_s` [s].

        The cycle thread calls it every `cycle_s` of wall time; with `self_paced=False` the
        owner (the digital twin, on its simulation clock) calls it instead.
        """
        applied = None
        with self._lock:
            # The controller's clock counts real cycles, also those a late loop lost.
            self._tick = max(self._tick + 1, int(round(t_s / self.cycle_s)))
            waiter, self._sync_waiter = self._sync_waiter, None
            if self._mode and not self._error:
                applied = self._cycle(waiter.pose if waiter else None, t_s)
            if waiter is not None:
                idle = bp.S_OK if self._mode else bp.E_NOT_SLAVE_MODE
                waiter.reply.hresult = self._error or idle
                waiter.reply.value = self._state_value()
        if waiter is not None:
            waiter.conn.finish(waiter.packet, waiter.reply)
        if applied is not None and self.on_pose is not None:
            self.on_pose(t_s, applied)

    def wait_for_sync_pose(self, timeout_s: float) -> bool:
        """Wait up to `timeout_s` [s, wall] for the client's next pose in synchronous mode.

        For an owner that runs the cycles on simulated time (`self_paced=False`): it calls this
        before `run_cycle` so that the simulated controller cycles in lockstep with the client
        and a client held up by the host's load does not starve the stream. Returns at once
        outside synchronous slave mode or with an error; False when the pose did not come.
        """
        with self._pose_arrived:
            return self._pose_arrived.wait_for(
                lambda: (self._sync_waiter is not None or self._error
                         or (self._mode & ~0xFF) != SYNC), timeout_s)

    def _cycle(self, sync_pose, t: float):
        """One control cycle in slave mode (lock held); returns the position taken [m] or None."""
        timing = self._mode & ~0xFF
        if timing == SYNC:
            pose = sync_pose
        elif timing == ASYNC:
            pose, self._latest = self._latest, None
        else:
            pose = self._buffer.pop(0) if self._buffer else None
        if pose is None:
            if self._hold_cycles:
                self._hold_cycles -= 1
            elif self._moving:
                self.missed_cycles += 1
                self._empty_run += 1
                if self._empty_run > self._max_empty:
                    self._set_error(bp.E_BUF_EMPTY)
            return None
        self._empty_run = 0
        step = float(np.linalg.norm(pose[:3] - self._pose[:3]))
        if np.any(pose[:3] < self._ws_min) or np.any(pose[:3] > self._ws_max):
            self._set_error(E_WORKSPACE)
            return None
        if step > self._max_step_mm:
            self._set_error(E_SPEED_LIMIT)
            return None
        self._pose = pose
        self._moving = step > 1e-6
        self._log_t.append(t)
        self._log_pose.append(pose)
        return position_m(pose)

    # --- what tests and the twin read --------------------------------------------------------
    def commanded_endpoint(self) -> np.ndarray:
        """Latest commanded endpoint position [m, base_link] (thread-safe)."""
        with self._lock:
            return position_m(self._pose)

    def pose_log(self) -> tuple[np.ndarray, np.ndarray]:
        """Every pose the robot took: times [s since start] (K,) and P poses (K, 7)."""
        with self._lock:
            poses = np.array(self._log_pose).reshape(-1, P_POSE_SIZE)
            return np.array(self._log_t), poses

    @property
    def error_code(self) -> int:
        """The controller's current error (0: none)."""
        return self._error

    @property
    def slave_mode(self) -> int:
        """The slave mode word (0: not in slave mode)."""
        return self._mode

    @property
    def arm_taken(self) -> bool:
        """True while a client holds the arm."""
        return self._arm_owner is not None

    @property
    def late_cycles(self) -> int:
        """Control cycles the fake itself ran too late for (its pacer skipped them)."""
        return self._pacer.missed


def main(args=None) -> int:
    """Run the fake controller until Ctrl-C (console script `fake_rc8`)."""
    parser = argparse.ArgumentParser(prog='fake_rc8', description=__doc__.splitlines()[0])
    add_arguments(parser)
    options, _ = parser.parse_known_args(args)  # tolerate --ros-args from a launch file
    return serve(options)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Command-line options of the fake controller."""
    parser.add_argument('--host', default='127.0.0.1', help='address to bind (default loopback)')
    parser.add_argument('--port', type=int, default=5007, help='TCP and UDP port (0: any free)')
    parser.add_argument('--no-udp', action='store_true', help='serve TCP only')
    parser.add_argument('--cycle', type=float, default=0.008, help='control cycle [s]')
    parser.add_argument('--pacing', choices=sorted(PACERS), default='deadline',
                        help='control-cycle pacing (sleep: the naive baseline)')
    parser.add_argument('--max-empty-cycles', type=int, default=0,
                        help='empty cycles tolerated while moving before E_BUF_EMPTY')
    parser.add_argument('--realtime', action='store_true',
                        help='run SCHED_FIFO, like a controller (needs the privilege)')


def serve(options) -> int:
    """Serve with the parsed options until interrupted; prints the port it listens on."""
    logging.basicConfig(level=logging.INFO)
    if options.realtime and not make_realtime():
        LOG.warning('SCHED_FIFO not permitted: running with normal priority')
    server = FakeRc8(options.host, options.port, udp=not options.no_udp,
                     cycle_s=options.cycle, pacing=options.pacing,
                     max_empty_cycles=options.max_empty_cycles)
    with server:
        print(f'fake_rc8 listening on {options.host}:{server.port}', flush=True)
        try:
            while not server.killed:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == '__main__':
    sys.exit(main())
