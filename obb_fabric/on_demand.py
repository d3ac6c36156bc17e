"""Subscriptions the executor never wakes for: the node takes their messages when it needs them.

A 125 Hz stream (robot/endpoint, tf) read by a node that only needs it when a 13 Hz cloud or
box comes, or when a goal is planned, costs a full rclpy executor cycle per message (the
wait set is rebuilt in Python, under the GIL): 0.6 s of CPU per 10 s for one subscriber in a
single-threaded executor, twice that in a multithreaded one, on this machine. An on-demand
subscription is a normal DDS reader (discovery, QoS, `ros2 topic info` as usual) in a
callback group that no executor runs, so the messages stay in the reader's history (its QoS
depth, keep last) until `take_pending` hands them, in order, to the subscription's callback,
in the caller's thread. The callback stays the one registered with rclpy
(`node.subscriptions`), so tests that feed callbacks directly still reach it.
"""

from rclpy.callback_groups import CallbackGroup


class OnDemandGroup(CallbackGroup):
    """A callback group whose entities no executor runs: read them with `take_pending`."""

    def can_execute(self, entity) -> bool:
        """Never: keeps the entity out of every executor's wait set."""
        return False

    def beginning_execution(self, entity) -> bool:
        """Never begin (no executor calls this for an entity it cannot execute)."""
        return False

    def ending_execution(self, entity) -> None:
        """Nothing to release."""


def on_demand_subscription(node, msg_type, topic: str, callback, qos):
    """Create a subscription of `node` that only `take_pending` reads.

    The QoS depth must hold the messages that may come between two reads.
    """
    return node.create_subscription(msg_type, topic, callback, qos,
                                    callback_group=OnDemandGroup())


def take_pending(subscription) -> int:
    """Run the subscription's callback on every message it holds, oldest first; return how many.

    Call it from one thread at a time per subscription (the node's own callbacks).
    """
    count = 0
    while True:
        with subscription.handle:
            taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
        if taken is None:
            return count
        subscription.callback(taken[0])
        count += 1
