"""The b-CAP codec: known bytes from the reference, round trips, resynchronisation, HRESULTs."""

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from obb_fabric_driver import bcap_protocol as bp
from obb_fabric_driver.bcap_protocol import VT, Variant

SERVICE_START_EMPTY = bytes.fromhex(
    '01 1e 00 00 00 01 00 00 00 01 00 00 00 01 00 0a 00 00 00 08 00 01 00 00 00 00 00 00 00 04')


def test_service_start_example_of_the_reference():
    assert bp.encode_packet(1, bp.FuncId.SERVICE_START, ['']) == SERVICE_START_EMPTY
    packet = bp.decode_packet(SERVICE_START_EMPTY)
    assert (packet.serial, packet.code, packet.reserved) == (1, 1, 0)
    assert packet.args == (Variant(VT.BSTR, ''),)


def test_bstr_is_utf16le_with_a_byte_length():
    assert bp.encode_argument('Arm') == bytes.fromhex(
        '10000000 0800 01000000 06000000 4100 7200 6d00')
    assert bp.decode_argument(bp.encode_argument('µ°'))[0].value == 'µ°'


def test_scalar_and_array_layouts():
    assert bp.encode_argument(True) == bytes.fromhex('08000000 0b00 01000000 ffff')
    assert bp.encode_argument(None) == bytes.fromhex('06000000 0000 01000000')
    assert bp.encode_argument([1.0, 2.0]) == (
        bytes.fromhex('16000000 0520 02000000') + struct.pack('<2d', 1.0, 2.0))
    assert bp.encode_argument(b'\x01\x02\x03') == bytes.fromhex('09000000 1120 03000000 010203')
    # VARIANT array: elements carry vt and count but no arglen.
    assert bp.encode_argument([7, 'a']) == bytes.fromhex(
        '1c000000 0c20 02000000 0300 01000000 07000000 0800 01000000 02000000 6100')
    assert bp.encode_argument(['ab', 'c']) == bytes.fromhex(
        '14000000 0820 02000000 04000000 61006200 02000000 6300')


def test_plain_values_get_their_types():
    assert bp.to_variant(3).vt == VT.I4
    assert bp.to_variant(2**40).vt == VT.I8
    assert bp.to_variant([0, 1]).vt == VT.ARRAY | VT.I4
    assert bp.to_variant([0, 1.5]).vt == VT.ARRAY | VT.R8
    assert bp.to_variant([1, 'x']).vt == VT.ARRAY | VT.VARIANT
    assert bp.from_variant(bp.to_variant([1, [2.0, 3.0], 'x'])) == [1, [2.0, 3.0], 'x']


def test_ole_date():
    assert bp.ole_to_unix(25569.0) == 0.0
    assert bp.ole_to_unix(bp.unix_to_ole(1.7e9)) == pytest.approx(1.7e9)


def test_hresults_raise_named_errors():
    assert isinstance(bp.error_from_hresult(0x84201482), bp.BufferEmptyError)
    assert isinstance(bp.error_from_hresult(0x83201483), bp.BufferFullError)
    assert isinstance(bp.error_from_hresult(-0x7F6EFF56), bp.BusyError)  # 0x809100AA signed
    error = bp.error_from_hresult(0x80001234, 'slvMove')
    assert type(error) is bp.BcapError and '0x80001234' in str(error)
    assert bp.is_failure(bp.E_BUF_FULL) and not bp.is_failure(bp.S_BUF_FULL)
    assert bp.hresult_name(bp.S_EXECUTING) == 'S_EXECUTING'


@pytest.mark.parametrize('data', [
    SERVICE_START_EMPTY[:-1] + b'\x05',           # no EOT
    SERVICE_START_EMPTY[:1] + b'\x1f' + SERVICE_START_EMPTY[2:],  # wrong length
    SERVICE_START_EMPTY[:15] + b'\x0b' + SERVICE_START_EMPTY[16:],  # arglen past the end
    SERVICE_START_EMPTY[:19] + b'\x63' + SERVICE_START_EMPTY[20:],  # unknown VT 99
])
def test_malformed_packets_are_rejected(data):
    with pytest.raises(bp.ProtocolError):
        bp.decode_packet(data)


# --- property-based -----------------------------------------------------------------------

_INT_RANGES = {VT.I2: (-2**15, 2**15 - 1), VT.I4: (-2**31, 2**31 - 1), VT.CY: (-2**63, 2**63 - 1),
               VT.ERROR: (0, 2**32 - 1), VT.UI1: (0, 255), VT.UI2: (0, 2**16 - 1),
               VT.UI4: (0, 2**32 - 1), VT.I8: (-2**63, 2**63 - 1), VT.UI8: (0, 2**64 - 1)}
_finite = st.floats(allow_nan=False)
_r4 = st.floats(width=32, allow_nan=False)


def _element(vt):
    if vt in _INT_RANGES:
        return st.integers(*_INT_RANGES[vt])
    return {VT.R4: _r4, VT.R8: _finite, VT.DATE: _finite, VT.BOOL: st.booleans(),
            VT.BSTR: st.text(max_size=8)}[vt]


_SCALARS = [*_INT_RANGES, VT.R4, VT.R8, VT.DATE, VT.BOOL, VT.BSTR]
scalar = st.one_of(
    st.just(Variant(VT.EMPTY)), st.just(Variant(VT.NULL)),
    *[_element(vt).map(lambda v, vt=vt: Variant(vt, v)) for vt in _SCALARS])
array = st.one_of(
    st.binary(max_size=16).map(lambda b: Variant(VT.ARRAY | VT.UI1, b)),
    *[st.lists(_element(vt), max_size=6).map(lambda v, vt=vt: Variant(VT.ARRAY | vt, tuple(v)))
      for vt in _SCALARS if vt != VT.UI1])
variant = st.recursive(
    st.one_of(scalar, array),
    lambda inner: st.lists(inner, max_size=4).map(
        lambda v: Variant(VT.ARRAY | VT.VARIANT, tuple(v))),
    max_leaves=12)


@settings(max_examples=300, deadline=None)
@given(variant)
def test_every_variant_round_trips(value):
    data = bp.encode_argument(value)
    decoded, end = bp.decode_argument(data)
    assert end == len(data)
    assert decoded == value
    assert bp.encode_argument(decoded) == data


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 0xFFFF), st.integers(0, 2**32 - 1), st.lists(variant, max_size=3),
       st.integers(0, 0xFFFF))
def test_packets_round_trip(serial, code, args, reserved):
    data = bp.encode_packet(serial, code, args, reserved)
    assert bp.decode_packet(data) == bp.Packet(serial, code, tuple(args), reserved)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=24), st.lists(variant, max_size=2)),
                min_size=1, max_size=4),
       st.integers(1, 40))
def test_stream_resynchronises_after_garbage_in_any_chunking(items, chunk):
    # Garbage without SOH cannot start a false packet; with it, only a valid one would.
    items = [(garbage.replace(b'\x01', b'\x02'), args) for garbage, args in items]
    packets = [bp.encode_packet(k + 1, 0, args) for k, (_, args) in enumerate(items)]
    data = b''.join(garbage + packet for (garbage, _), packet in zip(items, packets, strict=True))
    stream = bp.PacketStream()
    got = []
    for start in range(0, len(data), chunk):
        got += stream.feed(data[start:start + chunk])
    assert [p.serial for p in got] == list(range(1, len(items) + 1))
    assert [bp.encode_packet(p.serial, p.code, p.args) for p in got] == packets
    assert stream.discarded == sum(len(g) for g, _ in items)


def test_stream_skips_a_false_start_with_a_plausible_length():
    reply = bp.encode_packet(7, bp.S_OK, [1.5])
    false_start = b'\x01\x20\x00\x00\x00garbage'  # SOH, length 32, then no EOT where due
    stream = bp.PacketStream()
    got = stream.feed(false_start + reply + reply)
    assert [p.value for p in got] == [1.5, 1.5]
