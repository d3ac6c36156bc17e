"""Node fabric_perception: /camera/points + /robot/endpoint -> /fabric/obb, /fabric/points.

Thin wiring around `fabric_obb.fabric_obb`: each cloud is matched by its capture stamp to the
endpoint position (interpolated from a short buffer; a cloud that arrives before the endpoint
state of its own time waits for it, at most `endpoint_wait`, in order), the OBB keeps the
capture stamp,
and a frame that cannot give an OBB gives a throttled warning instead. Obstacles latched on
/obstacles are cut out of the fabric's region. The 125 Hz endpoint states are read on demand
(obb_fabric.on_demand) when a cloud comes, and every `ENDPOINT_POLL` while one waits, rather
than an executor cycle for each.
"""


import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile

from obb_fabric.guard import BadMessage, InputLog, check_box, finite_vector, guarded, stamp_of
from obb_fabric.obb import obb_to_msg
from obb_fabric.on_demand import on_demand_subscription, take_pending
from obb_fabric.parameters import from_values
from obb_fabric.pointcloud import make_cloud
from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS
from obb_fabric.ros_node import declare_dataclass, run
from obb_fabric.tf_io import TfListener
from obb_fabric_perception.cloud_input import (
    BASE_FRAME,
    CloudInputError,
    cloud_points,
    stamp_seconds,
)
from obb_fabric_perception.endpoint_buffer import EndpointBuffer, WaitingClouds
from obb_fabric_perception.fabric_obb import FabricObbParams, fabric_obb
from obb_fabric_perception.parameter_specs import FabricPerceptionParams

#: Endpoint states the subscription queues while a frame is processed (2 s at 125 Hz).
ENDPOINT_QUEUE = 250
#: How often the endpoint states are read while a cloud waits for the one of its time [s]
#: (a quarter of the 125 Hz period: the wait ends at most this much after the state came).
ENDPOINT_POLL = 0.002

class FabricPerceptionNode(Node):
    """Fabric OBB per camera frame (paper III-A)."""

    def __init__(self):
        super().__init__('fabric_perception')
        self.cfg = declare_dataclass(self, FabricPerceptionParams)
        self.params = from_values(FabricObbParams, vars(self.cfg))
        self.camera_pose = self.cfg.fallback_pose()
        self.endpoints = EndpointBuffer(self.cfg.endpoint_horizon, self.cfg.endpoint_tolerance)
        self.obstacles = None
        self.input_log = InputLog(self.get_logger(), self.cfg.warn_period)
        self.last_cloud_stamp = None
        self.tf = TfListener(self)
        # Clouds waiting for the endpoint state of their capture time (node clock).
        self.waiting = WaitingClouds(self.cfg.endpoint_wait, self.cfg.max_waiting_clouds)
        from obb_fabric_msgs.msg import EndpointState, FabricObb, ObstacleArray
        from sensor_msgs.msg import PointCloud2
        self.obb_pub = self.create_publisher(FabricObb, 'fabric/obb', RELIABLE_QOS)
        self.points_pub = self.create_publisher(PointCloud2, 'fabric/points', SENSOR_QOS)
        # Reliable like every state stream, but deep: at 125 Hz, a frame's processing on a
        # loaded machine outlasts depth 10, and a lost state widens the interpolation gap.
        endpoint_qos = QoSProfile(depth=ENDPOINT_QUEUE, reliability=RELIABLE_QOS.reliability,
                                  durability=RELIABLE_QOS.durability)
        self.endpoint_sub = on_demand_subscription(
            self, EndpointState, 'robot/endpoint',
            guarded(self, 'robot/endpoint', self.on_endpoint), endpoint_qos)
        # Runs only while a cloud waits; steady time, as /clock advances in 25 ms steps.
        self.poll_timer = self.create_timer(
            ENDPOINT_POLL, guarded(self, 'endpoint poll', self.on_poll_timer),
            clock=Clock(clock_type=ClockType.STEADY_TIME), autostart=False)
        self.create_subscription(PointCloud2, 'camera/points',
                                 guarded(self, 'camera/points', self.on_cloud), SENSOR_QOS,
                                 event_callbacks=cloud_loss_events(self))
        if self.cfg.use_obstacles:
            self.create_subscription(ObstacleArray, 'obstacles',
                                     guarded(self, 'obstacles', self.on_obstacles), LATCHED_QOS)
        if self.cfg.endpoint_wait > 0.0:
            self.create_timer(0.5 * self.cfg.endpoint_wait,
                              guarded(self, 'endpoint_wait timer', self.on_wait_timer))

    def warn(self, text: str) -> None:
        """Log a warning, at most once per warn_period for the same call site."""
        self.get_logger().warning(text, throttle_duration_sec=self.cfg.warn_period)

    def _now(self) -> float:
        """Return the node clock [s] (simulation time with use_sim_time)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def on_endpoint(self, msg) -> None:
        """Buffer one endpoint state; run the waiting clouds whose time it reaches."""
        position = finite_vector(msg.position, 'position')
        velocity = finite_vector(msg.velocity, 'velocity')
        stamp = stamp_of(msg.header)
        self.endpoints.add(stamp, position, velocity)
        for cloud in self.waiting.reached(stamp):
            self.process(cloud)

    def on_poll_timer(self) -> None:
        """Read the endpoint states that came, running the clouds they reach; stop if none waits."""
        take_pending(self.endpoint_sub)
        if not len(self.waiting):
            self.poll_timer.cancel()

    def on_wait_timer(self) -> None:
        """Run the waiting clouds whose endpoint state has not come within endpoint_wait."""
        take_pending(self.endpoint_sub)
        for cloud in self.waiting.expired(self._now()):
            self.process(cloud)

    def on_obstacles(self, msg) -> None:
        """Keep the latest obstacle boxes [m, base_link]; a malformed array keeps the last."""
        boxes = []
        for i, o in enumerate(msg.obstacles):
            lower = finite_vector(o.min_corner, f'obstacles[{i}].min_corner')
            upper = finite_vector(o.max_corner, f'obstacles[{i}].max_corner')
            check_box(lower, upper, f'obstacles[{i}]')
            boxes.append((lower, upper))
        self.obstacles = boxes

    def on_cloud(self, msg) -> None:
        """Process a cloud now, or hold it until the endpoint state of its time arrives."""
        stamp = stamp_of(msg.header)
        size = len(msg.data)
        if size > self.cfg.max_cloud_bytes:
            raise BadMessage(f'cloud of {size / 2**20:.1f} MiB ({msg.width} x {msg.height}) is '
                             f'larger than max_cloud_bytes {self.cfg.max_cloud_bytes / 2**20:.1f}'
                             ' MiB; dropped')
        if self.last_cloud_stamp is not None and stamp < self.last_cloud_stamp:
            self.input_log.report('camera/points stamps', (
                f'camera/points: capture stamp {stamp:.3f} s is {self.last_cloud_stamp - stamp:.3f}'
                " s before the previous cloud's (a looped replay or a clock jump?); boxes will "
                'go back in time'))
        self.last_cloud_stamp = stamp
        take_pending(self.endpoint_sub)
        if self.waiting.must_wait(stamp, self.endpoints.newest()):
            for cloud in self.waiting.add(msg, stamp, self._now()):
                self.process(cloud)
            if self.poll_timer.is_canceled():
                self.poll_timer.reset()
            return
        self.process(msg)

    def process(self, msg) -> None:
        """Compute and publish the fabric OBB of one cloud, or warn why not."""
        if not len(self.endpoints):
            self.warn('no endpoint state received yet on /robot/endpoint; cloud dropped')
            return
        stamp = stamp_seconds(msg.header.stamp)
        endpoint = self.endpoints.at(stamp)
        if endpoint is None:
            self.warn(f'no endpoint state within {self.cfg.endpoint_tolerance} s of the cloud '
                      f'capture time {stamp:.3f} s; cloud dropped')
            return
        if self.obstacles is None and self.cfg.use_obstacles and self.cfg.wait_for_obstacles:
            self.warn('waiting for /obstacles (wait_for_obstacles); cloud dropped')
            return
        try:
            points, pose = cloud_points(msg, self.cfg.camera_frame, self.camera_pose, self.tf)
        except CloudInputError as error:
            self.warn(str(error))
            return
        result = fabric_obb(points, pose, endpoint, self.params, self.obstacles or ())
        if result.state is None:
            self.warn(f'no fabric OBB: {result.reason}')
            return
        self.obb_pub.publish(obb_to_msg(result.state, msg.header.stamp, BASE_FRAME,
                                        result.point_count, result.partial))
        # Built and serialized only for a subscriber (rviz, a recorder): not on every frame.
        if self.cfg.publish_points and self.points_pub.get_subscription_count():
            self.points_pub.publish(make_cloud(result.points.astype(np.float32), BASE_FRAME,
                                               msg.header.stamp))


def cloud_loss_events(node):
    """Return event callbacks that log clouds DDS lost before they reached `node`.

    A cloud too large for the transport, or one overwritten while the node was busy, never
    reaches the callback; Fast DDS reports the gap it leaves, and it is logged here.
    """
    from rclpy.event_handler import SubscriptionEventCallbacks

    def on_lost(info):
        node.input_log.report('camera/points lost', (
            f'camera/points: {info.total_count_change} cloud(s) lost in transport '
            f'({info.total_count} so far): a cloud larger than the transport delivers, or '
            'clouds faster than this node takes them'))
    return SubscriptionEventCallbacks(message_lost=on_lost)


def main(args=None):
    """Run the fabric_perception node."""
    return run(FabricPerceptionNode, args)


if __name__ == '__main__':
    main()
