"""A fake DENSO RC8: a thin b-CAP server (TCP and UDP) in front of `rc8_controller`.

The controller model (`Rc8Controller`, no sockets) decides everything an RC8 decides; this
module only frames b-CAP, maps each function ID to a handler (`HANDLERS`), and runs the link
the way DENSO's reference server (bcap_core `bcap_server.c`) does, with the differences noted:
- one request runs at a time per client; a new request meanwhile gets E_BUSY_PROC; S_EXECUTING
  every WDT while a call runs, E_TIMEOUT past InvokeTimeout;
- UDP retries (reserved = the first attempt's serial) are answered from the cached reply under
  the retry's own serial; a retry of a call still running is answered once it ends, under
  the newest serial (the reference answers it E_BUSY_PROC);
- malformed input never stalls a connection: a packet with a good frame but bad contents
  (unknown VT, wrong lengths inside) gets E_INVALIDPACKET and the link goes on; a bad frame
  (no SOH, a length outside 16..`max_request` bytes, no EOT at its end, a packet not completed
  within `frame_timeout_s`) gets E_INVALIDPACKET and the TCP connection is closed (the
  reference closes it too); a bad UDP datagram gets E_INVALIDPACKET;
- an arm holder silent for longer than its WDT (ServiceStart; `holder_timeout_s` when it set
  none) is expired: its connection closed (TCP) or forgotten (UDP), its handles, arm and mode
  released, the robot stopped; idle UDP peers without the arm are forgotten after 10 s
  (the reference's UDP_LIFELIMIT); at most 20 clients of each kind (BCAP_CLIENT_MAX). Silence
  is measured on the controller's clock: wall time when self-paced, the owner's simulation
  time (`run_cycle`) when not, so a twin slower than real time never expires its client;
- buffers are bounded: a request is at most `max_request` bytes, UDP datagrams 504.

The robot tracks its command exactly; P-pose X, Y, Z [mm] = base_link position [m] x 1000, so
`commanded_endpoint()` and `on_pose(t_s, position_m)` give the twin its endpoint.
Fault hooks for tests (`inject`): kill the controller mid-stream, garbage bytes before or
instead of a reply, an error reply, slow replies, E_BUF_FULL. It binds to loopback by default.
"""

import argparse
import gc
import logging
import signal
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass

from obb_fabric_driver import bcap_protocol as bp
from obb_fabric_driver.bcap_protocol import VT, FuncId
from obb_fabric_driver.cycle_clock import CYCLE_S, PACERS, SWITCH_INTERVAL_S, make_realtime
from obb_fabric_driver.rc8_controller import (  # noqa: F401 (re-exported for tests and twin)
    DEFAULT_ORIENTATION,
    E_SPEED_LIMIT,
    E_WORKSPACE,
    Client,
    Deferred,
    Rc8Controller,
    Success,
    as_text,
)

LOG = logging.getLogger(__name__)
GARBAGE = b'\x00\x01\xff\xff\x7f\x00\x04garbage\x01\x02'
FAULT_KINDS = ('kill', 'garbage', 'garbage_only', 'error', 'slow', 'buf_full')
#: Clients of each kind at once, and the idle life of a UDP peer [s] (DENSO's server).
MAX_CLIENTS = 20
UDP_LIFETIME_S = 10.0
#: Largest UDP datagram DENSO's b-CAP library takes [bytes].
MAX_UDP_DATAGRAM = 504
#: Pseudo function ID of a well-framed request whose contents do not decode.
BAD_CONTENTS = -1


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


def _arg(args, i):
    return args[i] if i < len(args) else bp.EMPTY


def _h_service_start(ctrl, client, args):
    option = _arg(args, 0)
    ctrl.service_start(client, '' if option.vt == VT.EMPTY else as_text(option))


def _h_service_stop(ctrl, client, args):
    ctrl.release_client(client)


#: Function ID -> handler(controller, client, args) -> reply value (None: no value).
HANDLERS = {
    FuncId.SERVICE_START: _h_service_start,
    FuncId.SERVICE_STOP: _h_service_stop,
    FuncId.CONTROLLER_CONNECT: lambda c, k, a: c.connect(k, *(_arg(a, i) for i in range(4))),
    FuncId.CONTROLLER_DISCONNECT: lambda c, k, a: c.release(k, a[0], 'controller'),
    FuncId.CONTROLLER_GET_ROBOT: lambda c, k, a: c.get_robot(k, a[0], a[1], _arg(a, 2)),
    FuncId.CONTROLLER_GET_VARIABLE: lambda c, k, a: c.get_variable(k, a[0], a[1], 'controller'),
    FuncId.CONTROLLER_GET_ROBOT_NAMES: lambda c, k, a: c.get_names(k, a[0], 'robot'),
    FuncId.CONTROLLER_GET_TASK_NAMES: lambda c, k, a: c.get_names(k, a[0], 'task'),
    FuncId.CONTROLLER_GET_VARIABLE_NAMES: lambda c, k, a: c.get_names(k, a[0], 'variable'),
    FuncId.CONTROLLER_EXECUTE: lambda c, k, a: c.controller_execute(k, a[0], a[1], _arg(a, 2)),
    FuncId.ROBOT_GET_VARIABLE: lambda c, k, a: c.get_variable(k, a[0], a[1], 'robot'),
    FuncId.ROBOT_EXECUTE: lambda c, k, a: c.robot_execute(k, a[0], a[1], _arg(a, 2)),
    FuncId.ROBOT_HALT: lambda c, k, a: c.robot_halt(k, a[0]),
    FuncId.ROBOT_MOVE: lambda c, k, a: c.robot_move(k, a[0], a[1], a[2], _arg(a, 3)),
    FuncId.ROBOT_RELEASE: lambda c, k, a: c.release(k, a[0], 'robot'),
    FuncId.VARIABLE_GET_VALUE: lambda c, k, a: c.get_value(k, a[0]),
    FuncId.VARIABLE_PUT_VALUE: lambda c, k, a: c.put_value(k, a[0], a[1]),
    FuncId.VARIABLE_GET_ID: lambda c, k, a: c.get_id(k, a[0]),
    FuncId.VARIABLE_PUT_ID: lambda c, k, a: c.put_id(k, a[0], a[1]),
    FuncId.VARIABLE_RELEASE: lambda c, k, a: c.release(k, a[0], 'variable'),
}


class _Connection:
    """One client link (a TCP socket or a UDP peer): one request at a time."""

    def __init__(self, server, client: Client, send, sock=None, addr=None):
        self.server, self.client, self.sock, self.addr = server, client, sock, addr
        self._send = send
        self._lock = threading.Lock()
        self.busy_since = None       # monotonic time the running call began
        self.serial = 0              # serial the running call's reply will carry
        self.first_serial = 0        # reserved value of the running call (UDP)
        self.keepalive_at = 0.0
        self.last_reply = None       # (first serial, hresult, args) for UDP retries
        self.closed = False

    def send(self, data: bytes) -> None:
        try:
            self._send(data)
        except OSError:
            pass  # the client went away; the reader or the reaper notices

    def submit(self, packet: bp.Packet) -> None:
        """Run a request, answer a retry, or E_BUSY_PROC while another call runs."""
        self.client.last_seen = self.server.now()
        first = packet.reserved or packet.serial
        with self._lock:
            if self.addr is not None and packet.reserved:
                if self.last_reply is not None and self.last_reply[0] == first:
                    _, code, args = self.last_reply
                    self.send(bp.encode_packet(packet.serial, code, args))
                    return
                if self.busy_since is not None and self.first_serial == first:
                    self.serial = packet.serial  # answer the newest attempt when done
                    return
            if self.busy_since is not None:
                self.send(bp.encode_packet(packet.serial, bp.E_BUSY_PROC))
                return
            self.busy_since = self.keepalive_at = time.monotonic()
            self.serial, self.first_serial = packet.serial, first
        self.server.execute(self, packet)

    def finish(self, hresult: int, value=None, prefix: bytes = b'',
               replace: bytes | None = None) -> None:
        """Answer the running call (from any thread); once."""
        with self._lock:
            if self.busy_since is None:
                return
            self.busy_since = None
            args = [] if value is None else [value]
            try:
                data = bp.encode_packet(self.serial, hresult, args)
            except bp.ProtocolError:
                hresult, args = bp.E_UNEXPECTED, []
                data = bp.encode_packet(self.serial, hresult)
            if self.addr is not None and len(data) > MAX_UDP_DATAGRAM:
                hresult, args = bp.E_TOO_MUCH_DATA, []
                data = bp.encode_packet(self.serial, hresult)
            self.last_reply = (self.first_serial, hresult, args)
            self.client.last_seen = self.server.now()
            self.send(replace if replace is not None else prefix + data)

    def tick(self, now: float) -> None:
        """Keep-alive every WDT while a call runs; E_TIMEOUT past InvokeTimeout."""
        with self._lock:
            busy, serial = self.busy_since, self.serial
        if busy is None:
            return
        if now - busy > self.client.invoke_timeout_s:
            self.finish(bp.E_TIMEOUT)
        elif self.client.wdt_s and now - self.keepalive_at >= self.client.wdt_s:
            self.keepalive_at = now
            self.send(bp.encode_packet(serial, bp.S_EXECUTING))

    @property
    def idle_s(self) -> float:
        """Seconds since the client was last heard or answered, controller clock (0: busy)."""
        if self.busy_since is not None:
            return 0.0
        return self.server.now() - self.client.last_seen


class FakeRc8:
    """The fake controller's server. Use as a context manager or call start() and stop().

    host, port: where TCP and UDP listen (port 0: a free port, see `.port`); pacing:
    'deadline' or the naive 'sleep' (benchmark baseline); self_paced: run the control cycle on
    a thread (False: the owner calls `run_cycle`); max_request [bytes]: largest request;
    frame_timeout_s [s]: longest a started packet may take to arrive; holder_timeout_s [s]:
    how long an arm holder that set no WDT may stay silent (like the WDT, on the controller's
    clock: simulation time when not self-paced). Other keyword arguments go to
    `Rc8Controller` (cycle_s, workspace, speed limits, max_empty_cycles, on_pose, ...).
    """

    def __init__(self, host: str = '127.0.0.1', port: int = 5007, udp: bool = True,
                 pacing: str = 'deadline', self_paced: bool = True, max_request: int = 65536,
                 frame_timeout_s: float = 1.0, holder_timeout_s: float = 0.4, **controller):
        self.host, self._port, self._udp_enabled = host, port, udp
        self.controller = Rc8Controller(**controller)
        self.cycle_s = self.controller.cycle_s
        self._pacer = PACERS[pacing](self.cycle_s)
        self._self_paced = self_paced
        self.max_request = max_request
        self.frame_timeout_s = frame_timeout_s
        self.holder_timeout_s = holder_timeout_s
        self._lock = threading.Lock()
        self._faults = []
        self._moves = 0
        self._t0 = time.perf_counter()
        self._sim_time = 0.0
        self._running = False
        self.killed = False
        self._sockets, self._threads = [], []
        self._tcp, self._udp = [], {}
        #: Clients expired for silence while holding the arm; malformed inputs answered.
        self.expired = 0
        self.malformed = 0

    # --- life cycle --------------------------------------------------------------------------
    def now(self) -> float:
        """Return the controller's clock [s], on which the arm holder's and UDP peers' rules run.

        Wall time (monotonic) when self-paced, else the time of the last `run_cycle` (the
        owner's simulation clock, which stands still while the owner does).
        """
        return time.monotonic() if self._self_paced else self._sim_time

    @property
    def port(self) -> int:
        """The port TCP (and UDP) listen on."""
        return self._port

    def start(self) -> 'FakeRc8':
        """Bind, then start the listener, reaper and control-cycle threads."""
        tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        tcp.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        tcp.bind((self.host, self._port))
        tcp.listen(8)
        self._port = tcp.getsockname()[1]
        self._sockets.append(tcp)
        self._running = True
        self._spawn(self._accept, tcp)
        if self._udp_enabled:
            udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            udp.bind((self.host, self._port))
            self._sockets.append(udp)
            self._spawn(self._serve_udp, udp)
        self._spawn(self._reap)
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
        self._close_all(reset=False)
        for thread in self._threads:
            if thread is not threading.current_thread():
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
        self._close_all(reset=True)

    def _close_all(self, reset: bool) -> None:
        with self._lock:
            conns = self._tcp + list(self._udp.values())
        for conn in conns:
            self._drop(conn, reset=reset)
        for sock in self._sockets:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
        self._sockets.clear()

    def _drop(self, conn: _Connection, reset: bool = False, expired: bool = False) -> None:
        """Forget a client: its handles, arm and mode are released (the robot stops)."""
        with self._lock:
            if conn.closed:
                return
            conn.closed = True
            if conn in self._tcp:
                self._tcp.remove(conn)
            if self._udp.get(conn.addr) is conn:
                del self._udp[conn.addr]
        self.controller.release_client(conn.client, expired=expired)
        if conn.sock is not None:
            if reset:  # linger 0: close() sends RST, like a controller that lost power
                try:
                    conn.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER,
                                         struct.pack('ii', 1, 0))
                except OSError:
                    pass
            try:
                conn.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            conn.sock.close()

    # --- transports --------------------------------------------------------------------------
    def _accept(self, listener: socket.socket) -> None:
        while self._running:
            try:
                sock, addr = listener.accept()
            except OSError:
                return
            with self._lock:
                full = len(self._tcp) >= MAX_CLIENTS
            if full:
                sock.close()
                continue
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
            lock = threading.Lock()

            def send(data, sock=sock, lock=lock):
                with lock:
                    sock.sendall(data)
            conn = _Connection(self, Client(f'tcp:{addr[0]}:{addr[1]}', last_seen=self.now()),
                               send, sock=sock)
            with self._lock:
                self._tcp.append(conn)
            self._spawn(self._serve_tcp, conn)

    def _serve_tcp(self, conn: _Connection) -> None:
        reader = RequestReader(self.max_request)
        conn.sock.settimeout(0.05)
        started = None  # when the pending partial packet began
        try:
            while self._running and not conn.closed:
                try:
                    data = conn.sock.recv(65536)
                except TimeoutError:
                    data = None
                if data == b'':
                    break
                if data:
                    packets, error = reader.feed(data)
                    for packet in packets:
                        conn.submit(packet)
                    if error is not None:
                        self._malformed(conn, error)
                        break
                if reader.pending and started is None:
                    started = time.monotonic()
                elif not reader.pending:
                    started = None
                if started is not None and time.monotonic() - started > self.frame_timeout_s:
                    self._malformed(conn, reader.incomplete())
                    break
        except OSError:
            pass
        self._drop(conn)

    def _malformed(self, conn: _Connection, serial: int) -> None:
        self.malformed += 1
        conn.send(bp.encode_packet(serial, bp.E_INVALIDPACKET))

    def _serve_udp(self, sock: socket.socket) -> None:
        while self._running:
            try:
                data, addr = sock.recvfrom(65536)
            except OSError:
                return
            if addr is None:  # the socket was shut down
                return
            with self._lock:
                conn = self._udp.get(addr)
                if conn is None and len(self._udp) >= MAX_CLIENTS:
                    conn = False
                elif conn is None:
                    conn = _Connection(self, Client(f'udp:{addr[0]}:{addr[1]}',
                                                    last_seen=self.now()),
                                       lambda d, a=addr: sock.sendto(d, a), addr=addr)
                    self._udp[addr] = conn
            serial = _serial_of(data)
            if conn is False:
                _send_to(sock, bp.encode_packet(serial, bp.E_MAX_CONNECT), addr)
                continue
            try:
                if len(data) > MAX_UDP_DATAGRAM:
                    raise bp.ProtocolError('datagram too long')
                packet = decode_request(data)
            except bp.ProtocolError:
                self._malformed(conn, serial)
                continue
            conn.submit(packet)

    def _reap(self) -> None:
        """Keep-alives and call timeouts; expire silent arm holders and idle UDP peers."""
        while self._running:
            time.sleep(0.01)
            now = time.monotonic()
            with self._lock:
                conns = self._tcp + list(self._udp.values())
            for conn in conns:
                conn.tick(now)
                idle = conn.idle_s
                if self.controller.holds_arm(conn.client):
                    if idle > (conn.client.wdt_s or self.holder_timeout_s):
                        LOG.warning('fake RC8: %s silent for %.3f s while holding the arm: '
                                    'expired', conn.client.name, idle)
                        self.expired += 1
                        self._drop(conn, reset=True, expired=True)
                elif conn.addr is not None and idle > UDP_LIFETIME_S:
                    self._drop(conn)

    # --- requests ----------------------------------------------------------------------------
    def inject(self, kind: str, after_moves: int = 0, count: int = 1, **kw) -> Fault:
        """Inject a fault into upcoming slvMove calls (see `Fault`); counted from now."""
        if kind not in FAULT_KINDS:
            raise ValueError(f'fault kind {kind!r} not one of {FAULT_KINDS}')
        with self._lock:
            fault = Fault(kind, self._moves + after_moves, count, **kw)
            self._faults.append(fault)
        return fault

    def _fault(self, packet: bp.Packet) -> Fault | None:
        """Return the fault for this request if it is a slvMove a fault applies to."""
        if packet.code != FuncId.ROBOT_EXECUTE or len(packet.args) < 2:
            return None
        command = packet.args[1]
        if command.vt != VT.BSTR or command.value != 'slvMove':
            return None
        with self._lock:
            self._moves += 1
            return next((f for f in self._faults if f.hits(self._moves)), None)

    def execute(self, conn: _Connection, packet: bp.Packet) -> None:
        """Run one request through its handler and answer it (now or later)."""
        fault = self._fault(packet)
        shape = {}
        if fault is not None:
            if fault.kind == 'kill':
                self.kill()
                return
            if fault.kind == 'error':
                self.controller.raise_error(fault.hresult)
                conn.finish(fault.hresult)
                return
            if fault.kind == 'buf_full':
                self.controller.hold_cycle()
                conn.finish(bp.E_BUF_FULL)
                return
            shape = {'garbage': {'prefix': fault.garbage},
                     'garbage_only': {'replace': fault.garbage}}.get(fault.kind, {})
        if packet.code == BAD_CONTENTS:
            self.malformed += 1
            conn.finish(bp.E_INVALIDPACKET)
            return
        handler = HANDLERS.get(packet.code)
        try:
            if handler is None:
                raise bp.BcapError(bp.E_NOTIMPL, f'function {packet.code}')
            value = handler(self.controller, conn.client, list(packet.args))
        except bp.BcapError as exc:
            conn.finish(exc.hresult)
            return
        except IndexError:  # too few arguments
            conn.finish(bp.E_INVALIDARG)
            return
        except Exception:  # a bug here must never kill the connection
            LOG.exception('fake RC8 failed on function %s', packet.code)
            conn.finish(bp.E_UNEXPECTED)
            return

        def answer(hresult, value):
            if fault is not None and fault.kind == 'slow':
                threading.Timer(fault.delay_s, conn.finish, (hresult, value)).start()
            else:
                conn.finish(hresult, value, **shape)
        if isinstance(value, Deferred):
            value.then(answer)
        elif isinstance(value, Success):
            answer(value.hresult, value.value)
        else:
            answer(bp.S_OK, value)

    # --- the control cycle -------------------------------------------------------------------
    def _run_cycles(self) -> None:
        while self._running:
            self.run_cycle(self._pacer.wait() - self._t0)

    def run_cycle(self, t_s: float) -> None:
        """Run one control cycle at controller time `t_s` [s] (see `Rc8Controller.run_cycle`).

        The cycle thread calls it every `cycle_s` of wall time; with `self_paced=False` the
        owner (the digital twin, on its simulation clock) calls it instead, and `t_s` is then
        the controller's clock for the link rules too (`now`).
        """
        self._sim_time = max(self._sim_time, t_s)
        self.controller.run_cycle(t_s)

    def wait_for_sync_pose(self, timeout_s: float) -> bool:
        """Wait up to `timeout_s` [s, wall] for the next synchronous pose (lockstep owners)."""
        return self.controller.wait_for_sync_pose(timeout_s)

    # --- what tests and the twin read --------------------------------------------------------
    def commanded_endpoint(self):
        """Latest commanded endpoint position [m, base_link] (thread-safe)."""
        return self.controller.commanded_endpoint()

    def pose_log(self):
        """Every pose the robot took: times [s since start] (K,) and P poses (K, 7)."""
        return self.controller.pose_log()

    @property
    def on_pose(self):
        """Return the callback called with (t_s, position_m) on every position the robot takes."""
        return self.controller.on_pose

    @on_pose.setter
    def on_pose(self, callback) -> None:
        self.controller.on_pose = callback

    @property
    def error_code(self) -> int:
        """The controller's current error (0: none)."""
        return self.controller.error_code

    @property
    def slave_mode(self) -> int:
        """The slave mode word (0: not in slave mode)."""
        return self.controller.slave_mode

    @property
    def arm_taken(self) -> bool:
        """True while a client holds the arm."""
        return self.controller.arm_taken

    @property
    def moves(self) -> int:
        """SlvMove requests received."""
        return self._moves

    @property
    def missed_cycles(self) -> int:
        """Control cycles that found no pose while the robot was moving."""
        return self.controller.missed_cycles

    @property
    def late_cycles(self) -> int:
        """Control cycles the fake itself ran too late for (its pacer skipped them)."""
        return self._pacer.missed

    @property
    def clients(self) -> int:
        """Clients connected (TCP) or known (UDP)."""
        with self._lock:
            return len(self._tcp) + len(self._udp)


# --- framing --------------------------------------------------------------------------------

def _serial_of(data: bytes) -> int:
    """Return the serial of a header, or 0 when there is none to read."""
    return struct.unpack_from('<H', data, 5)[0] if len(data) >= 7 and data[0] == bp.SOH else 0


def _send_to(sock, data, addr) -> None:
    try:
        sock.sendto(data, addr)
    except OSError:
        pass


def decode_request(data: bytes) -> bp.Packet:
    """Decode one request; ProtocolError when its frame or contents are bad."""
    return bp.decode_packet(data)


class RequestReader:
    """Frames requests from a TCP byte stream, with bounded memory and no resynchronising.

    `feed` returns the complete packets and, on the first bad frame, the serial to answer
    E_INVALIDPACKET with (then the connection closes); a good frame with bad contents is
    answered E_INVALIDPACKET through `bad_contents` and framing goes on.
    """

    def __init__(self, max_request: int):
        self.max_request = max_request
        self._buf = bytearray()
        self.bad_contents = []

    @property
    def pending(self) -> bool:
        """True while a started packet is incomplete."""
        return bool(self._buf)

    def incomplete(self) -> int:
        """Return the serial of the incomplete packet (for its E_INVALIDPACKET)."""
        return _serial_of(bytes(self._buf))

    def feed(self, data: bytes) -> tuple[list, int | None]:
        """Add bytes; -> (packets, serial of a bad frame or None)."""
        self._buf += data
        packets = []
        while self._buf:
            if self._buf[0] != bp.SOH:
                return packets, 0
            if len(self._buf) < 5:
                break
            (length,) = struct.unpack_from('<I', self._buf, 1)
            if not bp.MIN_PACKET <= length <= self.max_request:
                return packets, _serial_of(bytes(self._buf))
            if len(self._buf) < length:
                break
            frame = bytes(self._buf[:length])
            del self._buf[:length]
            if frame[-1] != bp.EOT:
                return packets, _serial_of(frame)
            try:
                packets.append(decode_request(frame))
            except bp.ProtocolError:
                packets.append(bp.Packet(_serial_of(frame), BAD_CONTENTS))
        return packets, None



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
    parser.add_argument('--cycle', type=float, default=CYCLE_S, help='control cycle [s]')
    parser.add_argument('--pacing', choices=sorted(PACERS), default='deadline',
                        help='control-cycle pacing (sleep: the naive baseline)')
    parser.add_argument('--max-empty-cycles', type=int, default=0,
                        help='empty cycles tolerated while moving before E_BUF_EMPTY '
                             '(0: strict, the default)')
    parser.add_argument('--realtime', action='store_true',
                        help='run SCHED_FIFO, like a controller (needs the privilege)')


def serve(options) -> int:
    """Serve until SIGINT or SIGTERM; prints the port it listens on, then how it ran."""
    logging.basicConfig(level=logging.INFO)
    if options.realtime and not make_realtime():
        LOG.warning('SCHED_FIFO not permitted: running with normal priority')
    server = FakeRc8(options.host, options.port, udp=not options.no_udp,
                     cycle_s=options.cycle, pacing=options.pacing,
                     max_empty_cycles=options.max_empty_cycles)
    with server:
        # Like a controller's firmware, no pauses of its own: what exists now is left out of
        # every garbage collection (a full one took 8 ms here), and its threads hand the
        # interpreter lock over within SWITCH_INTERVAL_S instead of CPython's 5 ms.
        gc.freeze()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        # Set, not inherited: a process started in the background may inherit SIGINT ignored.
        stopping = threading.Event()
        for number in (signal.SIGINT, signal.SIGTERM):
            signal.signal(number, lambda *_: stopping.set())
        print(f'fake_rc8 listening on {options.host}:{server.port}', flush=True)
        while not server.killed and not stopping.wait(0.5):
            pass
    print(f'fake_rc8 stopped: its own control cycle ran late {server.late_cycles} times',
          flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
