"""Node `endpoint_adapter`: the endpoint state of a robot without the DENSO bridge.

Publishes `robot/endpoint` (obb_fabric_msgs/EndpointState, base_link, m and m/s), which the
perception, predictor and planner nodes take, from the standard interfaces of any robot cell:

- `source: pose_twist`: geometry_msgs/PoseStamped on `pose_topic` (the tool's pose; in
  base_link or any frame TF relates to it) and, optional, geometry_msgs/TwistStamped on
  `twist_topic` (linear velocity, in base_link axes); without a twist within
  `twist_tolerance` of a pose, the velocity is the difference of the last two poses;
- `source: tf`: the transform base_link -> tool0 on TF (as robot_state_publisher or a
  ros2_control broadcaster publishes it), sampled at `rate`; the velocity is the difference of
  consecutive samples.
Run it in place of denso_bridge (`obb-fabric bringup --live --robot standard`): the topic
keeps exactly one source.
"""

from dataclasses import dataclass

import numpy as np
from rclpy.node import Node

from obb_fabric.cell_geometry import BASE_FRAME, TOOL_FRAME
from obb_fabric.parameters import Settings, param
from obb_fabric.qos import RELIABLE_QOS
from obb_fabric.ros_node import declare_dataclass, run
from obb_fabric.tf_buffer import TransformError
from obb_fabric.tf_io import TfListener


@dataclass(frozen=True)
class EndpointAdapterParams(Settings):
    """Every parameter of the endpoint_adapter node (obb_fabric.parameters)."""

    source: str = param('pose_twist', "'pose_twist' (PoseStamped + TwistStamped topics) or 'tf' "
                        '(base_frame -> tool_frame)', choices=('pose_twist', 'tf'))
    pose_topic: str = param('robot/pose', 'tool pose input (geometry_msgs/PoseStamped)')
    twist_topic: str = param('robot/twist', 'tool velocity input (geometry_msgs/TwistStamped), '
                             'optional')
    twist_tolerance: float = param(0.05, 'largest gap between a pose and the twist used with it',
                                   's', 0.0, 10.0)
    endpoint_topic: str = param('robot/endpoint', 'EndpointState output topic')
    base_frame: str = param(BASE_FRAME, 'frame of the published endpoint state')
    tool_frame: str = param(TOOL_FRAME, "the endpoint's TF frame (source tf)")
    rate: float = param(125.0, 'TF sampling rate (source tf)', 'Hz', 0.1, 10000.0)
    warn_period: float = param(5.0, 'shortest interval between two warnings of the same kind',
                               's', 0.0)


def _seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


class EndpointAdapterNode(Node):
    """Standard robot state in, EndpointState out."""

    def __init__(self, **node_options):
        super().__init__('endpoint_adapter', **node_options)
        from obb_fabric_msgs.msg import EndpointState
        self._EndpointState = EndpointState
        self.params = declare_dataclass(self, EndpointAdapterParams)
        self.tf = TfListener(self)
        self.pub = self.create_publisher(EndpointState, self.params.endpoint_topic, RELIABLE_QOS)
        self.previous = None         # (t [s], position [m]) of the last published state
        self.twist = None            # (t [s], linear velocity [m/s]) of the last twist
        if self.params.source == 'pose_twist':
            from geometry_msgs.msg import PoseStamped, TwistStamped
            self.create_subscription(PoseStamped, self.params.pose_topic, self.on_pose,
                                     RELIABLE_QOS)
            self.create_subscription(TwistStamped, self.params.twist_topic, self.on_twist,
                                     RELIABLE_QOS)
        else:                        # 'tf'
            self.create_timer(1.0 / self.params.rate, self.on_timer)

    def warn(self, text: str) -> None:
        """Log a throttled warning."""
        self.get_logger().warning(text, throttle_duration_sec=self.params.warn_period)

    def on_twist(self, msg) -> None:
        """Keep the latest linear velocity [m/s]."""
        v = msg.twist.linear
        self.twist = (_seconds(msg.header.stamp), np.array([v.x, v.y, v.z]))

    def on_pose(self, msg) -> None:
        """Publish the endpoint state of one pose (moved into base_frame through TF)."""
        t = _seconds(msg.header.stamp)
        p = msg.pose.position
        position = np.array([p.x, p.y, p.z, 1.0])
        frame = msg.header.frame_id or self.params.base_frame
        try:
            position = (self.tf.lookup(self.params.base_frame, frame, t) @ position)[:3]
        except TransformError as error:
            self.warn(f'pose in frame {frame!r} dropped: {error}')
            return
        velocity = None
        if self.twist is not None and abs(self.twist[0] - t) <= self.params.twist_tolerance:
            velocity = self.twist[1]
        self.publish(t, position, velocity, msg.header.stamp)

    def on_timer(self) -> None:
        """Sample base_frame -> tool_frame from TF and publish it at the node clock's time."""
        try:
            pose = self.tf.lookup(self.params.base_frame, self.params.tool_frame)
        except TransformError as error:
            self.warn(f'no endpoint from TF: {error}')
            return
        now = self.get_clock().now()
        self.publish(now.nanoseconds * 1e-9, pose[:3, 3], None, now.to_msg())

    def publish(self, t: float, position, velocity, stamp) -> None:
        """Publish one state; velocity None: the difference to the previous state."""
        if velocity is None:
            if self.previous is not None and t > self.previous[0]:
                velocity = (position - self.previous[1]) / (t - self.previous[0])
            else:
                velocity = np.zeros(3)
        self.previous = (t, np.asarray(position, dtype=float))
        msg = self._EndpointState()
        msg.header.stamp, msg.header.frame_id = stamp, self.params.base_frame
        msg.position.x, msg.position.y, msg.position.z = map(float, position)
        msg.velocity.x, msg.velocity.y, msg.velocity.z = map(float, velocity)
        self.pub.publish(msg)


def main(args=None) -> int:
    """Run the endpoint_adapter node."""
    return run(EndpointAdapterNode, args)
