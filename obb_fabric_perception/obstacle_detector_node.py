"""Node obstacle_detector: /camera/points -> /obstacles ObstacleArray (latched).

Detects the obstacles in the first `frames_to_average` usable frames and publishes their
median (transient local, so late subscribers get it). When that finds nothing and
`retry_when_none` is set, the empty result is published once and detection goes on, frames
after frames, until an obstacle is found (its top may be hidden behind the hanging fabric at
first). Then the node unsubscribes from the clouds (a 13 Hz, 0.67 MB stream it would only
deserialize to drop) until the `redetect` parameter is set true, which subscribes again and
starts a fresh detection with the detection parameters as they are then (and resets itself).
Open3D is imported at start-up, not in the first cloud's callback, where its second of
import held the GIL of a one-process graph.
"""

import dataclasses

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from obb_fabric.guard import BadMessage, InputLog, guarded, stamp_of
from obb_fabric.parameters import from_values
from obb_fabric.qos import LATCHED_QOS, SENSOR_QOS
from obb_fabric.ros_node import declare_dataclass, run
from obb_fabric.tf_io import TfListener
from obb_fabric_perception.cloud_input import BASE_FRAME, CloudInputError, cloud_points
from obb_fabric_perception.obstacle import LatchedDetection, ObstacleParams, detect_obstacles
from obb_fabric_perception.parameter_specs import ObstacleDetectorParams


def obstacle_array_msg(obstacles, stamp):
    """Return an obb_fabric_msgs/ObstacleArray of DetectedObstacle at `stamp`."""
    from obb_fabric_msgs.msg import Obstacle, ObstacleArray
    array = ObstacleArray()
    array.header.stamp = stamp
    array.header.frame_id = BASE_FRAME
    for detected in obstacles:
        msg = Obstacle()
        msg.header = array.header
        msg.x_min, msg.x_max, msg.z_max = detected.x_min, detected.x_max, detected.z_max
        lower, upper = detected.min_corner(), detected.max_corner()
        msg.min_corner.x, msg.min_corner.y, msg.min_corner.z = map(float, lower)
        msg.max_corner.x, msg.max_corner.y, msg.max_corner.z = map(float, upper)
        msg.point_count = detected.point_count
        array.obstacles.append(msg)
    return array


class ObstacleDetectorNode(Node):
    """Obstacle top-surface detection (paper V-C3)."""

    def __init__(self):
        super().__init__('obstacle_detector')
        self.cfg = declare_dataclass(self, ObstacleDetectorParams)
        self.params = from_values(ObstacleParams, vars(self.cfg))
        self.camera_pose = self.cfg.fallback_pose()
        self.tf = TfListener(self)
        self.detection = LatchedDetection(self.cfg.frames_to_average, self.cfg.retry_when_none)
        from obb_fabric_msgs.msg import ObstacleArray
        from sensor_msgs.msg import PointCloud2
        self.pub = self.create_publisher(ObstacleArray, 'obstacles', LATCHED_QOS)
        self.input_log = InputLog(self.get_logger(), self.cfg.warn_period)
        self._cloud_type = PointCloud2
        self.cloud_sub = None
        self._listen()
        self.add_on_set_parameters_callback(self.on_parameters)
        import open3d  # noqa: F401 (see the module docstring)

    def _listen(self) -> None:
        """Subscribe to the clouds (again)."""
        if self.cloud_sub is None:
            self.cloud_sub = self.create_subscription(
                self._cloud_type, 'camera/points',
                guarded(self, 'camera/points', self.on_cloud), SENSOR_QOS)

    def _stop_listening(self) -> None:
        """Unsubscribe from the clouds until `redetect`."""
        if self.cloud_sub is not None:
            self.destroy_subscription(self.cloud_sub)
            self.cloud_sub = None

    def on_parameters(self, parameters) -> SetParametersResult:
        """Start a fresh detection when `redetect` is set true."""
        for parameter in parameters:
            if parameter.name == 'redetect' and parameter.value:
                self.detection.reset()
                self._listen()
                self.get_logger().info('re-detecting obstacles')
        return SetParametersResult(successful=True)

    def on_cloud(self, msg) -> None:
        """Detect in one more frame; publish the median after `frames_to_average`."""
        if self.detection.done:
            return
        stamp_of(msg.header)
        if len(msg.data) > self.cfg.max_cloud_bytes:
            raise BadMessage(f'cloud of {len(msg.data) / 2**20:.1f} MiB is larger than '
                             f'max_cloud_bytes {self.cfg.max_cloud_bytes / 2**20:.1f} MiB; dropped')
        if not self.detection.frames:
            # A fresh detection takes the parameters as they are now (set with redetect).
            names = [f.name for f in dataclasses.fields(ObstacleParams)]
            values = {p.name: p.value for p in self.get_parameters(names)}
            self.params = from_values(ObstacleParams, values)
        try:
            points, pose = cloud_points(msg, self.cfg.camera_frame, self.camera_pose, self.tf)
        except CloudInputError as error:
            self.get_logger().warning(str(error), throttle_duration_sec=self.cfg.warn_period)
            return
        if points.size == 0:
            self.get_logger().warning('empty cloud; dropped',
                                      throttle_duration_sec=self.cfg.warn_period)
            return
        outcome = self.detection.add(detect_obstacles(points, pose, self.params))
        if outcome is None:
            return
        obstacles, publish = outcome
        if self.detection.done:
            self._stop_listening()
        if publish:
            self.pub.publish(obstacle_array_msg(obstacles, msg.header.stamp))
        if self.get_parameter('redetect').value:
            self.set_parameters([Parameter('redetect', Parameter.Type.BOOL, False)])
        self.get_logger().info(
            f'{len(obstacles)} obstacle(s): ' + '; '.join(
                f'x [{o.x_min:.4f}, {o.x_max:.4f}] m, z_max {o.z_max:.4f} m' for o in obstacles))


def main(args=None):
    """Run the obstacle_detector node."""
    return run(ObstacleDetectorNode, args)


if __name__ == '__main__':
    main()
