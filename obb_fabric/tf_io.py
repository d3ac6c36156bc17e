"""TF for the nodes: listen to `tf` / `tf_static` and broadcast on them (tf2_msgs/TFMessage).

Where tf2_ros is importable (a full ROS 2 install) the listener is tf2_ros's own Buffer and
TransformListener; with the PyPI wheels it is obb_fabric.tf_buffer fed by two subscriptions.
Topic names are relative, so a node in namespace `cell1` uses `/cell1/tf` (tf2_ros's
listener uses `/tf`: remap it, `-r /tf:=tf -r /tf_static:=tf_static`, in a namespace).
QoS as tf2_ros: `tf` reliable, volatile, depth 100; `tf_static` reliable, transient local
(the broadcaster keeps the full set of static transforms in its one latched message).
The plain listener reads `tf` on demand (obb_fabric.on_demand): a robot's 125 Hz tool0 costs
no executor cycle per message; `lookup` first takes what came (the last `TF_READER_DEPTH`).
"""

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from obb_fabric.on_demand import on_demand_subscription, take_pending
from obb_fabric.tf_buffer import (
    TransformBuffer,
    TransformError,
    matrix_quaternion,
    message_matrix,
)

TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
TF_STATIC_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL,
                           history=HistoryPolicy.KEEP_LAST)
#: Messages the on-demand `tf` reader keeps between two lookups (8 s of a 125 Hz robot).
TF_READER_DEPTH = 1000
TF_STATIC_PUBLISH_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                   durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                   history=HistoryPolicy.KEEP_LAST)


def _tf2_ros():
    """Return the tf2_ros module, or None where it is not installed (the PyPI wheels)."""
    try:
        import tf2_ros
    except ImportError:
        return None
    return tf2_ros


class TfListener:
    """Transforms received on `tf` and `tf_static`; `lookup` returns 4x4 matrices [m]."""

    def __init__(self, node, horizon: float = 10.0, tolerance: float = 0.1):
        self.tolerance = tolerance
        tf2_ros = _tf2_ros()
        if tf2_ros is not None:
            from rclpy.duration import Duration
            self._tf2 = tf2_ros.Buffer(cache_time=Duration(seconds=horizon), node=node)
            self._listener = tf2_ros.TransformListener(self._tf2, node)
            self.buffer = None
            return
        from tf2_msgs.msg import TFMessage
        self._tf2 = None
        self.buffer = TransformBuffer(horizon, tolerance)
        reader = QoSProfile(depth=TF_READER_DEPTH, reliability=TF_QOS.reliability,
                            durability=TF_QOS.durability, history=TF_QOS.history)
        self._tf_sub = on_demand_subscription(
            node, TFMessage, 'tf', lambda m: self.buffer.add_message(m, False), reader)
        node.create_subscription(TFMessage, 'tf_static',
                                 lambda m: self.buffer.add_message(m, True), TF_STATIC_QOS)

    def lookup(self, target: str, source: str, stamp: float | None = None) -> np.ndarray:
        """T_target_source at `stamp` [s of the node clock] (None: the newest).

        Raises TransformError when TF cannot relate the two frames at that time.
        """
        if self._tf2 is None:
            take_pending(self._tf_sub)
            return self.buffer.lookup(target, source, stamp)
        from rclpy.time import Time
        when = Time() if stamp is None else Time(nanoseconds=int(round(stamp * 1e9)))
        try:
            msg = self._tf2.lookup_transform(target, source, when)
        except Exception as error:   # tf2's Lookup/Connectivity/ExtrapolationException
            raise TransformError(str(error)) from None
        return message_matrix(msg.transform)

    def can_transform(self, target: str, source: str, stamp: float | None = None) -> bool:
        """Whether `lookup` would succeed."""
        try:
            self.lookup(target, source, stamp)
        except TransformError:
            return False
        return True


def transform_stamped(parent: str, child: str, matrix, stamp):
    """geometry_msgs/TransformStamped T_parent_child from a 4x4 matrix [m]; `stamp` a Time."""
    from geometry_msgs.msg import TransformStamped
    matrix = np.asarray(matrix, dtype=float)
    msg = TransformStamped()
    msg.header.frame_id, msg.header.stamp, msg.child_frame_id = parent, stamp, child
    t, q = msg.transform.translation, msg.transform.rotation
    t.x, t.y, t.z = (float(v) for v in matrix[:3, 3])
    q.x, q.y, q.z, q.w = (float(v) for v in matrix_quaternion(matrix[:3, :3]))
    return msg


class TfBroadcaster:
    """Publish static transforms (latched, the whole set each time) and timed ones."""

    def __init__(self, node):
        from tf2_msgs.msg import TFMessage
        self._TFMessage = TFMessage
        self._static = {}
        self._static_pub = node.create_publisher(TFMessage, 'tf_static', TF_STATIC_PUBLISH_QOS)
        self._pub = node.create_publisher(TFMessage, 'tf', TF_QOS)

    def send_static(self, parent: str, child: str, matrix, stamp) -> None:
        """Add or replace the static T_parent_child and republish the set."""
        self._static[child] = transform_stamped(parent, child, matrix, stamp)
        self._static_pub.publish(self._TFMessage(transforms=list(self._static.values())))

    def send(self, parent: str, child: str, matrix, stamp) -> None:
        """Publish T_parent_child at `stamp` on `tf`."""
        self._pub.publish(self._TFMessage(transforms=[transform_stamped(parent, child, matrix,
                                                                        stamp)]))
