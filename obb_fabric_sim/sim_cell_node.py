"""Node sim_cell: the digital twin as a live robot cell.

Publishes `camera/points` (PointCloud2, sensor QoS, 13 Hz, frame `camera_optical_frame`),
`robot/endpoint` (EndpointState, 125 Hz), TF (`tf_static`: base_link -> camera_optical_frame,
the twin camera's pose; `tf`: base_link -> tool0 with every endpoint state) and the ground
truth `sim/fabric_obb`, `sim/contact`, `sim/clearance` (per camera frame) and `sim/obstacles`
(latched); names are relative to the node's namespace. The endpoint either
executes the PlannedTrajectory latched on `planner/trajectory` (endpoint_source
'trajectory') or follows a fake RC8 controller run inside this node, which the driver bridge
streams to over b-CAP ('fake_rc8'). Simulation time runs at `real_time_factor` times the wall
clock; with `publish_clock` it is published on /clock and stamps every message, otherwise the
stamps are the node clock's.
"""

from dataclasses import dataclass

from rclpy.node import Node

from obb_fabric.cell_geometry import (
    BASE_FRAME,
    CAMERA_OPTICAL_FRAME,
    START,
    TOOL_FRAME,
    TOOL_QUATERNION,
)
from obb_fabric.geometry import pose_matrix
from obb_fabric.obb import obb_to_msg
from obb_fabric.parameters import Settings, param
from obb_fabric.pointcloud import make_cloud
from obb_fabric.ros_node import declare_dataclass, run
from obb_fabric.tf_io import TfBroadcaster
from obb_fabric_driver.fake_rc8 import FakeRc8
from obb_fabric_driver.trajectory_check import (
    TrajectoryRejected,
    checked_trajectory,
    samples_from_msg,
)
from obb_fabric_sim.camera import CameraModel
from obb_fabric_sim.cell import WIDTH_AXES, SimCell
from obb_fabric_sim.cloth import PHYSICS
from obb_fabric_sim.collect import endpoint_state
from obb_fabric_sim.disturbances import Gust
from obb_fabric_sim.live_cell import LiveCell


@dataclass(frozen=True)
class SimCellParams(Settings):
    """Every parameter of the sim_cell node (obb_fabric.parameters)."""

    fabric: str = param('A', 'fabric: A, B, C, D (paper Table I), optional size -M/-L/-S, or '
                        'tshirt')
    obstacle: str = param('none', 'obstacle: none, case1..case4, fig10 or "XMIN,XMAX,ZMAX" [m]; '
                          'several separated by ";"')
    seed: int = param(0, 'seed of the hard-to-estimate factors (airflow, fabric variation, '
                      'noise)')
    variation: float = param(1.0, 'scale of the hard-to-estimate factors (1 calibrated, 0 none)',
                             '1', 0.0, 100.0)
    orientation: str = param('across', 'fabric face: across (perpendicular to x travel) or '
                             'along', choices=tuple(WIDTH_AXES))
    physics: str = param('', "cloth model (obb_fabric_sim.cloth.PHYSICS; '': the default)",
                         choices=('', *PHYSICS))
    camera_width: int = param(280, 'camera image width (full resolution 1120)', 'px', 1, 10000)
    camera_height: int = param(200, 'camera image height (full resolution 800)', 'px', 1, 10000)
    endpoint_rate: float = param(125.0, 'endpoint state rate and physics command rate', 'Hz',
                                 1.0, 10000.0)
    real_time_factor: float = param(1.0, 'simulated seconds per wall second', '1', 1e-3, 1000.0)
    publish_clock: bool = param(False, 'publish /clock and stamp messages with the simulation '
                                'time')
    endpoint_source: str = param('trajectory', 'what moves the endpoint: trajectory or '
                                 'fake_rc8', choices=('trajectory', 'fake_rc8'))
    trajectory_topic: str = param('planner/trajectory', 'PlannedTrajectory to execute (latched)')
    start_tolerance: float = param(0.005, 'largest distance of a trajectory start from the '
                                   'endpoint', 'm', 0.0, 1.0)
    fake_rc8_host: str = param('127.0.0.1', 'address the in-process fake RC8 listens on')
    fake_rc8_port: int = param(5007, 'b-CAP port of the in-process fake RC8 (TCP and UDP; 0: '
                               'any)', '', 0, 65535)
    fake_rc8_max_empty_cycles: int = param(2, 'control cycles without a pose the fake RC8 '
                                           'tolerates while moving (0: a strict RC8)', 'count',
                                           0)
    fake_rc8_lockstep_timeout: float = param(0.0, 'longest wall time a tick waits for the next '
                                             'pose of the bridge in synchronous slave mode, so '
                                             'that the simulated controller cycles in lockstep '
                                             'with it (0: no wait)', 's', 0.0, 600.0)
    publish_truth: bool = param(True, 'publish the /sim/ ground-truth topics')
    publish_endpoint: bool = param(True, 'publish /robot/endpoint (false when denso_bridge '
                                   'publishes it from the fake RC8, so that the topic has one '
                                   'source)')
    gust_speed: float = param(0.0, 'a gust the plan does not know (issue 15): air rising to this '
                              'speed (0: none)', 'm/s', 0.0, 50.0)
    gust_time: float = param(0.2, 'when the gust starts rising, after the endpoint first moves',
                             's', 0.0)
    gust_rise: float = param(0.2, 'how long the gust takes to reach its speed', 's', 0.0)
    gust_direction: tuple = param((-1.0, 0.0, 0.0), 'direction of the gust in base_link '
                                  '(normalized)')


class SimCellNode(Node):
    """The twin's robot, fabric and camera as ROS topics."""

    def __init__(self, **node_options):
        super().__init__('sim_cell', **node_options)
        from obb_fabric_msgs.msg import EndpointState, FabricObb, ObstacleArray, PlannedTrajectory
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import PointCloud2
        from std_msgs.msg import Bool, Float64

        from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS

        p = self.params = declare_dataclass(self, SimCellParams)
        camera = CameraModel(width=p.camera_width, height=p.camera_height)
        self.cell = SimCell(p.fabric, p.obstacle.split(';'), p.seed, p.variation, p.orientation,
                            camera,
                            endpoint=START, physics=p.physics or None)
        self.fake_rc8 = None
        self._last_plan_stamp = None
        if p.endpoint_source == 'fake_rc8':
            # The fake RC8 runs its control cycle on the simulation clock (one cycle per tick,
            # see tick()): sharing this process with the physics, a wall-clock cycle thread
            # was starved, and the twin saw the motion slowed down.
            self.fake_rc8 = FakeRc8(host=p.fake_rc8_host, port=p.fake_rc8_port,
                                    cycle_s=1.0 / p.endpoint_rate, initial_position_m=START,
                                    max_empty_cycles=p.fake_rc8_max_empty_cycles,
                                    # Sim-paced: its arm-holder watchdog runs on simulation
                                    # time too, so a slow physics tick never expires the bridge.
                                    self_paced=False).start()
            self.get_logger().info(f'fake RC8 listening on {p.fake_rc8_host}:{self.fake_rc8.port}')
        gust = Gust(p.gust_speed, p.gust_time, p.gust_rise, tuple(p.gust_direction)) \
            if p.gust_speed > 0 else None
        self.live = LiveCell(self.cell, 1.0 / p.endpoint_rate, 1.0 / camera.rate,
                             p.real_time_factor, p.start_tolerance, gust, self.fake_rc8,
                             p.fake_rc8_lockstep_timeout)
        self.endpoint_pub = self.create_publisher(EndpointState, 'robot/endpoint', RELIABLE_QOS)
        self.cloud_pub = self.create_publisher(PointCloud2, 'camera/points', SENSOR_QOS)
        self.tf = TfBroadcaster(self)
        self.tf.send_static(BASE_FRAME, CAMERA_OPTICAL_FRAME,
                            pose_matrix(camera.position, camera.quaternion), self._stamp())
        self.tool_pose = pose_matrix(START, TOOL_QUATERNION)   # its orientation is fixed
        self.clock_pub = self.create_publisher(Clock, '/clock', 10) if p.publish_clock else None
        if p.publish_truth:
            self.obb_pub = self.create_publisher(FabricObb, 'sim/fabric_obb', RELIABLE_QOS)
            self.contact_pub = self.create_publisher(Bool, 'sim/contact', RELIABLE_QOS)
            self.clearance_pub = self.create_publisher(Float64, 'sim/clearance', RELIABLE_QOS)
            obstacles = self.create_publisher(ObstacleArray, 'sim/obstacles', LATCHED_QOS)
            from obb_fabric_sim.collect import obstacle_array
            obstacles.publish(obstacle_array(self.cell, self._stamp()))
        if self.fake_rc8 is None:    # 'trajectory'
            self.create_subscription(PlannedTrajectory, p.trajectory_topic, self.on_trajectory,
                                     LATCHED_QOS)
        self._Bool, self._Float64, self._Clock = Bool, Float64, Clock
        self.create_timer(self.live.period / p.real_time_factor, self.tick)

    def _stamp(self):
        """Stamp of the current simulation time (sim clock) or of the node clock."""
        if self.params.publish_clock:
            from builtin_interfaces.msg import Time
            ns = int(round(self.live.sim_time * 1e9))
            return Time(sec=ns // 10**9, nanosec=ns % 10**9)
        return self.get_clock().now().to_msg()

    def on_trajectory(self, msg) -> None:
        """Start executing a new plan if it starts where the endpoint is."""
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if stamp == self._last_plan_stamp or not msg.positions:
            return
        self._last_plan_stamp = stamp
        try:
            checked_trajectory(msg)   # the bridge's sample checks: finite, time-ordered
        except TrajectoryRejected as error:
            self.get_logger().error(f'trajectory rejected: {error}')
            return
        times, positions, _, _ = samples_from_msg(msg)
        refused = self.live.follow(times, positions)
        if refused:
            self.get_logger().error(f'trajectory rejected: {refused}')
            return
        self.get_logger().info(f'executing a {times[-1]:.2f} s trajectory')

    def tick(self) -> None:
        """Advance the twin (LiveCell.tick); publish the endpoint and, when due, a frame."""
        tick = self.live.tick()
        if tick is None:
            return
        if self.clock_pub is not None:
            self.clock_pub.publish(self._Clock(clock=self._stamp()))
        stamp = self._stamp()
        if self.params.publish_endpoint:
            self.endpoint_pub.publish(endpoint_state(tick.target, tick.velocity, stamp))
            self.tool_pose[:3, 3] = tick.target
            self.tf.send(BASE_FRAME, TOOL_FRAME, self.tool_pose, stamp)
        if not tick.frame:
            return
        self.cloud_pub.publish(make_cloud(self.cell.render_cloud(), CAMERA_OPTICAL_FRAME, stamp))
        if self.params.publish_truth:
            cell = self.cell
            self.obb_pub.publish(obb_to_msg(cell.true_obb(), stamp, BASE_FRAME,
                                            len(cell.fabric_vertices()),
                                            not cell.fully_in_view()))
            self.contact_pub.publish(self._Bool(data=self.live.touched()))
            self.clearance_pub.publish(self._Float64(data=cell.min_distance_to_obstacles()))

    def destroy_node(self):
        """Stop the in-process fake RC8 with the node."""
        if self.fake_rc8 is not None:
            self.fake_rc8.stop()
        return super().destroy_node()


def main(args=None) -> int:
    """Run the sim_cell node (console script `sim_cell`)."""
    return run(SimCellNode, args)
