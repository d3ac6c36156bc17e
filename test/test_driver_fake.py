"""The b-CAP client against fake_rc8 over real loopback sockets: calls, errors, keep-alives."""

import socket
import threading
import time

import numpy as np
import pytest
from driver_helpers import enter_slave, holder_and_other, open_robot
from wait_helpers import wait_until

from obb_fabric_driver import bcap_protocol as bp
from obb_fabric_driver.bcap_client import BcapClient, ReplyTimeoutError, parse_connection
from obb_fabric_driver.fake_rc8 import E_SPEED_LIMIT, E_WORKSPACE, FakeRc8
from obb_fabric_driver.rc8_controller import E_MOTOR_OFF


@pytest.fixture()
def fake():
    with FakeRc8(port=0, max_empty_cycles=10) as server:  # a loaded machine stalls for ms
        yield server


def test_connection_strings():
    assert str(parse_connection('udp')) == 'udp:127.0.0.1:5007'
    assert str(parse_connection('tcp:10.0.0.2:5008')) == 'tcp:10.0.0.2:5008'
    with pytest.raises(ValueError):
        parse_connection('http:1.2.3.4')


@pytest.mark.parametrize('protocol', ['tcp', 'udp'])
def test_variables_and_release_of_every_handle(fake, protocol):
    with BcapClient(f'{protocol}:127.0.0.1:{fake.port}', timeout_s=1.0) as client:
        controller, robot = open_robot(client)
        assert client.read_variable(robot, '@TYPE_NAME') == 'VS-087'
        assert client.read_variable(robot, '@CURRENT_POSITION') == [
            350.0, 450.0, -1000.0, 180.0, 0.0, 0.0, 5.0]
        assert len(client.read_variable(robot, '@CURRENT_ANGLE')) == 8
        assert client.read_variable(robot, '@SERVO_ON') is False
        client.write_variable(robot, '@SERVO_ON', True)
        assert client.read_variable(robot, '@SERVO_ON') is True
        assert client.read_variable(controller, '@ERROR_CODE', robot=False) == 0
        assert client.read_variable(controller, '@EMERGENCY_STOP', robot=False) is False
        held = client.robot_get_variable(robot, '@CURRENT_POSITION')  # left for close()
        with pytest.raises(bp.InvalidArgError):
            client.robot_get_variable(robot, '@NO_SUCH_VARIABLE')
        with pytest.raises(bp.HandleError):
            client.variable_get_value(held + 100)
        assert fake.controller.handle_count() == 3
    assert fake.controller.handle_count() == 0


def test_slave_mode_commands_need_their_preconditions(fake):
    with BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=1.0) as client:
        _, robot = open_robot(client)
        with pytest.raises(bp.NotSlaveModeError):
            client.robot_execute(robot, 'slvMove', [350.0, 450, -1000, 180, 0, 0, 5])
        client.robot_execute(robot, 'TakeArm', [0, 1])
        with pytest.raises(bp.BcapError) as raised:  # servo off
            client.robot_execute(robot, 'slvChangeMode', 0x201)
        assert raised.value.hresult == E_MOTOR_OFF
        with pytest.raises(bp.InvalidArgError):
            client.robot_execute(robot, 'slvChangeMode', 0x301)
        client.write_variable(robot, '@SERVO_ON', True)
        client.robot_execute(robot, 'slvChangeMode', 0x201)
        assert client.robot_execute(robot, 'slvGetMode') == 0x201
        with pytest.raises(bp.SlaveModeForbiddenError):
            client.robot_execute(robot, 'GiveArm')
        client.robot_execute(robot, 'slvChangeMode', 0)
        client.robot_execute(robot, 'GiveArm')
        assert not fake.arm_taken


def test_synchronous_slvmove_answers_on_the_cycle_and_starving_stops_the_robot(fake):
    with BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=1.0) as client:
        controller, robot = open_robot(client)
        enter_slave(client, robot)
        pose = client.read_variable(robot, '@CURRENT_POSITION')
        stamps = []
        for _ in range(20):
            pose[0] -= 1.0
            stamp, reported = client.robot_execute(robot, 'slvMove', pose)
            stamps.append(stamp)
            assert reported == pose
        ticks = np.diff(stamps) / 8000.0  # microsecond timestamps, one cycle apart
        assert np.all(ticks >= 1) and np.median(ticks) == 1
        time.sleep(0.3)  # the stream starves (> 10 cycles) while the robot moves
        with pytest.raises(bp.NotSlaveModeError):  # the error ended slave mode
            client.robot_execute(robot, 'slvMove', pose)
        assert client.robot_execute(robot, 'slvGetMode') == 0
        code, text = client.controller_execute(controller, 'GetCurErrorInfo')
        assert code & 0xFFFFFFFF == bp.E_BUF_EMPTY and 'buffer is empty' in text
        np.testing.assert_allclose(fake.commanded_endpoint(), np.array(pose[:3]) / 1000)
        client.robot_execute(robot, 'slvChangeMode', 0)
        client.controller_execute(controller, 'ClearError')
        assert client.read_variable(controller, '@ERROR_CODE', robot=False) == 0


@pytest.mark.parametrize('step_mm, error', [(20.0, E_SPEED_LIMIT), (None, E_WORKSPACE)])
def test_controller_limits_raise_controller_errors(fake, step_mm, error):
    with BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=1.0) as client:
        controller, robot = open_robot(client)
        enter_slave(client, robot)
        pose = client.read_variable(robot, '@CURRENT_POSITION')
        if step_mm is None:
            pose[2] = 0.0  # far above the motion space
        else:
            pose[0] += step_mm  # 20 mm in 8 ms = 2.5 m/s
        with pytest.raises(bp.BcapError) as raised:
            client.robot_execute(robot, 'slvMove', pose)
        assert raised.value.hresult == error
        assert fake.error_code == error
        assert fake.pose_log()[0].size == 0


def test_keep_alives_stretch_a_slow_call_and_a_hard_deadline_cuts_it(fake):
    with BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=0.3,
                    service_option=',WDT=80') as client:
        _, robot = open_robot(client)
        enter_slave(client, robot)
        pose = client.read_variable(robot, '@CURRENT_POSITION')
        fake.inject('slow', delay_s=0.7)
        started = time.monotonic()
        client.robot_execute(robot, 'slvMove', pose)  # 0.7 s > timeout, kept alive every 80 ms
        assert time.monotonic() - started >= 0.69
        fake.inject('slow', delay_s=0.7)
        with pytest.raises(ReplyTimeoutError):
            client.robot_execute(robot, 'slvMove', pose, deadline_s=0.3)
        with pytest.raises(bp.BusyError):  # the slow call still runs on the controller
            client.robot_execute(robot, 'slvGetMode')


class _LossyProxy:
    """A UDP relay that drops the first `drop` client datagrams."""

    def __init__(self, port, drop):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(('127.0.0.1', 0))
        self.port = self.sock.getsockname()[1]
        self.target = ('127.0.0.1', port)
        self.drop = drop
        self.client = None
        self.sock.settimeout(0.1)
        self.running = True
        self.thread = threading.Thread(target=self._relay, daemon=True)
        self.thread.start()

    def _relay(self):
        while self.running:
            try:
                data, addr = self.sock.recvfrom(4096)
            except (TimeoutError, OSError):
                continue
            if addr == self.target:
                self.sock.sendto(data, self.client)
            elif self.drop > 0:
                self.client, self.drop = addr, self.drop - 1
            else:
                self.client = addr
                self.sock.sendto(data, self.target)

    def close(self):
        self.running = False
        self.thread.join()
        self.sock.close()


def test_udp_retries_carry_the_first_serial_and_recover_lost_datagrams(fake):
    proxy = _LossyProxy(fake.port, drop=2)
    try:
        with BcapClient(f'udp:127.0.0.1:{proxy.port}', timeout_s=0.1, retries=3) as client:
            assert client.read_variable(open_robot(client)[1], '@TYPE_NAME') == 'VS-087'
        proxy.drop = 10
        client = BcapClient(f'udp:127.0.0.1:{proxy.port}', timeout_s=0.05, retries=2)
        with pytest.raises(ReplyTimeoutError):
            client.open()
        client.close()
    finally:
        proxy.close()


def test_a_killed_controller_is_a_lost_link_and_nothing_more_is_sent(fake):
    client = BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=1.0).open()
    _, robot = open_robot(client)
    enter_slave(client, robot)
    pose = client.read_variable(robot, '@CURRENT_POSITION')
    fake.inject('kill')
    with pytest.raises(bp.LinkLostError):
        client.robot_execute(robot, 'slvMove', pose)
    assert not client.alive
    with pytest.raises(bp.LinkLostError, match='not connected'):
        client.robot_execute(robot, 'slvGetMode')
    assert client.close() == []


def test_wrong_arguments_get_error_replies_and_the_link_survives(fake):
    with BcapClient(f'tcp:127.0.0.1:{fake.port}', timeout_s=1.0) as client:
        controller, robot = open_robot(client)
        with pytest.raises(bp.InvalidArgError):
            client.call(bp.FuncId.ROBOT_GET_VARIABLE, [robot, 12, ''])
        with pytest.raises(bp.InvalidArgError):
            client.call(bp.FuncId.CONTROLLER_GET_ROBOT, [controller])
        with pytest.raises(bp.AccessDeniedError):  # Robot_Move needs the arm
            client.call(bp.FuncId.ROBOT_MOVE, [robot, 1, 'P(0,0,0)', ''])
        with pytest.raises(bp.NotImplementedBcapError):
            client.call(bp.FuncId.ROBOT_ACCELERATE, [robot, 1, 1.0, 1.0])
        with pytest.raises(bp.NotImplementedBcapError):
            client.robot_execute(robot, 'NoSuchCommand')
        assert client.read_variable(robot, '@TYPE_NAME') == 'VS-087'


def test_a_second_client_cannot_take_the_arm_or_stop_slave_mode(fake):
    with holder_and_other(fake.port) as (_, _, other, robot2):
        with pytest.raises(bp.AccessDeniedError):
            other.robot_execute(robot2, 'slvChangeMode', 0)
        with pytest.raises(bp.AccessDeniedError):
            other.robot_execute(robot2, 'slvMove', [350.0, 450, -1000, 180, 0, 0, 5])
        assert other.robot_execute(robot2, 'slvGetMode') == 0x201
    # The owner's disconnect releases the arm.
    wait_until(lambda: not (fake.slave_mode or fake.arm_taken), 2.0, period=0.01)
    assert fake.slave_mode == 0 and not fake.arm_taken
