"""b-CAP client over TCP or UDP: one call at a time, timeouts, UDP retries, keep-alives.

Pure (sockets only, no ROS). A call sends a request and reads until a reply with the request's
serial whose HRESULT is not S_EXECUTING; each S_EXECUTING keep-alive restarts the reply timeout,
up to an optional hard deadline. A failure HRESULT raises its named exception
(`bcap_protocol.error_from_hresult`); no reply in time raises `ReplyTimeoutError`; a closed or
reset link raises `LinkLostError`, after which the client sends nothing more.

Used as a context manager, the client starts the b-CAP service on entry and on exit releases,
newest first, every handle it obtained (variables, robots, controllers), then stops the service
and closes the socket, whatever happened in between.
"""

import logging
import socket
import threading
import time
from dataclasses import dataclass

from obb_fabric_driver import bcap_protocol as bp

LOG = logging.getLogger(__name__)
DEFAULT_PORT = 5007
#: Service option of DENSO's ROS 2 driver: keep-alive every 400 ms, calls up to 180 s.
DEFAULT_SERVICE_OPTION = ',WDT=400,InvokeTimeout=180000'


class ReplyTimeoutError(bp.BcapTimeoutError):
    """No reply from the controller within the client's timeout (raised locally)."""


@dataclass(frozen=True)
class Endpoint:
    """Where the controller listens: protocol 'tcp' or 'udp', host, port."""

    protocol: str
    host: str
    port: int

    def __str__(self) -> str:
        """Return the connection string `protocol:host:port`."""
        return f'{self.protocol}:{self.host}:{self.port}'


def parse_connection(text: str) -> Endpoint:
    """Parse a connection string `tcp|udp[:ip[:port]]` (default 127.0.0.1, port 5007)."""
    parts = text.strip().split(':')
    protocol = parts[0].lower()
    if protocol not in ('tcp', 'udp') or len(parts) > 3:
        raise ValueError(f'connection {text!r} is not tcp|udp[:ip[:port]]')
    host = parts[1] if len(parts) > 1 and parts[1] else '127.0.0.1'
    port = int(parts[2]) if len(parts) > 2 else DEFAULT_PORT
    if not 0 < port < 65536:
        raise ValueError(f'port {port} out of range')
    return Endpoint(protocol, host, port)


class _Transport:
    """A connected socket that turns received bytes into packets."""

    def __init__(self, sock: socket.socket):
        self._sock = sock
        self._stream = bp.PacketStream()

    @property
    def discarded(self) -> int:
        """Bytes of garbage dropped while resynchronising."""
        return self._stream.discarded

    def send(self, data: bytes) -> None:
        try:
            self._sock.sendall(data)
        except OSError as exc:
            raise bp.LinkLostError(message=f'send failed: {exc}') from exc

    def receive(self, timeout_s: float) -> list:
        """Packets received within `timeout_s` [s] ([] when none came)."""
        self._sock.settimeout(max(timeout_s, 1e-4))
        try:
            data = self._sock.recv(65536)
        except (TimeoutError, BlockingIOError):
            return []
        except OSError as exc:
            raise bp.LinkLostError(message=f'receive failed: {exc}') from exc
        return self._packets(data)

    def _packets(self, data: bytes) -> list:
        if not data:
            raise bp.LinkLostError(message='controller closed the connection')
        return self._stream.feed(data)

    def close(self) -> None:
        self._sock.close()


class _UdpTransport(_Transport):
    """UDP: one packet per datagram; connect() makes the socket ignore other senders."""

    def send(self, data: bytes) -> None:
        if len(data) > bp.MAX_UDP_PACKET:
            raise bp.BcapError(bp.E_TOO_MUCH_DATA, f'{len(data)} bytes exceed a UDP packet')
        super().send(data)

    def _packets(self, data: bytes) -> list:
        return bp.decode_datagram(data)


def open_transport(endpoint: Endpoint, timeout_s: float) -> _Transport:
    """Connect a socket to the controller (TCP: TCP_NODELAY and SO_KEEPALIVE)."""
    try:
        if endpoint.protocol == 'tcp':
            sock = socket.create_connection((endpoint.host, endpoint.port), timeout=timeout_s)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
            return _Transport(sock)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.connect((endpoint.host, endpoint.port))
        return _UdpTransport(sock)
    except OSError as exc:
        raise bp.LinkLostError(message=f'cannot connect to {endpoint}: {exc}') from exc


class BcapClient:
    """A b-CAP session with one controller.

    `timeout_s` [s]: how long a call waits for a reply (UDP: per attempt); `retries`: UDP
    re-sends after a timeout (the retry's reserved field carries the first attempt's serial).
    """

    def __init__(self, connection: str = f'tcp:127.0.0.1:{DEFAULT_PORT}', timeout_s: float = 3.0,
                 retries: int = 5, service_option: str = DEFAULT_SERVICE_OPTION):
        self.endpoint = parse_connection(connection)
        self.timeout_s = timeout_s
        self.retries = retries if self.endpoint.protocol == 'udp' else 0
        self.service_option = service_option
        self._transport = None
        self._serial = 0
        self._lock = threading.RLock()
        self._taken = []  # (release function ID, handle), oldest first
        self._service_started = False
        #: False once the link failed: nothing more is sent.
        self.alive = False
        #: HRESULT of the last reply (S_FALSE, S_BUF_FULL... are successes worth seeing).
        self.last_hresult = bp.S_OK
        #: When the last request went out and its reply came in [s, time.monotonic].
        self.last_sent_at = self.last_reply_at = 0.0

    # --- session ---------------------------------------------------------------------------
    def open(self) -> 'BcapClient':
        """Connect and start the b-CAP service."""
        with self._lock:
            self._transport = open_transport(self.endpoint, self.timeout_s)
            self.alive = True
            self.call(bp.FuncId.SERVICE_START, [self.service_option])
            self._service_started = True
        return self

    def __enter__(self) -> 'BcapClient':
        """Open the session."""
        return self.open()

    def __exit__(self, *exc) -> None:
        """Release everything taken and close."""
        self.close()

    def close(self) -> list:
        """Release every handle taken (newest first), stop the service, close the socket.

        Never raises; returns the errors met while releasing.
        """
        errors = []
        with self._lock:
            while self._taken and self.alive:
                func, handle = self._taken[-1]
                try:
                    self.call(func, [handle], timeout_s=min(self.timeout_s, 1.0))
                except (bp.BcapError, bp.ProtocolError) as exc:
                    errors.append(exc)
                    LOG.warning('releasing handle %d failed: %s', handle, exc)
                self._forget(handle)
            self._taken.clear()
            if self._service_started and self.alive:
                try:
                    self.call(bp.FuncId.SERVICE_STOP, timeout_s=min(self.timeout_s, 1.0))
                except (bp.BcapError, bp.ProtocolError) as exc:
                    errors.append(exc)
            self._service_started = False
            if self._transport is not None:
                self._transport.close()
                self._transport = None
            self.alive = False
        return errors

    @property
    def discarded_bytes(self) -> int:
        """Garbage bytes dropped so far while resynchronising."""
        return self._transport.discarded if self._transport else 0

    # --- the call ----------------------------------------------------------------------------
    def _next_serial(self) -> int:
        self._serial = self._serial % 0xFFFF + 1
        return self._serial

    def call_packet(self, func: int, args=(), timeout_s: float | None = None,
                    deadline_s: float | None = None, retries: int | None = None) -> bp.Packet:
        """Send one request and return its reply packet.

        `timeout_s` [s]: silence allowed before the reply (keep-alives restart it; UDP: per
        attempt); `deadline_s` [s]: hard limit on the whole call, keep-alives and retries
        included (None: none); `retries`: UDP re-sends (None: the client's own).
        """
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        max_retries = self.retries if retries is None or not self.retries else retries
        with self._lock:
            if not self.alive or self._transport is None:
                raise bp.LinkLostError(message='not connected')
            serial = self._next_serial()
            request = bp.encode_packet(serial, func, args)
            serials = {serial}
            now = time.monotonic()
            hard = now + deadline_s if deadline_s is not None else float('inf')
            reply_by = min(now + timeout_s, hard)
            resent = 0
            try:
                self.last_sent_at = time.monotonic()
                self._transport.send(request)
                while True:
                    now = time.monotonic()
                    if now >= reply_by:
                        if resent >= max_retries or now >= hard:
                            raise ReplyTimeoutError(
                                message=f'no reply to {_name(func)} within {timeout_s:.3f} s')
                        resent += 1
                        retry = self._next_serial()
                        serials.add(retry)
                        self._transport.send(bp.encode_packet(retry, func, args, serial))
                        reply_by = min(now + timeout_s, hard)
                        continue
                    packets = self._transport.receive(reply_by - now)
                    received_at = time.monotonic()
                    for packet in packets:
                        if packet.serial not in serials:
                            continue  # a late reply to an earlier call
                        if packet.code == bp.S_EXECUTING:
                            reply_by = min(time.monotonic() + timeout_s, hard)
                            continue
                        self.last_hresult, self.last_reply_at = packet.code, received_at
                        if bp.is_failure(packet.code):
                            raise bp.error_from_hresult(packet.code, _name(func))
                        return packet
            except bp.LinkLostError:
                self.alive = False
                raise

    def call(self, func: int, args=(), timeout_s: float | None = None,
             deadline_s: float | None = None, retries: int | None = None):
        """Send one request and return its reply's value in plain Python (None if none)."""
        return self.call_packet(func, args, timeout_s, deadline_s, retries).value

    def _take(self, release: int, handle) -> int:
        handle = int(handle)
        self._taken.append((release, handle))
        return handle

    def _forget(self, handle: int) -> None:
        self._taken = [(f, h) for f, h in self._taken if h != handle]

    # --- the calls the bridge uses -----------------------------------------------------------
    def controller_connect(self, name: str = '', provider: str = 'CaoProv.DENSO.VRC',
                           machine: str = 'localhost', option: str = '') -> int:
        """Controller_Connect -> controller handle."""
        handle = self.call(bp.FuncId.CONTROLLER_CONNECT, [name, provider, machine, option])
        return self._take(bp.FuncId.CONTROLLER_DISCONNECT, handle)

    def controller_get_robot(self, controller: int, name: str = 'Arm', option: str = '') -> int:
        """Controller_GetRobot -> robot handle."""
        handle = self.call(bp.FuncId.CONTROLLER_GET_ROBOT, [controller, name, option])
        return self._take(bp.FuncId.ROBOT_RELEASE, handle)

    def controller_get_variable(self, controller: int, name: str, option: str = '') -> int:
        """Controller_GetVariable -> variable handle."""
        handle = self.call(bp.FuncId.CONTROLLER_GET_VARIABLE, [controller, name, option])
        return self._take(bp.FuncId.VARIABLE_RELEASE, handle)

    def robot_get_variable(self, robot: int, name: str, option: str = '') -> int:
        """Robot_GetVariable -> variable handle."""
        handle = self.call(bp.FuncId.ROBOT_GET_VARIABLE, [robot, name, option])
        return self._take(bp.FuncId.VARIABLE_RELEASE, handle)

    def variable_get_value(self, variable: int):
        """Variable_GetValue -> value."""
        return self.call(bp.FuncId.VARIABLE_GET_VALUE, [variable])

    def variable_put_value(self, variable: int, value) -> None:
        """Variable_PutValue (`value` a plain value or a `Variant`)."""
        self.call(bp.FuncId.VARIABLE_PUT_VALUE, [variable, value])

    def _release(self, func: int, handle: int) -> None:
        try:
            self.call(func, [handle])
        finally:
            self._forget(handle)

    def variable_release(self, variable: int) -> None:
        """Variable_Release."""
        self._release(bp.FuncId.VARIABLE_RELEASE, variable)

    def robot_release(self, robot: int) -> None:
        """Robot_Release."""
        self._release(bp.FuncId.ROBOT_RELEASE, robot)

    def controller_disconnect(self, controller: int) -> None:
        """Controller_Disconnect."""
        self._release(bp.FuncId.CONTROLLER_DISCONNECT, controller)

    def controller_execute(self, controller: int, command: str, param=None, **kw):
        """Controller_Execute(command, param) -> value."""
        return self.call(bp.FuncId.CONTROLLER_EXECUTE, [controller, command, param], **kw)

    def robot_execute(self, robot: int, command: str, param=None, **kw):
        """Robot_Execute(command, param) -> value (slave-mode commands go through here)."""
        return self.call(bp.FuncId.ROBOT_EXECUTE, [robot, command, param], **kw)

    def read_variable(self, owner: int, name: str, robot: bool = True):
        """Read one robot (or controller) variable: GetVariable, GetValue, Release."""
        get = self.robot_get_variable if robot else self.controller_get_variable
        variable = get(owner, name)
        try:
            return self.variable_get_value(variable)
        finally:
            self.variable_release(variable)

    def write_variable(self, owner: int, name: str, value, robot: bool = True) -> None:
        """Write one robot (or controller) variable: GetVariable, PutValue, Release."""
        get = self.robot_get_variable if robot else self.controller_get_variable
        variable = get(owner, name)
        try:
            self.variable_put_value(variable, value)
        finally:
            self.variable_release(variable)


def _name(func: int) -> str:
    try:
        return bp.FuncId(func).name
    except ValueError:
        return f'function {func}'
