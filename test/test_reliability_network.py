"""The graph listens only on this machine: a second host cannot see it unless configured.

Two network namespaces joined by a veth pair stand for the cell's computer (A) and another
host on its LAN (B). A runs a node with the project's default network surface; B, a plain
ROS 2 process with Fast DDS's UDP transport and A's address as a static peer, lists the
graph. With the default (config/fastdds_localhost.xml) B sees nothing; with the network
opened on purpose (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET) the same B sees A's node, so the
test can tell the two apart. Needs root (CI and these machines run as root); skipped otherwise.
"""

import os
import pathlib
import shutil
import subprocess
import sys
import textwrap
import uuid

import pytest

from obb_fabric.network import USER_SETTINGS, apply_network_defaults, localhost_profile

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOMAIN = '123'
#: Addresses inside the two namespaces this test creates (nothing leaves them).
CELL, OTHER = '10.77.0.1', '10.77.0.2'

CELL_NODE = textwrap.dedent("""
    import os, subprocess, sys, time
    import rclpy
    from obb_fabric.ros_node import ros_args_with_defaults
    rclpy.init(args=ros_args_with_defaults(['cell']))
    node = rclpy.create_node('cell_node')
    end = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.2)
    print(sorted(node.get_node_names()))
    sockets = subprocess.run(['ss', '-uanp'], capture_output=True, text=True).stdout
    print('bound', sorted({line.split()[3].rsplit(':', 1)[0] for line in sockets.splitlines()
                           if f'pid={os.getpid()},' in line}))
""")

OTHER_HOST = textwrap.dedent("""
    import sys, time
    import rclpy
    rclpy.init(args=[])
    node = rclpy.create_node('lan_host')
    end = time.monotonic() + float(sys.argv[1])
    seen = set()
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.2)
        seen |= set(node.get_node_names())
    print(sorted(seen))
""")


def _ip(*args):
    subprocess.run(['ip', *args], check=True, capture_output=True)


@pytest.fixture()
def two_hosts():
    if os.geteuid() != 0 or not shutil.which('ip'):
        pytest.skip('needs root and iproute2 for network namespaces')
    tag = uuid.uuid4().hex[:6]
    a, b = f'obb_a_{tag}', f'obb_b_{tag}'
    try:
        _ip('netns', 'add', a)
        _ip('netns', 'add', b)
    except subprocess.CalledProcessError as error:
        pytest.skip(f'cannot create network namespaces here: {error.stderr!r}')
    try:
        _ip('link', 'add', f'va{tag}', 'netns', a, 'type', 'veth', 'peer', 'name', f'vb{tag}',
            'netns', b)
        for ns, dev, addr in ((a, f'va{tag}', CELL), (b, f'vb{tag}', OTHER)):
            _ip('-n', ns, 'addr', 'add', f'{addr}/30', 'dev', dev)
            _ip('-n', ns, 'link', 'set', dev, 'up')
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)
        yield a, b
    finally:
        subprocess.run(['ip', 'netns', 'del', a], capture_output=True)
        subprocess.run(['ip', 'netns', 'del', b], capture_output=True)


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in USER_SETTINGS}
    env.update(ROS_DOMAIN_ID=DOMAIN, AMENT_PREFIX_PATH=sys.prefix,
               RMW_IMPLEMENTATION='rmw_fastrtps_cpp', **extra)
    return env


def _visible_from_other_host(two_hosts, cell_env):
    a, b = two_hosts
    cell = subprocess.Popen(['ip', 'netns', 'exec', a, sys.executable, '-c', CELL_NODE, '14'],
                            env=cell_env, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    # The other host: UDP only (it shares no memory with the cell), A as a static peer.
    other = subprocess.run(['ip', 'netns', 'exec', b, sys.executable, '-c', OTHER_HOST, '10'],
                           env=_env(FASTDDS_BUILTIN_TRANSPORTS='UDPv4', ROS_STATIC_PEERS=CELL),
                           capture_output=True, text=True, timeout=90, cwd=ROOT)
    cell_out, _ = cell.communicate(timeout=60)
    assert other.returncode == 0, other.stderr
    assert 'cell_node' in cell_out, 'the cell node did not run'
    bound = eval(cell_out.split('bound', 1)[1])   # noqa: S307 (our own printed list)
    return 'cell_node' in other.stdout, 'lan_host' in cell_out, bound


def test_by_default_another_host_cannot_see_the_graph(two_hosts):
    other_sees_cell, cell_sees_other, bound = _visible_from_other_host(two_hosts, _env())
    assert not other_sees_cell and not cell_sees_other
    # Unicast sockets on loopback only; the multicast group socket receives only what
    # arrives on the interfaces it joined on, loopback (B's multicast on the veth reached A's
    # kernel, and A did not discover B: cell_sees_other above).
    assert set(bound) <= {'127.0.0.1', '239.255.0.1'}, f'DDS sockets bound to {bound}'


def test_with_the_network_opened_another_host_sees_it(two_hosts):
    opened = _env(ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', FASTDDS_BUILTIN_TRANSPORTS='UDPv4')
    other_sees_cell, _, bound = _visible_from_other_host(two_hosts, opened)
    assert '0.0.0.0' in bound
    assert other_sees_cell, 'control: an opened graph must be visible, else the test proves nothing'


def test_the_default_binds_only_loopback():
    env = {}
    assert 'this machine only' in apply_network_defaults(env)
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(localhost_profile())
    assert '<address>127.0.0.1</address>' in localhost_profile().read_text()
    assert apply_network_defaults({'ROS_STATIC_PEERS': '10.0.0.5'}).startswith('as configured')
    env = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    apply_network_defaults(env)
    assert env == {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp',
                   'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
