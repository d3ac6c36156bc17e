"""b-CAP (DENSO ORiN) packet codec: framing, VARIANT values, HRESULTs as named exceptions.

Pure: no sockets, no threads. Facts from shared/reference/bcap.md (all integers little-endian):

    SOH | u32 length (SOH and EOT included) | u16 serial | u16 reserved |
    i32 function ID (request) or HRESULT (reply) | u16 argument count |
    arguments: u32 arglen, u16 vt, u32 count, data (arglen = 6 + len(data)) | EOT

A VARIANT is held as `Variant(vt, value)`; `to_variant` picks the type of a plain Python value
and `from_variant` turns a decoded one back into plain Python (lists for arrays, bytes for UI1
arrays). `PacketStream` reassembles packets from a byte stream and resynchronises on garbage.
"""

import struct
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

SOH = 0x01
EOT = 0x04
#: Smallest packet: header (15 bytes) and EOT.
MIN_PACKET = 16
#: Largest packet this codec accepts from a peer [bytes] (a bound for resynchronisation).
MAX_PACKET = 1 << 20
#: Largest UDP packet of the b-CAP reference [bytes].
MAX_UDP_PACKET = 503
_HEADER = struct.Struct('<BIHHIH')
_ARG_HEAD = struct.Struct('<IHI')
_ELEM_HEAD = struct.Struct('<HI')


class VT(IntEnum):
    """VARIANT type codes; `ARRAY` is a flag or-ed onto an element type."""

    EMPTY = 0
    NULL = 1
    I2 = 2
    I4 = 3
    R4 = 4
    R8 = 5
    CY = 6
    DATE = 7
    BSTR = 8
    ERROR = 10
    BOOL = 11
    VARIANT = 12
    UI1 = 17
    UI2 = 18
    UI4 = 19
    I8 = 20
    UI8 = 21
    ARRAY = 0x2000


class FuncId(IntEnum):
    """Function IDs of the b-CAP calls the bridge and the fake controller use."""

    SERVICE_START = 1
    SERVICE_STOP = 2
    CONTROLLER_CONNECT = 3
    CONTROLLER_DISCONNECT = 4
    CONTROLLER_GET_ROBOT = 7
    CONTROLLER_GET_VARIABLE = 9
    CONTROLLER_GET_TASK = 8
    CONTROLLER_GET_ROBOT_NAMES = 13
    CONTROLLER_GET_TASK_NAMES = 14
    CONTROLLER_GET_VARIABLE_NAMES = 15
    CONTROLLER_EXECUTE = 17
    ROBOT_GET_VARIABLE = 62
    ROBOT_EXECUTE = 64
    ROBOT_ACCELERATE = 65
    ROBOT_HALT = 70
    ROBOT_MOVE = 72
    ROBOT_RELEASE = 84
    VARIABLE_GET_VALUE = 101
    VARIABLE_PUT_VALUE = 102
    VARIABLE_GET_ID = 108
    VARIABLE_PUT_ID = 109
    VARIABLE_RELEASE = 111


# HRESULTs, as unsigned 32-bit numbers (negative, i.e. bit 31 set, = failure).
S_OK = 0x00000000
S_FALSE = 0x00000001
S_EXECUTING = 0x00000900
E_TIMEOUT = 0x80000900
E_NOT_CONNECTED = 0x80000902
E_MAX_OBJECT = 0x80000905
E_TOO_MUCH_DATA = 0x80000909
E_MAX_CONNECT = 0x8000090B
E_INVALIDPACKET = 0x80010000
E_BUSY_PROC = 0x809100AA
E_FAIL = 0x80004005
E_INVALIDARG = 0x80070057
E_HANDLE = 0x80070006
E_ACCESSDENIED = 0x80070005
E_NOTIMPL = 0x80004001
E_OUTOFMEMORY = 0x8007000E
E_UNEXPECTED = 0x8000FFFF
DISP_E_TYPEMISMATCH = 0x80020005
# Controller errors seen in slave mode.
E_BUF_EMPTY = 0x84201482
E_BUF_FULL = 0x83201483
S_BUF_FULL = 0x0F200501
E_NOT_SLAVE_MODE = 0x83500121
E_SLAVE_MODE_FORBIDDEN = 0x83501032

HRESULT_NAMES = {
    S_OK: 'S_OK', S_FALSE: 'S_FALSE', S_EXECUTING: 'S_EXECUTING', E_TIMEOUT: 'E_TIMEOUT',
    E_NOT_CONNECTED: 'E_NOT_CONNECTED', E_MAX_OBJECT: 'E_MAX_OBJECT',
    E_TOO_MUCH_DATA: 'E_TOO_MUCH_DATA', E_MAX_CONNECT: 'E_MAX_CONNECT',
    E_INVALIDPACKET: 'E_INVALIDPACKET', E_BUSY_PROC: 'E_BUSY_PROC', E_FAIL: 'E_FAIL',
    E_INVALIDARG: 'E_INVALIDARG', E_HANDLE: 'E_HANDLE', E_ACCESSDENIED: 'E_ACCESSDENIED',
    E_NOTIMPL: 'E_NOTIMPL', E_OUTOFMEMORY: 'E_OUTOFMEMORY', E_UNEXPECTED: 'E_UNEXPECTED',
    DISP_E_TYPEMISMATCH: 'DISP_E_TYPEMISMATCH', E_BUF_EMPTY: 'E_BUF_EMPTY',
    E_BUF_FULL: 'E_BUF_FULL', S_BUF_FULL: 'S_BUF_FULL', E_NOT_SLAVE_MODE: 'E_NOT_SLAVE_MODE',
    E_SLAVE_MODE_FORBIDDEN: 'E_SLAVE_MODE_FORBIDDEN',
}


def hresult_name(hresult: int) -> str:
    """Name of an HRESULT, or its hex value when it has none."""
    hresult &= 0xFFFFFFFF
    return HRESULT_NAMES.get(hresult, f'0x{hresult:08X}')


def is_failure(hresult: int) -> bool:
    """Tell whether an HRESULT is a failure (bit 31 set)."""
    return bool(hresult & 0x80000000)


class ProtocolError(ValueError):
    """A packet or VARIANT that does not follow the b-CAP format."""


class BcapError(Exception):
    """A failure HRESULT from the controller (or from the client's own transport)."""

    hresult = E_FAIL

    def __init__(self, hresult: int | None = None, message: str = ''):
        if hresult is not None:
            self.hresult = hresult & 0xFFFFFFFF
        self.message = message
        text = hresult_name(self.hresult)
        super().__init__(f'{text}: {message}' if message else text)


_ERROR_CLASSES: dict[int, type] = {}


def _named(hresult: int):
    """Register an exception class as the one raised for `hresult`."""
    def register(cls):
        cls.hresult = hresult
        _ERROR_CLASSES[hresult] = cls
        return cls
    return register


@_named(E_TIMEOUT)
class BcapTimeoutError(BcapError):
    """E_TIMEOUT: the call took longer than InvokeTimeout, or no reply came in time."""


@_named(E_NOT_CONNECTED)
class NotConnectedError(BcapError):
    """E_NOT_CONNECTED: no b-CAP service started, or the link to the controller is lost."""


@_named(E_BUSY_PROC)
class BusyError(BcapError):
    """E_BUSY_PROC: a request arrived while the controller was still running another one."""


@_named(E_INVALIDARG)
class InvalidArgError(BcapError):
    """E_INVALIDARG: an argument out of range or of the wrong shape."""


@_named(E_HANDLE)
class HandleError(BcapError):
    """E_HANDLE: an unknown or released handle."""


@_named(E_ACCESSDENIED)
class AccessDeniedError(BcapError):
    """E_ACCESSDENIED: the call needs the arm (TakeArm), the servo or the executable token."""


@_named(E_NOTIMPL)
class NotImplementedBcapError(BcapError):
    """E_NOTIMPL: the controller does not implement this call or command."""


@_named(E_INVALIDPACKET)
class InvalidPacketError(BcapError):
    """E_INVALIDPACKET: the controller could not parse the request."""


@_named(DISP_E_TYPEMISMATCH)
class TypeMismatchError(BcapError):
    """DISP_E_TYPEMISMATCH: an argument of the wrong VARIANT type."""


@_named(E_BUF_EMPTY)
class BufferEmptyError(BcapError):
    """0x84201482: the position command buffer ran dry while the robot was moving."""


@_named(E_BUF_FULL)
class BufferFullError(BcapError):
    """0x83201483 E_BUF_FULL: the position command buffer is full, the pose was not taken."""


@_named(E_NOT_SLAVE_MODE)
class NotSlaveModeError(BcapError):
    """0x83500121: slvMove while not in slave mode."""


@_named(E_SLAVE_MODE_FORBIDDEN)
class SlaveModeForbiddenError(BcapError):
    """0x83501032: command not allowed in slave mode."""


class LinkLostError(NotConnectedError):
    """The transport closed or failed (connection reset, peer gone): raised by the client."""


def error_from_hresult(hresult: int, message: str = '') -> BcapError:
    """Build the named exception of a failure HRESULT (`BcapError` when it has none)."""
    hresult &= 0xFFFFFFFF
    return _ERROR_CLASSES.get(hresult, BcapError)(hresult, message)


# --- VARIANT -----------------------------------------------------------------------------

#: struct codes of the fixed-size element types (DATE: f64 OLE date in days).
_FIXED = {
    VT.I2: 'h', VT.I4: 'i', VT.R4: 'f', VT.R8: 'd', VT.CY: 'q', VT.DATE: 'd', VT.ERROR: 'I',
    VT.BOOL: 'H', VT.UI1: 'B', VT.UI2: 'H', VT.UI4: 'I', VT.I8: 'q', VT.UI8: 'Q',
}
_SCALAR_TYPES = frozenset(_FIXED) | {VT.EMPTY, VT.NULL, VT.BSTR}
_ARRAY_ELEMENT_TYPES = frozenset(_FIXED) | {VT.BSTR, VT.VARIANT}
_BOOL_TRUE = 0xFFFF
#: Days from the OLE epoch (1899-12-30) to the unix epoch.
_OLE_UNIX_EPOCH_DAYS = 25569.0


@dataclass(frozen=True)
class Variant:
    """A typed b-CAP value.

    `value` by type: EMPTY/NULL None; integer types, ERROR and CY int (CY: the raw signed
    64-bit count of 1/10000 units); R4, R8 float; DATE float (OLE days, see `ole_to_unix`);
    BSTR str; BOOL bool; arrays a tuple of element values, except a UI1 array (bytes) and a
    VARIANT array (a tuple of `Variant`).
    """

    vt: int
    value: object = None

    @property
    def is_array(self) -> bool:
        """True for an array type (ARRAY flag set)."""
        return bool(self.vt & VT.ARRAY)


EMPTY = Variant(VT.EMPTY)


def ole_to_unix(days: float) -> float:
    """OLE DATE (days since 1899-12-30) -> unix time [s]."""
    return (days - _OLE_UNIX_EPOCH_DAYS) * 86400.0


def unix_to_ole(seconds: float) -> float:
    """Unix time [s] -> OLE DATE (days since 1899-12-30)."""
    return seconds / 86400.0 + _OLE_UNIX_EPOCH_DAYS


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def to_variant(value) -> Variant:
    """Type a plain Python value as a VARIANT.

    None -> EMPTY, bool -> BOOL, int -> I4 (I8 when it does not fit), float -> R8, str -> BSTR,
    bytes -> UI1 array, a float sequence or array -> R8 array, an int sequence -> I4 array,
    a str sequence -> BSTR array, a bool sequence -> BOOL array, anything mixed -> VARIANT array.
    A `Variant` passes unchanged.
    """
    if isinstance(value, Variant):
        return value
    if value is None:
        return EMPTY
    if isinstance(value, (bool, np.bool_)):
        return Variant(VT.BOOL, bool(value))
    if _is_int(value):
        value = int(value)
        return Variant(VT.I4 if -2**31 <= value < 2**31 else VT.I8, value)
    if isinstance(value, (float, np.floating)):
        return Variant(VT.R8, float(value))
    if isinstance(value, str):
        return Variant(VT.BSTR, value)
    if isinstance(value, (bytes, bytearray)):
        return Variant(VT.ARRAY | VT.UI1, bytes(value))
    if isinstance(value, np.ndarray):
        value = value.ravel().tolist()
    if isinstance(value, (list, tuple)):
        items = tuple(value)
        if items and all(isinstance(x, (bool, np.bool_)) for x in items):
            return Variant(VT.ARRAY | VT.BOOL, tuple(bool(x) for x in items))
        if items and all(_is_int(x) and -2**31 <= x < 2**31 for x in items):
            return Variant(VT.ARRAY | VT.I4, tuple(int(x) for x in items))
        if items and all(_is_int(x) or isinstance(x, (float, np.floating)) for x in items):
            return Variant(VT.ARRAY | VT.R8, tuple(float(x) for x in items))
        if items and all(isinstance(x, str) for x in items):
            return Variant(VT.ARRAY | VT.BSTR, items)
        return Variant(VT.ARRAY | VT.VARIANT, tuple(to_variant(x) for x in items))
    raise ProtocolError(f'no VARIANT type for {type(value).__name__}')


def from_variant(variant: Variant):
    """Plain Python value of a VARIANT (lists for arrays, nested for VARIANT arrays)."""
    if variant.vt == VT.ARRAY | VT.VARIANT:
        return [from_variant(v) for v in variant.value]
    if variant.vt == VT.ARRAY | VT.UI1:
        return variant.value
    if variant.is_array:
        return list(variant.value)
    return variant.value


def _bstr(text: str) -> bytes:
    data = text.encode('utf-16-le')
    return struct.pack('<I', len(data)) + data


def _encode_body(variant: Variant) -> tuple[int, bytes]:
    """(count, data) of a VARIANT."""
    vt, value = int(variant.vt), variant.value
    base = vt & ~VT.ARRAY
    try:
        if not vt & VT.ARRAY:
            if vt not in _SCALAR_TYPES:
                raise ProtocolError(f'VT {vt} is not a scalar type')
            if vt in (VT.EMPTY, VT.NULL):
                return 1, b''
            if vt == VT.BSTR:
                return 1, _bstr(value)
            if vt == VT.BOOL:
                value = _BOOL_TRUE if value else 0
            return 1, struct.pack('<' + _FIXED[vt], value)
        if base not in _ARRAY_ELEMENT_TYPES:
            raise ProtocolError(f'VT {base} cannot be an array element')
        if base == VT.UI1:
            return len(value), bytes(value)
        if base == VT.BSTR:
            return len(value), b''.join(_bstr(s) for s in value)
        if base == VT.VARIANT:
            return len(value), b''.join(_encode_element(to_variant(v)) for v in value)
        if base == VT.BOOL:
            value = [_BOOL_TRUE if x else 0 for x in value]
        return len(value), struct.pack(f'<{len(value)}{_FIXED[base]}', *value)
    except (struct.error, TypeError, AttributeError, UnicodeEncodeError) as exc:
        raise ProtocolError(f'cannot encode {value!r} as VT {vt}: {exc}') from exc


def _encode_element(variant: Variant) -> bytes:
    """Encode an element of a VARIANT array: vt, count, data (no arglen)."""
    count, data = _encode_body(variant)
    return _ELEM_HEAD.pack(variant.vt, count) + data


def encode_argument(variant) -> bytes:
    """One packet argument: arglen, vt, count, data."""
    variant = to_variant(variant)
    count, data = _encode_body(variant)
    return _ARG_HEAD.pack(6 + len(data), variant.vt, count) + data


def _take(buf, offset: int, size: int) -> int:
    end = offset + size
    if end > len(buf):
        raise ProtocolError('VARIANT data runs past its end')
    return end


def _decode_bstr(buf, offset: int) -> tuple[str, int]:
    end = _take(buf, offset, 4)
    (size,) = struct.unpack_from('<I', buf, offset)
    if size % 2:
        raise ProtocolError('BSTR of odd byte length')
    stop = _take(buf, end, size)
    try:
        return bytes(buf[end:stop]).decode('utf-16-le'), stop
    except UnicodeDecodeError as exc:
        raise ProtocolError(f'BSTR is not UTF-16LE: {exc}') from exc


def _decode_body(buf, offset: int, vt: int, count: int) -> tuple[Variant, int]:
    """Decode the data of a VARIANT of type `vt` and `count` at `offset`; -> (variant, end)."""
    base = vt & ~VT.ARRAY
    if not vt & VT.ARRAY:
        if vt not in _SCALAR_TYPES:
            raise ProtocolError(f'unknown scalar VT {vt}')
        if count != 1:
            raise ProtocolError(f'scalar VT {vt} with count {count}')
        if vt in (VT.EMPTY, VT.NULL):
            return Variant(VT(vt)), offset
        if vt == VT.BSTR:
            text, end = _decode_bstr(buf, offset)
            return Variant(VT.BSTR, text), end
        fmt = '<' + _FIXED[vt]
        end = _take(buf, offset, struct.calcsize(fmt))
        (value,) = struct.unpack_from(fmt, buf, offset)
        return Variant(VT(vt), value == _BOOL_TRUE if vt == VT.BOOL else value), end
    if base not in _ARRAY_ELEMENT_TYPES:
        raise ProtocolError(f'unknown array VT 0x{vt:04X}')
    if base == VT.UI1:
        end = _take(buf, offset, count)
        return Variant(vt, bytes(buf[offset:end])), end
    if base in (VT.BSTR, VT.VARIANT):
        items = []
        for _ in range(count):
            if base == VT.BSTR:
                item, offset = _decode_bstr(buf, offset)
            else:
                item, offset = _decode_element(buf, offset)
            items.append(item)
        return Variant(vt, tuple(items)), offset
    fmt = f'<{count}{_FIXED[base]}'
    end = _take(buf, offset, struct.calcsize(fmt))
    values = struct.unpack_from(fmt, buf, offset)
    if base == VT.BOOL:
        values = tuple(x == _BOOL_TRUE for x in values)
    return Variant(vt, values), end


def _decode_element(buf, offset: int) -> tuple[Variant, int]:
    end = _take(buf, offset, _ELEM_HEAD.size)
    vt, count = _ELEM_HEAD.unpack_from(buf, offset)
    return _decode_body(buf, end, vt, count)


def decode_argument(buf, offset: int = 0) -> tuple[Variant, int]:
    """Decode one packet argument at `offset`; -> (variant, offset after it)."""
    start = _take(buf, offset, _ARG_HEAD.size)
    arglen, vt, count = _ARG_HEAD.unpack_from(buf, offset)
    stop = _take(buf, offset + 4, arglen)
    variant, end = _decode_body(buf[:stop], start, vt, count)
    if end != stop:
        raise ProtocolError(f'argument length {arglen} does not match its data')
    return variant, stop


# --- packets -----------------------------------------------------------------------------

@dataclass(frozen=True)
class Packet:
    """A b-CAP packet: `code` is the function ID of a request or the HRESULT of a reply."""

    serial: int
    code: int
    args: tuple = field(default_factory=tuple)
    reserved: int = 0

    @property
    def value(self):
        """A reply's value in plain Python (None when it carries none)."""
        return from_variant(self.args[0]) if self.args else None


def encode_packet(serial: int, code: int, args=(), reserved: int = 0) -> bytes:
    """Encode a request (`code` = function ID) or a reply (`code` = HRESULT)."""
    if not 0 <= serial <= 0xFFFF:  # clients use 1..65535; a server echoes a request's 0
        raise ProtocolError(f'serial {serial} outside 0..65535')
    body = b''.join(encode_argument(a) for a in args)
    length = _HEADER.size + len(body) + 1
    header = _HEADER.pack(SOH, length, serial, reserved, code & 0xFFFFFFFF, len(args))
    return header + body + bytes((EOT,))


def decode_packet(data) -> Packet:
    """Decode exactly one packet (`data` holds nothing else)."""
    if len(data) < MIN_PACKET:
        raise ProtocolError(f'packet of {len(data)} bytes, shorter than {MIN_PACKET}')
    soh, length, serial, reserved, code, argc = _HEADER.unpack_from(data, 0)
    if soh != SOH or data[-1] != EOT:
        raise ProtocolError('packet does not start with SOH and end with EOT')
    if length != len(data):
        raise ProtocolError(f'length field {length} but {len(data)} bytes')
    body = memoryview(data)[:-1]
    offset, args = _HEADER.size, []
    for _ in range(argc):
        variant, offset = decode_argument(body, offset)
        args.append(variant)
    if offset != len(body):
        raise ProtocolError('bytes left after the last argument')
    return Packet(serial, code, tuple(args), reserved)


class PacketStream:
    """Reassemble packets from a byte stream, resynchronising on garbage.

    A candidate starts at SOH with a length in [MIN_PACKET, max_length] and must end with EOT
    and decode; otherwise the SOH byte is dropped and the scan goes on. `discarded` counts the
    bytes thrown away.
    """

    def __init__(self, max_length: int = MAX_PACKET):
        self._buf = bytearray()
        self._max = max_length
        self.discarded = 0

    def feed(self, data: bytes) -> list[Packet]:
        """Add received bytes; return the packets completed by them, in order."""
        self._buf += data
        packets = []
        while True:
            start = self._buf.find(SOH)
            if start < 0:
                self._drop(len(self._buf))
                return packets
            self._drop(start)
            if len(self._buf) < 5:
                return packets
            (length,) = struct.unpack_from('<I', self._buf, 1)
            if not MIN_PACKET <= length <= self._max:
                self._drop(1)
                continue
            if len(self._buf) < length:
                return packets
            try:
                packets.append(decode_packet(bytes(self._buf[:length])))
            except ProtocolError:
                self._drop(1)
                continue
            del self._buf[:length]

    def _drop(self, count: int) -> None:
        del self._buf[:count]
        self.discarded += count


def decode_datagram(data: bytes) -> list[Packet]:
    """Packets in one UDP datagram (garbage around them dropped)."""
    return PacketStream().feed(data)
