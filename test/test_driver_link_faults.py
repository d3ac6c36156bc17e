"""Link faults and the safety state machine: vanished clients, malformed input, servo, jumps.

Over real sockets against the fake's server, and on the controller model directly.
"""

import socket
import struct
import threading
import time

import numpy as np
import pytest
from driver_helpers import enter_slave, holder_and_other, open_robot
from wait_helpers import wait_until

from obb_fabric_driver import bcap_protocol as bp
from obb_fabric_driver import vs087_kinematics as kin
from obb_fabric_driver.bcap_client import BcapClient
from obb_fabric_driver.bcap_protocol import VT, Variant
from obb_fabric_driver.fake_rc8 import FakeRc8
from obb_fabric_driver.rc8_controller import (
    E_CONNECTION_EXPIRED,
    E_FIGURE_JUMP,
    E_JOINT_ACCEL,
    E_JOINT_RANGE,
    E_JOINT_SPEED,
    E_MOTOR_OFF,
    E_MOVE_HALTED,
    E_SPEED_LIMIT,
    JOINT_ACCEL_LIMITS,
    Client,
    Deferred,
    Rc8Controller,
    Success,
)


@pytest.fixture()
def fake():
    with FakeRc8(port=0, max_empty_cycles=10, frame_timeout_s=0.2) as server:
        yield server


@pytest.mark.parametrize('protocol', ['udp', 'tcp'])
def test_a_silent_arm_holder_is_expired_after_its_wdt(fake, protocol):
    client = BcapClient(f'{protocol}:127.0.0.1:{fake.port}', timeout_s=1.0,
                        service_option=',WDT=100').open()
    _, robot = open_robot(client)
    enter_slave(client, robot)
    pose = client.read_variable(robot, '@CURRENT_POSITION')
    for _ in range(5):
        pose[0] -= 1.0
        client.robot_execute(robot, 'slvMove', pose)
    assert fake.arm_taken and fake.slave_mode == 0x201
    started = time.monotonic()  # the client vanishes: no ServiceStop, no close, no packet
    assert wait_until(lambda: not fake.arm_taken)
    assert 0.09 <= time.monotonic() - started < 1.0
    assert fake.slave_mode == 0 and fake.expired == 1
    assert fake.error_code in (E_CONNECTION_EXPIRED, bp.E_BUF_EMPTY)  # the robot stopped
    assert fake.controller.handle_count() == 0
    if protocol == 'udp':  # the peer is forgotten: its old handles are gone
        with pytest.raises(bp.HandleError):
            client.robot_execute(robot, 'slvGetMode')
    else:  # the connection is closed
        with pytest.raises(bp.LinkLostError):
            client.robot_execute(robot, 'slvGetMode')
    client.close()
    with BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=1.0) as other:
        controller, robot = open_robot(other)
        other.controller_execute(controller, 'ClearError')
        other.robot_execute(robot, 'TakeArm', [0, 1])  # the arm is free again
        other.robot_execute(robot, 'GiveArm')


@pytest.mark.parametrize('protocol', ['udp', 'tcp'])
def test_a_sim_paced_fake_times_the_arm_holder_on_the_simulation_clock(protocol):
    """A twin slower than real time (or paused) must not expire its client on wall time."""
    with FakeRc8(port=0, self_paced=False) as fake:
        client = BcapClient(f'{protocol}:127.0.0.1:{fake.port}', timeout_s=1.0,
                            service_option=',WDT=100').open()
        _, robot = open_robot(client)
        enter_slave(client, robot)
        time.sleep(0.5)  # five WDTs of wall time, but no simulated time: kept
        assert fake.arm_taken and fake.expired == 0
        for k in range(1, 11):  # 80 ms of simulated time over another 0.4 s of wall time
            fake.run_cycle(k * 0.008)
            time.sleep(0.04)
        assert fake.arm_taken and fake.expired == 0
        fake.run_cycle(0.2)  # 200 ms of simulated silence: past the WDT
        assert wait_until(lambda: not fake.arm_taken, timeout=1.0)
        assert fake.expired == 1 and fake.slave_mode == 0
        client.close()


def test_an_idle_client_without_the_arm_is_kept(fake):
    with BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=1.0,
                    service_option=',WDT=100') as client:
        _, robot = open_robot(client)
        time.sleep(0.4)
        assert client.read_variable(robot, '@TYPE_NAME') == 'VS-087'
    assert fake.expired == 0


def raw_tcp(port):
    sock = socket.create_connection(('127.0.0.1', port), timeout=2.0)
    return sock


def read_reply(sock):
    """One reply packet, or None when the fake closed the connection."""
    stream = bp.PacketStream()
    while True:
        data = sock.recv(65536)
        if not data:
            return None
        packets = stream.feed(data)
        if packets:
            return packets[0]


def test_serial_0_from_the_arm_holder_is_answered_and_the_arm_released_on_close(fake):
    sock = raw_tcp(fake.port)
    calls = [(bp.FuncId.SERVICE_START, ['']),
             (bp.FuncId.CONTROLLER_CONNECT, ['', 'CaoProv.DENSO.VRC', 'localhost', ''])]
    for func, args in calls:
        sock.sendall(bp.encode_packet(0, func, args))
        reply = read_reply(sock)
        assert (reply.serial, reply.code) == (0, bp.S_OK)
    controller = reply.value
    for func, args in [(bp.FuncId.CONTROLLER_GET_ROBOT, [controller, 'Arm', ''])]:
        sock.sendall(bp.encode_packet(0, func, args))
        robot = read_reply(sock).value
    sock.sendall(bp.encode_packet(0, bp.FuncId.ROBOT_EXECUTE, [robot, 'TakeArm', [0, 1]]))
    assert read_reply(sock).code == bp.S_OK and fake.arm_taken
    sock.close()
    assert wait_until(lambda: not fake.arm_taken)


@pytest.mark.parametrize('name, data, closes', [
    ('unknown VT', None, False),
    ('bad SOH', b'\x02' + bp.encode_packet(5, 1, [''])[1:], True),
    ('bad EOT', bp.encode_packet(5, 1, [''])[:-1] + b'\x05', True),
    ('oversized length', b'\x01' + struct.pack('<I', 400_000) + b'\x05\x00', True),
    ('length below 16', b'\x01' + struct.pack('<I', 8) + b'\x05\x00\x00\x00\x00\x00', True),
    ('truncated', bp.encode_packet(5, 1, [''])[:-6], True),
])
def test_malformed_tcp_input_gets_an_error_reply_or_a_close_never_a_stall(fake, name, data,
                                                                         closes):
    if data is None:  # a good frame whose argument has the VT 0x7777
        good = bytearray(bp.encode_packet(5, 1, ['']))
        good[19:21] = struct.pack('<H', 0x7777)
        data = bytes(good)
    sock = raw_tcp(fake.port)
    started = time.monotonic()
    sock.sendall(data)
    reply = read_reply(sock)
    assert time.monotonic() - started < 1.0
    assert reply is not None and reply.code == bp.E_INVALIDPACKET
    if closes:
        assert read_reply(sock) is None  # then the connection is closed
    else:
        sock.sendall(bp.encode_packet(6, bp.FuncId.SERVICE_START, ['']))
        assert read_reply(sock).code == bp.S_OK  # the link goes on
    sock.close()
    with BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=1.0) as client:  # still served
        assert client.read_variable(open_robot(client)[1], '@TYPE_NAME') == 'VS-087'


def test_malformed_udp_datagrams_get_an_error_reply(fake):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(1.0)
    sock.connect(('127.0.0.1', fake.port))
    for data in (b'\x01\x10\x00', bp.encode_packet(9, 1, [''])[:-1] + b'\x00', b'x' * 600):
        sock.send(data)
        assert bp.decode_packet(sock.recv(600)).code == bp.E_INVALIDPACKET
    sock.close()


def test_only_the_arm_holder_switches_the_servo_and_servo_off_stops_motion(fake):
    with holder_and_other(fake.port) as (owner, robot, other, robot2):
        with pytest.raises(bp.AccessDeniedError):
            other.write_variable(robot2, '@SERVO_ON', False)
        with pytest.raises((bp.AccessDeniedError, bp.SlaveModeForbiddenError)):
            other.robot_execute(robot2, 'Motor', [0, 0])
        with pytest.raises(bp.AccessDeniedError):
            other.write_variable(robot2, '@EXTSPEED', 50.0)
        assert fake.controller.servo_on
        pose = owner.read_variable(robot, '@CURRENT_POSITION')
        for _ in range(3):
            pose[0] -= 1.0
            owner.robot_execute(robot, 'slvMove', pose)  # the owner still moves the robot
        owner.write_variable(robot, '@SERVO_ON', False)  # the owner switches it off
        stopped = fake.commanded_endpoint()
        with pytest.raises(bp.NotSlaveModeError):  # the error ended slave mode
            pose[0] -= 1.0
            owner.robot_execute(robot, 'slvMove', pose)
        np.testing.assert_array_equal(fake.commanded_endpoint(), stopped)
        code, _ = owner.controller_execute(owner.controller_connect(), 'GetCurErrorInfo', 0)
        assert code & 0xFFFFFFFF == E_MOTOR_OFF


@pytest.mark.parametrize('change, error', [((5, 90.0), E_SPEED_LIMIT), ((6, 1.0), E_FIGURE_JUMP),
                                           ((3, 10.0), E_SPEED_LIMIT)])
def test_orientation_and_figure_jumps_are_refused_like_position_jumps(fake, change, error):
    with BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=1.0) as client:
        _, robot = open_robot(client)
        enter_slave(client, robot)
        pose = client.read_variable(robot, '@CURRENT_POSITION')
        index, delta = change  # RZ +90 deg, figure 5 -> 6, RX +10 deg in one cycle
        pose[index] += delta
        with pytest.raises(bp.BcapError) as raised:
            client.robot_execute(robot, 'slvMove', pose)
        assert raised.value.hresult == error
        assert fake.pose_log()[0].size == 0


# --- the controller model without sockets ---------------------------------------------------

def session(ctrl, client, mode, recv=0x14):
    ctrl.service_start(client, ',WDT=400')
    h = ctrl.connect(client, '', 'CaoProv.DENSO.VRC', 'localhost', '')
    robot = ctrl.get_robot(client, h, Variant(VT.BSTR, 'Arm'), '')
    s = lambda v: Variant(VT.BSTR, v)  # noqa: E731
    ctrl.robot_execute(client, robot, s('Motor'), Variant(VT.BSTR, '1'))
    ctrl.robot_execute(client, robot, s('slvRecvFormat'), Variant(VT.I4, recv))
    ctrl.robot_execute(client, robot, s('TakeArm'), Variant(VT.ARRAY | VT.I4, (0, 1)))
    ctrl.robot_execute(client, robot, s('slvChangeMode'), Variant(VT.I4, mode))
    return lambda values: ctrl.robot_execute(
        client, robot, s('slvMove'), Variant(VT.ARRAY | VT.R8, tuple(values)))


def test_joint_streaming_on_the_model_reports_forward_kinematics():
    ctrl, client = Rc8Controller(), Client('model')
    move = session(ctrl, client, 0x202)
    start = np.degrees(ctrl.joints())
    replies = []
    for k in range(1, 26):  # J2 and J3 1.25 degrees in 25 cycles
        q = start + [0, 0.05 * k, -0.05 * k, 0, 0, 0]
        deferred = move([*q, 0, 0])
        assert isinstance(deferred, Deferred)
        ctrl.run_cycle(k * 0.008)
        deferred.then(lambda code, value: replies.append((code, value)))
    code, value = replies[-1]
    assert code == bp.S_OK
    stamp, pose_joints = value.value  # receive format 0x14: time stamp, P + J
    assert stamp.value == 25 * 8  # milliseconds (no unit given)
    reported = np.array(pose_joints.value)
    expected = kin.forward(np.radians(q))
    np.testing.assert_allclose(reported[:3] / 1000, expected[:3, 3], atol=1e-9)
    np.testing.assert_allclose(reported[7:13], q, atol=1e-9)
    np.testing.assert_allclose(ctrl.commanded_endpoint(), expected[:3, 3], atol=1e-12)


@pytest.mark.parametrize('joint, target, code', [(4, 'step 2.5', E_JOINT_SPEED + 3),
                                                 (5, -121.0, E_JOINT_RANGE + 4)])
def test_joint_errors_carry_the_rc8_code_of_their_joint_and_end_slave_mode(joint, target, code):
    ctrl, client = Rc8Controller(), Client('model')
    move = session(ctrl, client, 0x202)
    q = np.degrees(ctrl.joints())
    # J4 may turn 4.32 rad/s = 1.98 deg per cycle (the flange turns 2.5 deg and moves 4 mm:
    # within the flange's own limits); J5's range is +-120 deg
    q[joint - 1] = q[joint - 1] + 2.5 if target == 'step 2.5' else target
    replies = []
    move([*q, 0, 0]).then(lambda hresult, _: replies.append(hresult))
    ctrl.run_cycle(0.008)
    assert replies == [code] and ctrl.error_code == code and ctrl.slave_mode == 0
    with pytest.raises(bp.BcapError) as raised:  # the error ended slave mode
        move([*q, 0, 0])
    assert raised.value.hresult == bp.E_NOT_SLAVE_MODE
    h = ctrl.connect(client, '', '', '', '')
    text = ctrl.controller_execute(client, h, Variant(VT.BSTR, 'GetErrorDescription'),
                                   Variant(VT.I4, code - (1 << 32)))
    assert f'J{joint}' in text.value
    ctrl.raise_error(bp.E_BUF_EMPTY)
    newest = ctrl.controller_execute(client, h, Variant(VT.BSTR, 'GetCurErrorInfo'),
                                     Variant(VT.I4, 0))
    assert newest.value[0].value & 0xFFFFFFFF == bp.E_BUF_EMPTY  # index 0: the newest


@pytest.mark.parametrize('case', ['ramp', 'jump from rest', 'sudden stop'])
def test_joint_accelerations_are_checked_over_consecutive_commands(case):
    """J1's acceleration over consecutive commands, on the model.

    Up to 1 degree per cycle (2.2 rad/s, within its 3.14) in 0.05-degree steps of its step
    (14 rad/s^2) is taken; the same speed from rest, or a stop from it within one cycle
    (273 rad/s^2), is the RC8's 0x84204041 (J1's acceleration) and ends slave mode.
    """
    ctrl, client = Rc8Controller(), Client('model')
    move = session(ctrl, client, 0x202)
    q = np.degrees(ctrl.joints())
    steps = {'ramp': np.arange(1, 21) * 0.05, 'jump from rest': [1.0],
             'sudden stop': [*np.arange(1, 21) * 0.05, 0.0]}[case]
    assert np.radians(1.0) / 0.008**2 > JOINT_ACCEL_LIMITS[0] > np.radians(0.05) / 0.008**2
    replies = []
    for k, step in enumerate(steps):
        q = q + [step, 0, 0, 0, 0, 0]
        move([*q, 0, 0]).then(lambda hresult, _: replies.append(hresult))
        ctrl.run_cycle((k + 1) * 0.008)
    if case == 'ramp':
        assert replies == [bp.S_OK] * len(steps) and ctrl.slave_mode == 0x202
        return
    assert replies[-1] == E_JOINT_ACCEL and replies[:-1] == [bp.S_OK] * (len(steps) - 1)
    assert ctrl.error_code == E_JOINT_ACCEL and ctrl.slave_mode == 0
    assert len(ctrl.pose_log()[0]) == len(steps) - 1  # the refused pose was not taken


def test_denso_s_own_rc8_slave_mode_sample_runs_on_the_model():
    """DENSO WAVE's RC8 slave-mode sample (bCapSlvMove.c, 2013, public), call by call.

    Its spelling ("Takearm", "Givearm"), "" for no argument, BSTR numbers ("1", "2"),
    Robot_Move 1 "@E J1" (global J1), then buffered J mode from rest: J1 + k / 10 degrees
    and J2 + 10 sin(2 pi k / 100) degrees, 171 rad/s^2 on J2 in its first cycle, which the
    acceleration check must take.
    """
    ctrl, client = Rc8Controller(), Client('model')
    s = lambda v: Variant(VT.BSTR, v)  # noqa: E731
    ctrl.service_start(client, '')
    h = ctrl.connect(client, s(''), s('caoProv.DENSO.VRC'), s('192.168.0.1'), s(''))
    robot = ctrl.get_robot(client, h, s(''), s(''))
    taught = np.degrees(ctrl.joints()) + [5, 0, 0, 0, 0, 0]
    j1 = ctrl.get_variable(client, h, s('J1'), 'controller')
    ctrl.put_value(client, j1, Variant(VT.ARRAY | VT.R4, (*taught, 0, 0)))
    ctrl.robot_execute(client, robot, s('Takearm'), s(''))
    ctrl.robot_execute(client, robot, s('Motor'), s('1'))
    arrived = []
    ctrl.robot_move(client, robot, Variant(VT.I4, 1), s('@E J1'), s('')).then(
        lambda hresult, _: arrived.append(hresult))
    t = 0.0
    while not arrived:
        t += 0.008
        ctrl.run_cycle(t)
    assert arrived == [bp.S_OK]
    q0 = np.array(ctrl.robot_execute(client, robot, s('CurJnt'), s('')).value)
    np.testing.assert_allclose(q0[:6], taught, atol=1e-4)   # R4 global
    ctrl.robot_execute(client, robot, s('slvChangeMode'), s('2'))
    for k in range(100):
        q = q0 + [k / 10, 10 * np.sin(2 * np.pi * k / 100), 0, 0, 0, 0, 0, 0]
        ctrl.robot_execute(client, robot, s('slvMove'), Variant(VT.ARRAY | VT.R8, tuple(q)))
        t += 0.008
        ctrl.run_cycle(t)
    ctrl.robot_execute(client, robot, s('slvMove'), Variant(VT.ARRAY | VT.R8, tuple(q)))
    ctrl.run_cycle(t + 0.008)
    assert ctrl.error_code == 0
    np.testing.assert_allclose(np.degrees(ctrl.joints())[:2], q[:2], atol=1e-9)
    ctrl.robot_execute(client, robot, s('slvChangeMode'), s('0'))
    ctrl.robot_execute(client, robot, s('Motor'), s('0'))
    ctrl.robot_execute(client, robot, s('Givearm'), s(''))
    assert not ctrl.arm_taken and not ctrl.servo_on and ctrl.error_code == 0


def test_buffered_mode_reports_s_buf_full_then_refuses_with_e_buf_full():
    ctrl, client = Rc8Controller(max_empty_cycles=0), Client('model')
    move = session(ctrl, client, 0x001, recv=0x01)
    pose = list(ctrl._p_pose())
    replies = []
    for _ in range(10):
        pose[0] -= 0.5
        replies.append(move(pose))
    assert isinstance(replies[-1], Success) and replies[-1].hresult == bp.S_BUF_FULL
    assert not any(isinstance(r, Success) for r in replies[:-1])
    with pytest.raises(bp.BcapError) as raised:
        move(pose)
    assert raised.value.hresult == bp.E_BUF_FULL
    for k in range(10):
        ctrl.run_cycle((k + 1) * 0.008)
    assert ctrl.error_code == 0 and len(ctrl.pose_log()[0]) == 10
    ctrl.run_cycle(0.088)  # the buffer ran dry while moving: strict stop
    assert ctrl.error_code == bp.E_BUF_EMPTY


def test_t_type_and_asynchronous_modes_on_the_model():
    ctrl, client = Rc8Controller(), Client('model')
    move = session(ctrl, client, 0x103, recv=0x05)  # T pose, asynchronous; reply T + J
    flange = kin.forward(ctrl.joints())
    t_pose = [*(flange[:3, 3] * 1000), *flange[:3, 1], *flange[:3, 2], 5.0]
    for k in range(1, 11):
        t_pose[1] += 0.5  # y + 0.5 mm a cycle
        reply = move(t_pose)  # answered at once with the state before the cycle
        assert reply.vt == VT.ARRAY | VT.R8 and len(reply.value) == 10 + 8
        ctrl.run_cycle(k * 0.008)
    np.testing.assert_allclose(ctrl.commanded_endpoint() * 1000, t_pose[:3], atol=1e-9)
    move(t_pose[:3] + [1.0, 0, 0, 1.0, 0, 0, 5.0])  # O and A not orthogonal
    ctrl.run_cycle(0.088)
    assert ctrl.error_code != 0


def test_robot_move_ptp_and_cp_in_normal_mode_and_halt_from_another_client(fake):
    with BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=3.0) as client, \
            BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=1.0) as monitor:
        _, robot = open_robot(client)
        client.robot_execute(robot, 'TakeArm', [0, 1])
        client.robot_execute(robot, 'Motor', [1, 0])
        client.robot_execute(robot, 'ExtSpeed', [100.0, 100.0, 100.0])
        started = time.monotonic()
        client.call(bp.FuncId.ROBOT_MOVE, [robot, 1, '@P P(250, 450, -950, 180, 0, 0, 5)', ''])
        assert time.monotonic() - started > 0.05  # answered when the robot arrived
        pose = client.read_variable(robot, '@CURRENT_POSITION')
        np.testing.assert_allclose(pose[:3], [250, 450, -950], atol=1e-6)
        target = Variant(VT.ARRAY | VT.VARIANT, (
            Variant(VT.ARRAY | VT.R4, (300.0, 450.0, -1000.0, 180.0, 0.0, 0.0, 5.0)),
            Variant(VT.I4, 1), Variant(VT.I4, -1)))
        client.call(bp.FuncId.ROBOT_MOVE, [robot, 2, target, ''])  # a straight line
        times, poses = fake.pose_log()
        line = poses[-10:, :3] - [250, 450, -950]
        direction = np.array([50.0, 0, -50]) / np.linalg.norm([50.0, 0, -50])
        np.testing.assert_allclose(np.cross(line, direction), 0, atol=1e-6)
        np.testing.assert_allclose(poses[-1, :3], [300, 450, -1000], atol=1e-6)
        _, robot2 = open_robot(monitor)
        client.robot_execute(robot, 'ExtSpeed', [5.0, 5.0, 5.0])
        result = []
        mover = threading.Thread(target=lambda: result.append(_move_or_error(
            client, robot, '@P P(350, 450, -1000, 180, 0, 0, 5)')))
        mover.start()
        time.sleep(0.2)
        monitor.call(bp.FuncId.ROBOT_HALT, [robot2, ''])  # DENSO halts on its WATCH service
        mover.join(3.0)
        assert result == [E_MOVE_HALTED]
        stopped = fake.commanded_endpoint()
        assert 0.300 < stopped[0] < 0.350
        with pytest.raises(bp.AccessDeniedError):  # only the arm holder moves the robot
            monitor.call(bp.FuncId.ROBOT_MOVE, [robot2, 1, 'J(0, 0, 90, 0, 90, 0)', ''])


def _move_or_error(client, robot, pose):
    try:
        client.call(bp.FuncId.ROBOT_MOVE, [robot, 1, pose, ''])
    except bp.BcapError as exc:
        return exc.hresult
    return bp.S_OK
