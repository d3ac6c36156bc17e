"""Helpers of the driver tests (no tests here): a client's controller and robot, slave mode."""

from contextlib import contextmanager

from obb_fabric_driver.bcap_client import BcapClient


def open_robot(client):
    """Controller_Connect and GetRobot on a `BcapClient`; -> (controller, robot) handles."""
    controller = client.controller_connect()
    return controller, client.controller_get_robot(controller)


def enter_slave(client, robot, mode=0x201):
    """Servo on, formats (replies: stamp [us] + P pose), TakeArm, slvChangeMode `mode`."""
    client.write_variable(robot, '@SERVO_ON', True)
    client.robot_execute(robot, 'slvSendFormat', 0)
    client.robot_execute(robot, 'slvRecvFormat', [0x11, 1])
    client.robot_execute(robot, 'TakeArm', [0, 1])
    client.robot_execute(robot, 'slvChangeMode', mode)


@contextmanager
def holder_and_other(port):
    """Yield (owner, robot, other, robot2): an arm holder and a client without the arm.

    The owner (TCP) is in slave mode 0x201; the other (UDP) has only opened the robot.
    """
    with BcapClient(f'tcp:127.0.0.1:{port}', timeout_s=1.0) as owner, \
            BcapClient(f'udp:127.0.0.1:{port}', timeout_s=1.0) as other:
        _, robot = open_robot(owner)
        enter_slave(owner, robot)
        _, robot2 = open_robot(other)
        yield owner, robot, other, robot2
