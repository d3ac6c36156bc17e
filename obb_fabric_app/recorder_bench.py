"""`obb-fabric bench recorder`: what bag_recorder loses, counted by processes independent of it.

Three OS processes over DDS besides the recorder: a publisher (organized clouds at camera rate
on camera/points, best effort; endpoint states at 125 Hz on robot/endpoint, reliable; one
latched obstacles message), an independent counter that subscribes like the recorder, and the
bag_recorder console script, started before or after the publisher and stopped with SIGTERM.
Each message carries its sequence number in header.stamp.sec. The publisher notes, for every
message, how many subscriptions were matched when it was sent: a message sent once both
counter and recorder were matched, and not before the recorder's first message, is one the
recorder could have received. Lost = those messages missing from the bag. The counter gives
the same figure for a plain subscriber: what DDS itself delivered on this machine.
"""

import json
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from obb_fabric.errors import CliError
from obb_fabric.network import apply_network_defaults
from obb_fabric.processes import stop_processes

CLOUD_TOPIC = '/camera/points'
ENDPOINT_TOPIC = '/robot/endpoint'
LATCHED_TOPIC = '/obstacles'


def _publish(args) -> None:
    """Publish clouds, endpoint states and one latched message for `seconds` (a process)."""
    import rclpy
    from builtin_interfaces.msg import Time
    from obb_fabric_msgs.msg import EndpointState, ObstacleArray
    from sensor_msgs.msg import PointCloud2

    from obb_fabric.pointcloud import make_cloud
    from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS
    seconds, width, height, cloud_rate, endpoint_rate, out = args
    rclpy.init(args=[])
    node = rclpy.create_node('bench_publisher')
    clouds = node.create_publisher(PointCloud2, CLOUD_TOPIC, SENSOR_QOS)
    endpoints = node.create_publisher(EndpointState, ENDPOINT_TOPIC, RELIABLE_QOS)
    latched = node.create_publisher(ObstacleArray, LATCHED_TOPIC, LATCHED_QOS)
    latched.publish(ObstacleArray())
    rng = np.random.default_rng(0)
    cloud = make_cloud(rng.uniform(0.5, 1.5, (int(height), int(width), 3)).astype(np.float32),
                       'camera', Time())
    matched = {CLOUD_TOPIC: [], ENDPOINT_TOPIC: []}
    start = time.monotonic()
    n_endpoint = n_cloud = 0
    period = 1.0 / float(endpoint_rate)
    per_cloud = max(1, round(float(endpoint_rate) / float(cloud_rate)))
    while time.monotonic() - start < float(seconds):
        msg = EndpointState()
        msg.header.stamp = Time(sec=n_endpoint)
        matched[ENDPOINT_TOPIC].append(endpoints.get_subscription_count())
        endpoints.publish(msg)
        if n_endpoint % per_cloud == 0:
            cloud.header.stamp = Time(sec=n_cloud)
            matched[CLOUD_TOPIC].append(clouds.get_subscription_count())
            clouds.publish(cloud)
            n_cloud += 1
        n_endpoint += 1
        delay = start + n_endpoint * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    elapsed = time.monotonic() - start
    pathlib.Path(out).write_text(json.dumps({'matched': matched, 'seconds': elapsed,
                                             'cloud_bytes': len(cloud.data)}))
    time.sleep(1.0)   # let the last messages reach the subscribers before going away
    node.destroy_node()
    rclpy.shutdown()


def _count(args) -> None:
    """Count the sequence numbers received, written on SIGTERM (a process)."""
    import rclpy
    from obb_fabric_msgs.msg import EndpointState, ObstacleArray
    from rclpy._rclpy_pybind11 import RCLError
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import PointCloud2

    from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS
    out, = args
    rclpy.init(args=[])
    node = rclpy.create_node('bench_counter')
    got = {CLOUD_TOPIC: [], ENDPOINT_TOPIC: [], LATCHED_TOPIC: []}
    for topic, cls, qos in ((CLOUD_TOPIC, PointCloud2, SENSOR_QOS),
                            (ENDPOINT_TOPIC, EndpointState, RELIABLE_QOS),
                            (LATCHED_TOPIC, ObstacleArray, LATCHED_QOS)):
        deep = QoSProfile(depth=200, reliability=qos.reliability, durability=qos.durability)
        node.create_subscription(cls, topic,
                                 lambda m, t=topic: got[t].append(m.header.stamp.sec), deep)
    print('ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # SIGTERM's context shutdown can land inside spin_once, after its own check: then the
        # wait set fails on an invalid context. The count is still complete, so write it.
        if rclpy.ok():
            raise
    pathlib.Path(out).write_text(json.dumps(got))
    node.destroy_node()
    rclpy.try_shutdown()


def _bag_sequences(path) -> dict:
    from obb_fabric.bag import BagReader
    reader = BagReader(path)
    got = {CLOUD_TOPIC: [], ENDPOINT_TOPIC: [], LATCHED_TOPIC: []}
    for topic, msg, _ in reader.messages():
        got[topic].append(msg.header.stamp.sec)
    return {'sequences': got, 'qos': {t: i['qos'] for t, i in reader.channels().items()},
            'complete': reader.damage is None}


def _loss(matched: list, received: list, subscribers: int) -> dict:
    """Messages a subscriber could have received, and how many of them are missing.

    Receivable: sent while at least `subscribers` subscriptions were matched and not before
    the subscriber's first message (a subscription that matched later cannot get what was
    sent before it: discovery, not loss).
    """
    got = set(received)
    first = min(got, default=len(matched))
    expected = {seq for seq, count in enumerate(matched) if count >= subscribers and seq >= first}
    return {'sent': len(matched), 'receivable': len(expected),
            'received': len(got & expected), 'lost': len(expected - got),
            'duplicates': len(received) - len(set(received))}


#: network: the project's default surface (obb_fabric.network) or Fast DDS's own default
#: (UDPv4 and shared memory), the baseline.
NETWORKS = ('project', 'fastdds-default')


def run(seconds: float = 60.0, order: str = 'before', width: int = 280, height: int = 200,
        cloud_rate: float = 12.5, endpoint_rate: float = 125.0, network: str = 'project',
        workdir=None) -> dict:
    """Run one measurement; return its figures (see the module docstring)."""
    if order not in ('before', 'after'):
        raise ValueError(f"order must be 'before' or 'after', got {order!r}")
    if network not in NETWORKS:
        raise ValueError(f'network must be one of {NETWORKS}, got {network!r}')
    env = dict(os.environ)
    if network == 'project':
        surface = apply_network_defaults(env)
    else:
        env['FASTDDS_BUILTIN_TRANSPORTS'] = 'DEFAULT'
        surface = 'Fast DDS default (UDPv4 and shared memory)'
    work = pathlib.Path(workdir or tempfile.mkdtemp(prefix='recorder_bench_'))
    work.mkdir(parents=True, exist_ok=True)
    bag, sent, counted = work / 'bench.mcap', work / 'sent.json', work / 'counted.json'
    bindir = pathlib.Path(sys.executable).parent
    python = [sys.executable, '-m', 'obb_fabric_app.recorder_bench']
    topics = f"['{CLOUD_TOPIC}', '{ENDPOINT_TOPIC}', '{LATCHED_TOPIC}']"
    recorder_cmd = [str(bindir / 'bag_recorder'), '--ros-args', '-p', f'bag_path:={bag}',
                    '-p', f'topics:={topics}']
    counter = subprocess.Popen([*python, 'count', str(counted)], stdout=subprocess.PIPE,
                               text=True, env=env)
    assert counter.stdout.readline().strip() == 'ready'
    publisher_cmd = [*python, 'publish', str(seconds), str(width), str(height), str(cloud_rate),
                     str(endpoint_rate), str(sent)]
    recorder = None
    try:
        if order == 'before':
            recorder = subprocess.Popen(recorder_cmd, stderr=subprocess.DEVNULL, env=env)
            time.sleep(3.0)
            publisher = subprocess.Popen(publisher_cmd, env=env)
        else:
            publisher = subprocess.Popen(publisher_cmd, env=env)
            time.sleep(3.0)
            recorder = subprocess.Popen(recorder_cmd, stderr=subprocess.DEVNULL, env=env)
        publisher.wait(timeout=seconds + 60)
        time.sleep(0.5)
    finally:
        stop_processes([recorder, counter], signal.SIGTERM, timeout=30)
    published = json.loads(sent.read_text())
    counts = json.loads(counted.read_text())
    recorded = _bag_sequences(bag)
    report = {'order': order, 'network': surface, 'seconds': published['seconds'],
              'cloud_size': [width, height],
              'cloud_bytes': published['cloud_bytes'], 'bag_bytes': bag.stat().st_size,
              'bag_complete': recorded['complete'], 'qos': recorded['qos'],
              'latched_recorded': len(recorded['sequences'][LATCHED_TOPIC]),
              'load_average': os.getloadavg()[0], 'cpus': os.cpu_count()}
    for topic in (CLOUD_TOPIC, ENDPOINT_TOPIC):
        report[topic] = {'recorder': _loss(published['matched'][topic],
                                           recorded['sequences'][topic], 2),
                         'counter': _loss(published['matched'][topic], counts[topic], 1)}
    return report


def format_report(report: dict) -> str:
    """Return the report as a few lines of text."""
    lines = [f"recorder bench: recorder started {report['order']} the publisher, "
             f"{report['seconds']:.1f} s, network {report['network']},\n  clouds "
             f"{report['cloud_size'][0]} x "
             f"{report['cloud_size'][1]} ({report['cloud_bytes'] / 1e6:.2f} MB), load average "
             f"{report['load_average']:.1f} on {report['cpus']} CPUs"]
    for topic in (CLOUD_TOPIC, ENDPOINT_TOPIC):
        for who in ('recorder', 'counter'):
            r = report[topic][who]
            lines.append(f'  {topic:16s} {who:8s} sent {r["sent"]:6d}  receivable '
                         f'{r["receivable"]:6d}  received {r["received"]:6d}  lost '
                         f'{r["lost"]:5d}  duplicates {r["duplicates"]}')
    lines.append(f"  bag {report['bag_bytes'] / 1e6:.1f} MB, complete {report['bag_complete']}, "
                 f"QoS {report['qos']}, latched messages recorded {report['latched_recorded']}")
    return '\n'.join(lines)


def register(subparsers, bench) -> None:
    """Add `obb-fabric bench recorder` (the CLI's verb-module interface)."""
    recorder = bench.add_parser('recorder', help='messages bag_recorder loses, counted by '
                                'independent processes, against a plain subscriber')
    recorder.add_argument('--seconds', type=float, default=60.0, help='publishing time (60)')
    recorder.add_argument('--order', choices=('before', 'after', 'both'), default='both',
                          help='recorder started before or after the publisher (both)')
    recorder.add_argument('--size', default='280x200', metavar='WxH',
                          help="cloud size (280x200, the twin camera's; 1120x800 full)")
    recorder.add_argument('--network', choices=(*NETWORKS, 'both'), default='project',
                          help="the project's DDS surface, Fast DDS's default, or both")
    recorder.add_argument('--json', action='store_true', help='print JSON')
    recorder.set_defaults(func=_bench)


def _bench(args) -> int:
    try:
        width, height = (int(v) for v in args.size.lower().split('x'))
    except ValueError:
        raise CliError(f'--size {args.size!r} is not WxH, e.g. 280x200') from None
    orders = ('before', 'after') if args.order == 'both' else (args.order,)
    networks = NETWORKS if args.network == 'both' else (args.network,)
    lost = 0
    for network in networks:
        for order in orders:
            report = run(args.seconds, order, width, height, network=network)
            print(json.dumps(report) if args.json else format_report(report), flush=True)
            if network == 'project':
                lost += sum(report[t]['recorder']['lost'] for t in (CLOUD_TOPIC, ENDPOINT_TOPIC))
    return 1 if lost else 0


if __name__ == '__main__':
    verb, *rest = sys.argv[1:]
    {'publish': _publish, 'count': _count}[verb](rest)
