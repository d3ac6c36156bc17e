"""Node `bag_recorder`: records chosen topics to an MCAP bag that `ros2 bag play` accepts.

Each topic is recorded raw (CDR bytes as received, no re-encoding) with the QoS its
publishers offer, written to the channel metadata; topics that appear later are picked up
by periodic discovery. The subscription history is deep enough that nothing is lost at
camera rates, and the file is finished cleanly on shutdown.
"""

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from obb_fabric.bag import BagWriter, message_class
from obb_fabric.qos import PROFILES
from obb_fabric.ros_node import declare_parameters, run


def qos_name_of(publishers_info) -> str:
    """Return the QoS name to record with: latched/reliable only if every publisher offers it."""
    if not publishers_info:
        return 'reliable'
    profiles = [info.qos_profile for info in publishers_info]
    if all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles):
        return 'latched'
    if all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles):
        return 'reliable'
    return 'sensor'


class BagRecorderNode(Node):
    """Record `topics` to `bag_path` until shutdown."""

    def __init__(self):
        """Open the bag and start discovering the topics."""
        super().__init__('bag_recorder')
        self.params = declare_parameters(self, {
            'bag_path': ('recording.mcap', 'output MCAP file (overwritten)'),
            'topics': (['/camera/points', '/robot/endpoint'], 'topics to record'),
            'queue_depth': (100, 'subscription history depth per topic [messages]'),
            'discovery_period': (0.5, 'how often to look for the topics [s]'),
        })
        self._writer = BagWriter(self.params.bag_path)
        self._recorded_topics = {}
        self.recorded = 0
        self._timer = self.create_timer(self.params.discovery_period, self._discover)
        self._discover()

    def _discover(self):
        types = dict(self.get_topic_names_and_types())
        for topic in self.params.topics:
            if topic in self._recorded_topics or topic not in types:
                continue
            msg_type = types[topic][0]
            qos = qos_name_of(self.get_publishers_info_by_topic(topic))
            channel = self._writer.add_topic(topic, msg_type, qos)
            profile = PROFILES[qos]
            profile = type(profile)(depth=self.params.queue_depth, history=profile.history,
                                    reliability=profile.reliability,
                                    durability=profile.durability)
            self._recorded_topics[topic] = self.create_subscription(
                message_class(msg_type), topic,
                lambda data, c=channel: self._record(c, data), profile, raw=True)
            self.get_logger().info(f'recording {topic} ({msg_type}, {qos})')

    def _record(self, channel: int, data: bytes):
        self._writer.write_serialized(channel, data, self.get_clock().now().nanoseconds)
        self.recorded += 1

    def destroy_node(self):
        """Finish the bag file, then destroy the node."""
        self._writer.close()
        self.get_logger().info(f'wrote {self.recorded} messages to {self.params.bag_path}')
        super().destroy_node()


def main(args=None):
    """Record until Ctrl-C."""
    return run(BagRecorderNode, args)
