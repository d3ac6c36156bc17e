"""Bag playback timing, without rclpy: which message to publish when.

A recorded stream is replayed so that message k goes out at
`wall_start + (log_time_k - log_time_first - start_offset) / rate`; messages before the start
offset are skipped, except latched topics, whose last value before the offset is sent first
(as a late-joining transient-local subscriber would have received it).
"""

import time
from dataclasses import dataclass

from obb_fabric.bag import BagReader


@dataclass(frozen=True)
class PlaybackOptions:
    """How to replay a bag: rate factor, start offset [s], topic filter (empty: all)."""

    rate: float = 1.0
    start_offset: float = 0.0
    topics: tuple = ()

    def __post_init__(self):
        """Reject a rate or offset that cannot be played."""
        if not self.rate > 0.0:
            raise ValueError(f'rate must be > 0, got {self.rate}')
        if self.start_offset < 0.0:
            raise ValueError(f'start_offset must be >= 0 s, got {self.start_offset}')


def play(reader: BagReader, options: PlaybackOptions, publish, clock=None,
         sleep=time.sleep, now=time.monotonic, should_stop=lambda: False) -> tuple[int, str]:
    """Replay `reader` once through `publish(topic, type_name, cdr, log_time_ns)`.

    `clock(log_time_ns)` is called before each message (for /clock). Returns
    (messages published, error text or ''): a truncated or corrupt bag stops at the last
    readable message and reports why.
    """
    channels = reader.channels()
    latched = {t for t, info in channels.items() if info['qos'] == 'latched'}
    topics = set(options.topics) or set(channels)
    offset_ns = int(options.start_offset * 1e9)
    first = None
    pending_latched = {}
    wall_start = None
    count = 0
    reader.damage = None
    for topic, name, data, log_time in reader.raw_messages(sorted(topics)):
        if should_stop():
            break
        first = log_time if first is None else first
        bag_time = log_time - first - offset_ns
        if bag_time < 0:
            if topic in latched:
                pending_latched[topic] = (name, data, log_time)
            continue
        if wall_start is None:
            wall_start = now()
            for late_topic, (late_name, late_data, late_time) in pending_latched.items():
                publish(late_topic, late_name, late_data, late_time)
                count += 1
        delay = wall_start + bag_time / 1e9 / options.rate - now()
        if delay > 0:
            sleep(delay)
        if clock is not None:
            clock(log_time)
        publish(topic, name, data, log_time)
        count += 1
    return count, reader.damage or ''
