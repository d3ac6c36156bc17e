"""Node `bag_recorder`: records chosen topics to an MCAP bag that `ros2 bag play` accepts.

As rosbag2 does, it waits for each topic's publishers and subscribes with the QoS they offer:
reliable only if every publisher is reliable (else best effort, which matches any publisher),
transient local only if every publisher is (so a latched topic's last message is received
and, written to the channel metadata, latched again on replay). A publisher that appears
later with a weaker QoS makes it subscribe again with that QoS (logged).

Messages are recorded raw (CDR bytes as received, no re-encoding), log time = receive time
on the node clock. The callbacks only queue them; a writer thread builds and writes the
chunks, so that the executor keeps taking messages while a large cloud is written (rclpy
takes one message per subscription per turn: with writing in the callback, a 10.75 MB cloud
held up the 125 Hz endpoint stream until its queue overflowed). Every `flush_period` the
chunk in progress is written, and after every chunk the file is a complete MCAP
(obb_fabric.bag): a recorder killed with SIGKILL loses at most the last `flush_period` of
messages and leaves a bag that any MCAP reader (rosbags, `ros2 bag`) opens, without the
summary section. SIGINT and SIGTERM finish the file with its summary.
"""

import queue
import threading
from dataclasses import dataclass

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from obb_fabric.bag import COMPRESSIONS, BagWriter, UnknownTypeError, message_class
from obb_fabric.parameters import Settings, param
from obb_fabric.ros_node import declare_dataclass, run

_FLUSH, _STOP = ('flush',), ('stop',)


def offered_qos(publishers_info) -> tuple:
    """Return (reliability, durability) that match every publisher, as rosbag2 chooses them."""
    profiles = [info.qos_profile for info in publishers_info]
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return (ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def qos_name_of(publishers_info) -> str:
    """Return the QoS name the bag records: 'latched', 'reliable' or 'sensor' (best effort)."""
    reliability, durability = offered_qos(publishers_info)
    if reliability != ReliabilityPolicy.RELIABLE:
        return 'sensor'
    return 'latched' if durability == DurabilityPolicy.TRANSIENT_LOCAL else 'reliable'


@dataclass(frozen=True)
class BagRecorderParams(Settings):
    """Every parameter of the bag_recorder node (obb_fabric.parameters)."""

    bag_path: str = param('recording.mcap', 'output MCAP file (overwritten)')
    topics: tuple = param(('camera/points', 'robot/endpoint'), 'topics to record',
                          any_length=True)
    queue_depth: int = param(1000, 'subscription history depth per topic: how far the recorder '
                             'may fall behind a burst (8 s at 125 Hz)', 'messages', 1)
    discovery_period: float = param(0.1, 'how often to look for publishers of the topics', 's',
                                    1e-3, 60.0)
    flush_period: float = param(1.0, 'write the chunk in progress at least this often; a '
                                'SIGKILL loses at most this much', 's', 1e-3, 3600.0)
    compression: str = param('lz4', "chunk compression: 'lz4' (fast), 'zstd' (smaller, about "
                             "ten times the CPU: full-size clouds outrun it) or 'none'",
                             choices=tuple(COMPRESSIONS))


class BagRecorderNode(Node):
    """Record `topics` to `bag_path` until shutdown."""

    def __init__(self):
        """Open the bag and start discovering the topics' publishers."""
        super().__init__('bag_recorder')
        self.params = declare_dataclass(self, BagRecorderParams)
        try:
            self._writer = BagWriter(self.params.bag_path, compression=self.params.compression)
        except (ValueError, OSError) as error:
            raise SystemExit(f'bag_recorder: {error}') from None
        self._topic_subscriptions = {}
        self._qos = {}
        self.recorded = 0
        self.per_topic: dict[str, int] = {}
        self._names = {self.resolve_topic_name(t): t for t in self.params.topics}
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._count_lock = threading.Lock()
        self._thread = threading.Thread(target=self._write_loop, name='bag_writer', daemon=True)
        self._thread.start()
        self.create_timer(self.params.discovery_period, self._discover)
        self.create_timer(self.params.flush_period, lambda: self._queue.put(_FLUSH))
        self._discover()

    def _discover(self):
        types = dict(self.get_topic_names_and_types())
        for topic in self._names:
            publishers = self.get_publishers_info_by_topic(topic)
            if topic not in types or not publishers:
                continue   # no publisher yet: its QoS decides ours
            qos = offered_qos(publishers)
            if self._qos.get(topic) == qos:
                continue
            # Either new, or a publisher with a weaker QoS joined: subscribe (again) with it.
            msg_type = types[topic][0]
            try:
                cls = message_class(msg_type)
            except UnknownTypeError as error:
                if topic not in self._qos:
                    self.get_logger().error(f'not recording {topic}: {error}')
                    self._qos[topic] = qos
                continue
            channel = self._call_writer(self._writer.add_topic, topic, msg_type,
                                        qos_name_of(publishers))
            if topic in self._topic_subscriptions:
                self.destroy_subscription(self._topic_subscriptions.pop(topic))
                self.get_logger().warning(f'{topic}: a publisher offers a weaker QoS; '
                                          're-subscribed to match every publisher')
            profile = QoSProfile(depth=self.params.queue_depth, history=HistoryPolicy.KEEP_LAST,
                                 reliability=qos[0], durability=qos[1])
            self._topic_subscriptions[topic] = self.create_subscription(
                cls, topic, lambda data, c=channel, t=topic: self._record(c, t, data), profile,
                raw=True, callback_group=MutuallyExclusiveCallbackGroup())
            self._qos[topic] = qos
            self.per_topic.setdefault(topic, 0)
            self.get_logger().info(f'recording {topic} ({msg_type}, {qos_name_of(publishers)}, '
                                   f'{len(publishers)} publisher(s))')

    def _record(self, channel: int, topic: str, data: bytes):
        self._queue.put((channel, data, self.get_clock().now().nanoseconds))
        with self._count_lock:
            self.recorded += 1
            self.per_topic[topic] += 1

    def _call_writer(self, function, *args):
        """Run `function(*args)` on the writer thread (it owns the writer); return its value."""
        done, box = threading.Event(), []
        self._queue.put((lambda: box.append(function(*args)), done))
        done.wait()
        if not box:
            raise RuntimeError(f'the bag writer failed in {function.__name__}')
        return box[0]

    def _write_loop(self):
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            try:
                if item is _FLUSH:
                    self._writer.flush()
                elif len(item) == 2:
                    item[0]()
                else:
                    self._writer.write_serialized(*item)
            except Exception as error:  # noqa: BLE001 (log, keep recording what can be)
                self.get_logger().error(f'bag write failed: {type(error).__name__}: {error}',
                                        throttle_duration_sec=5.0)
            finally:
                if len(item) == 2 and item is not _FLUSH:
                    item[1].set()

    def destroy_node(self):
        """Write what is queued, finish the bag file (summary and footer), destroy the node."""
        self._queue.put(_STOP)
        self._thread.join()
        self._writer.close()
        self.get_logger().info(f'wrote {self.recorded} messages to {self.params.bag_path}: '
                               + ', '.join(f'{t} {n}' for t, n in sorted(self.per_topic.items())))
        super().destroy_node()


def main(args=None):
    """Record until SIGINT or SIGTERM (a thread per topic takes its messages)."""
    return run(BagRecorderNode, args, multithreaded=True)
