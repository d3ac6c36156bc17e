"""Node `bag_player`: replays an MCAP bag onto its topics with the recorded QoS and timing.

Publishes each topic with the QoS recorded in the bag (a latched topic stays latched),
serialized bytes as recorded (no re-encoding), and /clock at the bag's time. Topics go
under the node's namespace (`/camera/points` of the bag -> `/cell1/camera/points`). A truncated or
corrupt bag is played up to its last readable message and the error is logged; a topic
whose type is not an allowed interface (`bag.INTERFACE_PACKAGES`) is not played, and logged.
"""

import threading
from dataclasses import dataclass

from rclpy.node import Node

from obb_fabric.bag import BagError, BagReader, UnknownTypeError, message_class
from obb_fabric.parameters import Settings, param
from obb_fabric.playback import PlaybackOptions, play
from obb_fabric.qos import PROFILES
from obb_fabric.ros_node import declare_dataclass, run


@dataclass(frozen=True)
class BagPlayerParams(Settings):
    """Every parameter of the bag_player node (obb_fabric.parameters)."""

    bag_path: str = param('', 'MCAP bag to replay (a file path)')
    rate: float = param(1.0, 'playback rate factor (1.0 = recorded timing)', '1', 1e-3, 1000.0)
    loop: bool = param(False, 'start again from the beginning when the bag ends')
    start_offset: float = param(0.0, 'skip the first seconds of the bag', 's', 0.0)
    delay: float = param(0.0, 'wait this long before playing, e.g. for subscribers to match',
                         's', 0.0)
    topics: tuple = param(('',), 'topics to replay; [""] = all', any_length=True)
    publish_clock: bool = param(True, 'publish rosgraph_msgs/Clock at the bag time on /clock')
    clock_rate: float = param(40.0, 'most /clock messages per second of bag time (rosbag2 plays '
                              '40 Hz): every node of a use_sim_time graph takes each one in a '
                              'Python callback', 'Hz', 0.1, 10000.0)


class BagPlayerNode(Node):
    """Replay `bag_path` in a background thread; /clock follows the bag's log times."""

    def __init__(self):
        """Read the parameters, open the bag and start playing."""
        super().__init__('bag_player')
        self.params = declare_dataclass(self, BagPlayerParams)
        self.finished = threading.Event()
        self.published = 0
        self._stop = threading.Event()
        self._topic_publishers = {}
        self._clock_publisher = None
        self._last_clock_ns = None
        try:
            self._reader = BagReader(self.params.bag_path)
            self._channels = self._reader.channels()
        except BagError as error:
            self.get_logger().error(f'cannot play: {error}')
            self.finished.set()
            return
        wanted = tuple(t for t in self.params.topics if t)
        if self.params.publish_clock:
            from rosgraph_msgs.msg import Clock
            self._clock_publisher = self.create_publisher(Clock, '/clock', 10)
        for topic, info in self._channels.items():
            if wanted and topic not in wanted:
                continue
            try:
                cls = message_class(info['type'])
            except UnknownTypeError as error:
                self.get_logger().error(f'not playing {topic}: {error}')
                continue
            # Relative to the node's namespace, so that `--namespace cell1` replays the bag
            # into /cell1/... (the bag's names are absolute).
            self._topic_publishers[topic] = self.create_publisher(cls, topic.lstrip('/'),
                                                                  PROFILES[info['qos']])
        try:
            self._options = PlaybackOptions(rate=self.params.rate,
                                            start_offset=self.params.start_offset,
                                            topics=tuple(sorted(self._topic_publishers)))
        except ValueError as error:
            self.get_logger().error(f'cannot play: {error}')
            self.finished.set()
            return
        if not self._topic_publishers:
            self.get_logger().error(f'cannot play {self.params.bag_path}: no topic to play')
            self.finished.set()
            return
        self.get_logger().info(f'playing {self.params.bag_path}: {sorted(self._topic_publishers)}')
        self._thread = threading.Thread(target=self._play, daemon=True)
        self._thread.start()

    def _publish(self, topic, _type_name, data, _log_time):
        self._topic_publishers[topic].publish(data)

    def _publish_clock(self, log_time_ns: int):
        last = self._last_clock_ns
        if last is not None and 0 <= log_time_ns - last < 1e9 / self.params.clock_rate:
            return
        self._last_clock_ns = log_time_ns
        from rosgraph_msgs.msg import Clock
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(log_time_ns), 1_000_000_000)
        self._clock_publisher.publish(msg)

    def _play(self):
        try:
            self._play_loop()
        except Exception as error:  # noqa: BLE001 (log it; the node keeps running)
            self.get_logger().error(f'playback failed: {type(error).__name__}: {error}')
        finally:
            self.finished.set()

    def _play_loop(self):
        if self._stop.wait(self.params.delay):
            return
        clock = self._publish_clock if self._clock_publisher is not None else None
        while not self._stop.is_set():
            count, error = play(self._reader, self._options, self._publish, clock,
                                sleep=self._stop.wait, should_stop=self._stop.is_set)
            self.published += count
            if error:
                self.get_logger().error(f'bag ended early after {count} messages: {error}')
            if error or not self.params.loop or count == 0:
                break
        self.get_logger().info(f'playback finished: {self.published} messages')

    def destroy_node(self):
        """Stop the playback thread, then destroy the node."""
        self._stop.set()
        if getattr(self, '_thread', None) is not None:
            self._thread.join(timeout=2.0)
        super().destroy_node()


def main(args=None):
    """Run the bag player until Ctrl-C."""
    return run(BagPlayerNode, args)
