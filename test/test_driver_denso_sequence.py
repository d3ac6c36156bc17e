"""DENSO's own clients' call sequences, byte for byte, against the fake RC8 over real sockets.

The requests are built here with a packer of their own (not the project's codec), following
DENSO's sources (read, not copied):
- denso_robot_ros2 (denso_robot_core + denso_robot_control, RC8, defaults of its launch
  files): two b-CAP services, ACT over UDP and WATCH over TCP, each ServiceStart(",WDT=400,
  InvokeTimeout=180000") and Controller_Connect("", "CaoProv.DENSO.VRC", "localhost", "");
  every object opened on both services (handles travel as VT_I4, bcap_core's "3,8,8:3");
  @VERSION; the config.xml variables (globals "I*".."T*", @MODE.., the robot's
  @CURRENT_POSITION..); GetRobotNames / GetTaskNames; @TYPE_NAME; ClearError; HighCurJntEx;
  @SERVO_ON = true; slvSendFormat 0x120 (hand + mini I/O); slvRecvFormat 0x124 (P+J, hand +
  mini I/O); TakeArm [0, 1]; slvChangeMode 0x202; slvMove every 8 ms with
  [R8[8 joints + 0x400000|bits], I4 mini I/O, I4 hand I/O]; on a failed slvMove: @ERROR_CODE,
  slvChangeMode 0, GiveArm, GetCurErrorCount, GetCurErrorInfo(i) for i = count-1 .. 0; the
  release of every handle, ServiceStop. UDP requests carry reserved = their serial
  (bcap_client.c send_receive).
- orin_bcap's Python bCAPClient (TCP, reserved 0): P-type 0x201 streaming with a 7+1 pose.
Replies are checked for the VARIANT types DENSO's code requires (it silently ignores others).
"""

import socket
import struct
import time

import numpy as np
import pytest

from obb_fabric_driver import bcap_protocol as bp
from obb_fabric_driver.fake_rc8 import FakeRc8

# --- a packer after bcap_core (bcap_common.c: bcap_packet2bytary, bcap_vntary2bytary) ----

VT_EMPTY, VT_I4, VT_R8, VT_BSTR, VT_BOOL, VT_VARIANT, VT_ARRAY = 0, 3, 5, 8, 11, 12, 0x2000


def _value(vt, count, data: bytes) -> bytes:
    return struct.pack('<HI', vt, count) + data


def bstr(text: str) -> bytes:
    raw = text.encode('utf-16-le')
    return _value(VT_BSTR, 1, struct.pack('<I', len(raw)) + raw)


def i4(value: int) -> bytes:
    return _value(VT_I4, 1, struct.pack('<i', value))


def empty() -> bytes:
    return _value(VT_EMPTY, 1, b'')


def boolean(value: bool) -> bytes:
    return _value(VT_BOOL, 1, struct.pack('<h', -1 if value else 0))


def i4_array(values) -> bytes:
    return _value(VT_ARRAY | VT_I4, len(values), struct.pack(f'<{len(values)}i', *values))


def r8_array(values) -> bytes:
    return _value(VT_ARRAY | VT_R8, len(values), struct.pack(f'<{len(values)}d', *values))


def variant_array(items) -> bytes:
    return _value(VT_ARRAY | VT_VARIANT, len(items), b''.join(items))


def packet(serial: int, reserved: int, func: int, args) -> bytes:
    body = b''.join(struct.pack('<I', len(a)) + a for a in args)
    length = 16 + len(body)
    return struct.pack('<BIHHiH', 1, length, serial, reserved, func, len(args)) + body + b'\x04'


class Service:
    """One of DENSO's b-CAP services: a socket and its serial counter (1..65535)."""

    def __init__(self, kind: str, port: int):
        self.kind, self.serial, self.stream = kind, 1, bp.PacketStream()
        family = socket.SOCK_DGRAM if kind == 'udp' else socket.SOCK_STREAM
        self.sock = socket.socket(socket.AF_INET, family)
        self.sock.settimeout(2.0)
        self.sock.connect(('127.0.0.1', port))
        self.handles = []  # (release function, handle), as bcap_service records them

    def call(self, func: int, *args, expect=bp.S_OK):
        """Send a request as bcap_core does; check the HRESULT; -> the reply's Variant."""
        serial = self.serial
        self.serial = self.serial % 0xFFFF + 1
        reserved = serial if self.kind == 'udp' else 0
        self.sock.sendall(packet(serial, reserved, func, args))
        while True:
            data = self.sock.recv(65536)
            assert data, 'the fake closed the connection'
            for reply in self.stream.feed(data):
                if reply.serial == serial and reply.code != bp.S_EXECUTING:
                    assert reply.code == expect, bp.hresult_name(reply.code)
                    return reply.args[0] if reply.args else None

    def open(self, func: int, release: int, *args) -> int:
        """Open an object; -> its handle (recorded for `close`)."""
        value = self.call(func, *args)
        assert value.vt == VT_I4  # bcap_core reads a handle only from a VT_I4 reply
        self.handles.append((release, value.value))
        return value.value

    def close(self):
        """Release every handle, then ServiceStop (BCAPService::Disconnect)."""
        for release, handle in self.handles:  # BCAPService::Disconnect: oldest first
            self.call(release, i4(handle))
        self.call(bp.FuncId.SERVICE_STOP)
        self.sock.close()


CONTROLLER_VARIABLES = ('I*', 'F*', 'D*', 'S*', 'IO*', 'V*', 'P*', 'J*', 'T*', '@MODE', '@LOCK',
                        '@ERROR_CODE', '@EMERGENCY_STOP')
#: Robot variables of config.xml with the VARIANT type it expects (vt attribute).
ROBOT_VARIABLES = {'@CURRENT_POSITION': VT_ARRAY | VT_R8, '@CURRENT_ANGLE': VT_ARRAY | VT_R8,
                   '@SERVO_ON': VT_BOOL, '@SPEED': 4, '@ACCEL': 4, '@DECEL': 4, '@EXTSPEED': 4}
F = bp.FuncId


def denso_initialize(port: int):
    """DensoRobotControl::Initialize up to slave mode; -> (act, watch, handles)."""
    act, watch = Service('udp', port), Service('tcp', port)
    services = (act, watch)
    for s in services:  # BCAPService::Connect
        assert s.call(F.SERVICE_START, bstr(',WDT=400,InvokeTimeout=180000')) is None
    ctrl = [s.open(F.CONTROLLER_CONNECT, F.CONTROLLER_DISCONNECT, bstr(''),
                   bstr('CaoProv.DENSO.VRC'), bstr('localhost'), bstr('')) for s in services]

    def add_variable(func, owners, name):
        return [s.open(func, F.VARIABLE_RELEASE, i4(h), bstr(name), bstr(''))
                for s, h in zip(services, owners, strict=True)]
    version = add_variable(F.CONTROLLER_GET_VARIABLE, ctrl, '@VERSION')
    assert watch.call(F.VARIABLE_GET_VALUE, i4(version[1])).vt == VT_BSTR
    variables = {name: add_variable(F.CONTROLLER_GET_VARIABLE, ctrl, name)
                 for name in CONTROLLER_VARIABLES}
    names = watch.call(F.CONTROLLER_GET_ROBOT_NAMES, i4(ctrl[1]), bstr(''))
    assert names.vt == VT_ARRAY | VT_BSTR and names.value == ('Arm',)
    robot = [s.open(F.CONTROLLER_GET_ROBOT, F.ROBOT_RELEASE, i4(h), bstr('Arm'), bstr(''))
             for s, h in zip(services, ctrl, strict=True)]
    for name in ROBOT_VARIABLES:
        variables[name] = add_variable(F.ROBOT_GET_VARIABLE, robot, name)
    tasks = watch.call(F.CONTROLLER_GET_TASK_NAMES, i4(ctrl[1]), bstr(''))
    assert tasks.vt == VT_ARRAY | VT_BSTR and tasks.value == ()
    type_name = add_variable(F.ROBOT_GET_VARIABLE, robot, '@TYPE_NAME')
    assert watch.call(F.VARIABLE_GET_VALUE, i4(type_name[1])).value.startswith('VS-087')
    assert watch.call(F.CONTROLLER_EXECUTE, i4(ctrl[1]), bstr('ClearError'), empty()) is None
    joints = watch.call(F.ROBOT_EXECUTE, i4(robot[1]), bstr('HighCurJntEx'), empty())
    assert joints.vt == VT_ARRAY | VT_R8 and len(joints.value) == 9  # time stamp, J1..J8
    watch.call(F.VARIABLE_PUT_VALUE, i4(variables['@SERVO_ON'][1]), boolean(True))
    h = i4(robot[0])
    act.call(F.ROBOT_EXECUTE, h, bstr('slvSendFormat'), i4(0x120))
    act.call(F.ROBOT_EXECUTE, h, bstr('slvRecvFormat'), i4(0x124))
    act.call(F.ROBOT_EXECUTE, h, bstr('TakeArm'), i4_array([0, 1]))
    act.call(F.ROBOT_EXECUTE, h, bstr('slvChangeMode'), i4(0x202))
    return act, watch, {'ctrl': ctrl, 'robot': robot, 'var': variables,
                        'joints_deg': list(joints.value[1:])}


def denso_write(act, handles, joints_deg, expect=bp.S_OK):
    """DensoRobotControl::write: one J-type slvMove with mini and hand I/O."""
    pose = [*joints_deg[:6], 0.0, 0.0, float(0x400000 | 0x3F)]
    return act.call(F.ROBOT_EXECUTE, i4(handles['robot'][0]), bstr('slvMove'),
                    variant_array([r8_array(pose), i4(0), i4(0)]), expect=expect)


@pytest.fixture()
def fake():
    with FakeRc8(port=0, max_empty_cycles=10) as server:  # a loaded test machine stalls
        yield server


def test_denso_ros2_driver_starts_streams_joints_and_stops(fake):
    act, watch, handles = denso_initialize(fake.port)
    assert fake.slave_mode == 0x202 and fake.arm_taken
    for name, vt in ROBOT_VARIABLES.items():  # the WATCH service's polling (DensoVariable)
        assert watch.call(F.VARIABLE_GET_VALUE, i4(handles['var'][name][1])).vt == vt
    for name in ('@MODE', '@ERROR_CODE'):
        assert watch.call(F.VARIABLE_GET_VALUE, i4(handles['var'][name][1])).vt == VT_I4
    start = np.array(handles['joints_deg'][:6])
    for k in range(1, 101):  # J1 turns 2 degrees in 0.8 s
        joints = start + [0.02 * k, 0, 0, 0, 0, 0]
        reply = denso_write(act, handles, [*joints, 0.0, 0.0])
        assert reply.vt == VT_ARRAY | VT_VARIANT and len(reply.value) == 3  # pose, mini, hand
        pose_joints, mini, hand = reply.value
        assert pose_joints.vt == VT_ARRAY | VT_R8 and len(pose_joints.value) == 7 + 8
        assert mini.vt == VT_I4 and hand.vt == VT_I4
        np.testing.assert_allclose(pose_joints.value[7:13], joints, atol=1e-9)
    position = np.array(pose_joints.value[:3]) / 1000
    np.testing.assert_allclose(fake.commanded_endpoint(), position, atol=1e-9)
    h = i4(handles['robot'][0])
    act.call(F.ROBOT_EXECUTE, h, bstr('slvChangeMode'), i4(0))  # ChangeMode(0) service call
    act.call(F.ROBOT_EXECUTE, h, bstr('GiveArm'), empty())
    assert fake.slave_mode == 0 and not fake.arm_taken and fake.error_code == 0
    act.close()
    watch.close()
    assert fake.controller.handle_count() == 0


def test_denso_ros2_driver_reads_every_error_after_a_failed_write(fake):
    act, watch, handles = denso_initialize(fake.port)
    joints = handles['joints_deg']
    denso_write(act, handles, joints)
    fake.inject('error', hresult=0x84201482)
    denso_write(act, handles, joints, expect=0x84201482)
    # hasError(): @ERROR_CODE != 0, so it leaves slave mode and lists the current errors.
    code = watch.call(F.VARIABLE_GET_VALUE, i4(handles['var']['@ERROR_CODE'][1]))
    assert code.vt == VT_I4 and code.value & 0xFFFFFFFF == 0x84201482
    h = i4(handles['robot'][0])
    act.call(F.ROBOT_EXECUTE, h, bstr('slvChangeMode'), i4(0))
    act.call(F.ROBOT_EXECUTE, h, bstr('GiveArm'), empty())
    c = i4(handles['ctrl'][1])
    count = watch.call(F.CONTROLLER_EXECUTE, c, bstr('GetCurErrorCount'), empty())
    assert count.vt == VT_I4 and count.value == 1
    for index in range(count.value - 1, -1, -1):
        info = watch.call(F.CONTROLLER_EXECUTE, c, bstr('GetCurErrorInfo'), i4(index))
        assert info.vt == VT_ARRAY | VT_VARIANT
        assert info.value[0].vt == VT_I4 and info.value[0].value & 0xFFFFFFFF == 0x84201482
        assert info.value[1].vt == VT_BSTR and 'buffer is empty' in info.value[1].value
    watch.call(F.CONTROLLER_EXECUTE, c, bstr('GetCurErrorInfo'), i4(1), expect=bp.E_INVALIDARG)
    text = watch.call(F.CONTROLLER_EXECUTE, c, bstr('GetErrorDescription'), i4(-2078272382))
    assert text.vt == VT_BSTR and text.value
    watch.call(F.CONTROLLER_EXECUTE, c, bstr('ClearError'), empty())
    assert fake.error_code == 0
    act.close()
    watch.close()


def test_denso_udp_retries_are_answered_under_the_retry_serial(fake):
    """bcap_core re-sends a UDP request under a new serial, reserved = the first serial."""
    act = Service('udp', fake.port)
    act.call(F.SERVICE_START, bstr(',WDT=400,InvokeTimeout=180000'))
    request = [bstr(''), bstr('CaoProv.DENSO.VRC'), bstr('localhost'), bstr('')]
    act.sock.sendall(packet(7, 7, F.CONTROLLER_CONNECT, request))
    first = bp.decode_packet(act.sock.recv(600))
    act.sock.sendall(packet(8, 7, F.CONTROLLER_CONNECT, request))  # its reply was "lost"
    retry = bp.decode_packet(act.sock.recv(600))
    assert (first.serial, retry.serial) == (7, 8)
    assert retry.code == bp.S_OK and retry.args == first.args  # answered, not run again
    assert fake.controller.handle_count() == 1


def test_orin_bcap_python_client_streams_p_poses_with_the_extra_element(fake):
    """Replay orin_bcap's Python client: TCP, reserved 0, float lists as R8 arrays, None EMPTY."""
    tcp = Service('tcp', fake.port)
    tcp.call(F.SERVICE_START, bstr(',WDT=400'))
    ctrl = tcp.open(F.CONTROLLER_CONNECT, F.CONTROLLER_DISCONNECT, bstr(''),
                    bstr('CaoProv.DENSO.VRC'), bstr('localhost'), bstr(''))
    robot = tcp.open(F.CONTROLLER_GET_ROBOT, F.ROBOT_RELEASE, i4(ctrl), bstr('Arm'), bstr(''))
    h = i4(robot)
    tcp.call(F.ROBOT_EXECUTE, h, bstr('TakeArm'), i4_array([0, 1]))
    tcp.call(F.ROBOT_EXECUTE, h, bstr('Motor'), i4_array([1, 0]))
    tcp.call(F.ROBOT_EXECUTE, h, bstr('ExtSpeed'), r8_array([100.0, 100.0, 100.0]))
    tcp.call(F.ROBOT_EXECUTE, h, bstr('slvRecvFormat'), i4_array([0x14, 1]))
    tcp.call(F.ROBOT_EXECUTE, h, bstr('slvChangeMode'), i4(0x201))
    pose = list(tcp.call(F.ROBOT_EXECUTE, h, bstr('CurPos'), empty()).value)
    started = time.monotonic()
    for _ in range(50):
        pose[0] -= 0.5
        reply = tcp.call(F.ROBOT_EXECUTE, h, bstr('slvMove'), r8_array([*pose, 0.0]))
        stamp, pose_joints = reply.value  # 0x14: time stamp, then P and J
        assert stamp.vt == VT_I4 and len(pose_joints.value) == 15
        assert list(pose_joints.value[:7]) == pose
    assert time.monotonic() - started >= 49 * 0.008 * 0.9  # paced by the controller cycle
    tcp.call(F.ROBOT_EXECUTE, h, bstr('slvChangeMode'), i4(0))
    tcp.call(F.ROBOT_EXECUTE, h, bstr('Motor'), bstr('0'))  # a BSTR "0" is 0: servo off
    assert not fake.controller.servo_on
    tcp.call(F.ROBOT_EXECUTE, h, bstr('GiveArm'), empty())
    tcp.close()
