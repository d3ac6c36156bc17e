"""Fuzzing the b-CAP codec and the fake RC8's server: random bytes, mutated frames, limits.

`fuzz_packets` draws the inputs: random bytes, valid requests with bytes flipped, replaced,
inserted, cut or their fields (length, argument count, VT, element count, BSTR length) set to
random or extreme values, and lengths at the limits (15, 16, 17 bytes, the server's largest
request and one more, 504 and 505-byte datagrams, 0xFFFFFFFF). `fuzz_codec` decodes each
one (only ProtocolError may come out); `fuzz_server` sends them over real sockets and counts
what came back within `stall_s`: a reply, a closed connection, or nothing (a stall).
Used by test/test_driver_fuzz.py and `obb-fabric bench driver --fuzz N`.
"""

import socket
import struct
import time

import numpy as np

from obb_fabric_driver import bcap_protocol as bp
from obb_fabric_driver.bcap_protocol import VT, FuncId, Variant


def corpus() -> list[bytes]:
    """Return valid requests of every shape the fake answers (handles 1..3, once connected)."""
    f = FuncId
    requests = [
        (f.SERVICE_START, [',WDT=400,InvokeTimeout=180000']),
        (f.CONTROLLER_CONNECT, ['', 'CaoProv.DENSO.VRC', 'localhost', '']),
        (f.CONTROLLER_GET_ROBOT, [1, 'Arm', '']),
        (f.CONTROLLER_GET_VARIABLE, [1, '@ERROR_CODE', '']),
        (f.ROBOT_GET_VARIABLE, [2, '@CURRENT_POSITION', '']),
        (f.VARIABLE_GET_VALUE, [3]),
        (f.VARIABLE_PUT_VALUE, [3, True]),
        (f.CONTROLLER_EXECUTE, [1, 'GetCurErrorInfo', 0]),
        (f.CONTROLLER_EXECUTE, [1, 'GetCurErrorCount', None]),
        (f.ROBOT_EXECUTE, [2, 'slvGetMode', None]),
        (f.ROBOT_EXECUTE, [2, 'slvRecvFormat', [0x124, 1]]),
        (f.ROBOT_EXECUTE, [2, 'slvMove', [350.0, 450.0, -1000.0, 180.0, 0.0, 0.0, 5.0, 0.0]]),
        (f.ROBOT_EXECUTE, [2, 'slvMove', Variant(VT.ARRAY | VT.VARIANT, (
            Variant(VT.ARRAY | VT.R8, (0.0,) * 9), Variant(VT.I4, 0), Variant(VT.I4, 0)))]),
        (f.ROBOT_EXECUTE, [2, 'HighCurJntEx', None]),
        (f.ROBOT_EXECUTE, [2, 'Motor', '0']),
        (f.CONTROLLER_GET_ROBOT_NAMES, [1, '']),
        (f.VARIABLE_RELEASE, [3]),
        (f.SERVICE_STOP, []),
    ]
    return [bp.encode_packet(i + 1, func, args) for i, (func, args) in enumerate(requests)]


def _header(length: int, serial: int = 1, argc: int = 0, func: int = 1) -> bytes:
    return struct.pack('<BIHHIH', bp.SOH, length, serial, 0, func, argc)


def _limit_case(rng, max_request: int) -> bytes:
    case = int(rng.integers(8))
    if case == 0:  # a length field at or around the smallest packet
        length = int(rng.choice([0, 15, 16, 17]))
        return _header(length) + b'\x04'
    if case == 1:  # the server's largest request and one more (header only: it must not wait)
        return _header(int(rng.choice([max_request + 1, 0xFFFFFFFF, 400_000])))
    if case == 2:  # a datagram of exactly 504 or 505 bytes, a BSTR filling it
        size = int(rng.choice([504, 505]))
        text = 'x' * ((size - 16 - 14) // 2)
        data = bp.encode_packet(1, FuncId.SERVICE_START, [text])
        return data[:size - 1] + b'\x04' if len(data) >= size else data
    if case == 3:  # an argument count of 0xFFFF
        return _header(16, argc=0xFFFF) + b'\x04'
    if case == 4:  # an array claiming 2**32-1 elements
        arg = struct.pack('<IHI', 6, VT.ARRAY | VT.R8, 0xFFFFFFFF)
        return _header(16 + len(arg), argc=1, func=FuncId.ROBOT_EXECUTE) + arg + b'\x04'
    if case == 5:  # a BSTR claiming 2**31 bytes
        arg = struct.pack('<IHII', 10, VT.BSTR, 1, 0x80000000)
        return _header(16 + len(arg), argc=1) + arg + b'\x04'
    if case == 6:  # an empty array and an empty VARIANT array
        vt = int(rng.choice([VT.ARRAY | VT.R8, VT.ARRAY | VT.VARIANT, VT.ARRAY | VT.BSTR]))
        arg = struct.pack('<IHI', 6, vt, 0)
        return _header(16 + len(arg), argc=1) + arg + b'\x04'
    return bytes(int(rng.integers(1, 17)) * [bp.SOH])  # SOHs and nothing else


def _mutate(rng, data: bytes) -> bytes:
    data = bytearray(data)
    for _ in range(int(rng.integers(1, 4))):
        op = int(rng.integers(7))
        pos = int(rng.integers(len(data))) if data else 0
        if op == 0 and data:
            data[pos] ^= 1 << int(rng.integers(8))
        elif op == 1 and data:
            data[pos] = int(rng.integers(256))
        elif op == 2:
            data[pos:pos] = bytes(rng.integers(0, 256, int(rng.integers(1, 9)), dtype=np.uint8))
        elif op == 3 and len(data) > 1:
            del data[pos:pos + int(rng.integers(1, 9))]
        elif op == 4 and len(data) >= 5:  # the length field
            value = int(rng.choice([0, 15, 16, len(data) - 1, len(data) + 1,
                                    int(rng.integers(0, 2**32))]))
            data[1:5] = struct.pack('<I', value)
        elif op == 5 and len(data) >= 15:  # the argument count
            data[13:15] = struct.pack('<H', int(rng.integers(0, 2**16)))
        elif op == 6 and len(data) >= 21:  # the first argument's VT and count
            data[19:21] = struct.pack('<H', int(rng.integers(0, 2**16)))
            data[21:25] = struct.pack('<I', int(rng.choice([0, 1, 2**31, 2**32 - 1])))
    return bytes(data)


def fuzz_packets(rng, count: int, max_request: int = 65536) -> list[bytes]:
    """`count` fuzzed inputs: 1/4 random bytes, 1/2 mutated requests, 1/4 at the limits."""
    base = corpus()
    out = []
    for _ in range(count):
        kind = rng.random()
        if kind < 0.25:
            size = int(rng.integers(0, 600))
            data = bytes(rng.integers(0, 256, size, dtype=np.uint8))
            if size and rng.random() < 0.5:
                data = bytes([bp.SOH]) + data[1:]
        elif kind < 0.75:
            data = _mutate(rng, base[int(rng.integers(len(base)))])
        else:
            data = _limit_case(rng, max_request)
        out.append(data)
    return out


def fuzz_codec(packets) -> dict:
    """Decode every input as a packet and as a stream; -> counts (crashes: other exceptions)."""
    counts = {'decoded': 0, 'rejected': 0, 'crashes': 0}
    stream = bp.PacketStream(max_length=65536)
    for data in packets:
        try:
            bp.decode_packet(data)
            counts['decoded'] += 1
        except bp.ProtocolError:
            counts['rejected'] += 1
        except Exception:  # noqa: BLE001 (any other exception is the finding)
            counts['crashes'] += 1
        try:
            stream.feed(data)
        except Exception:  # noqa: BLE001
            counts['crashes'] += 1
    return counts


def fuzz_server(port: int, packets, protocol: str, stall_s: float = 1.5) -> dict:
    """Send every input to the fake over `protocol`; count replies, closes and stalls."""
    counts = {'sent': 0, 'skipped': 0, 'replies': 0, 'closed': 0, 'stalls': 0,
              'worst_s': 0.0}
    sock = None
    for data in packets:
        if not data:  # nothing to send
            counts['skipped'] += 1
            continue
        if sock is None:
            sock = _connect(port, protocol)
        started = time.monotonic()
        counts['sent'] += 1
        try:
            sock.sendall(data)
            outcome = _await(sock, protocol, stall_s)
        except OSError:
            outcome = 'closed'
        counts['worst_s'] = max(counts['worst_s'], time.monotonic() - started)
        if outcome == 'reply':
            counts['replies'] += 1
        elif outcome == 'closed':
            counts['closed'] += 1
        else:
            counts['stalls'] += 1
        if outcome != 'reply':
            sock.close()
            sock = None
    if sock is not None:
        sock.close()
    return counts


def _connect(port: int, protocol: str) -> socket.socket:
    if protocol == 'udp':
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.connect(('127.0.0.1', port))
    else:
        sock = socket.create_connection(('127.0.0.1', port), timeout=2.0)
    return sock


def _await(sock: socket.socket, protocol: str, stall_s: float) -> str:
    """'reply', 'closed' or 'stall'; after a reply, drain what else arrives at once."""
    sock.settimeout(stall_s)
    try:
        data = sock.recv(1 << 20)
    except TimeoutError:
        return 'stall'
    except ConnectionError:
        return 'closed'
    if not data:
        return 'closed'
    if protocol == 'udp':  # one reply per datagram
        return 'reply'
    sock.settimeout(0.002)
    try:
        while sock.recv(1 << 20):
            pass
        return 'closed'
    except TimeoutError:
        return 'reply'
    except ConnectionError:
        return 'closed'
