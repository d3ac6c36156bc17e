"""The main job (`obb-fabric demo`): the whole node graph on the digital twin, end to end.

Sim mode starts, in this process (a thread per node, real DDS between the nodes):
sim_cell (fabric physics, depth camera, obstacle, and an in-process fake RC8 that moves the
simulated endpoint), fabric_perception, obstacle_detector, fabric_predictor, transport_planner
and denso_bridge. The obstacle is detected from the camera, a PlanTransport goal with
`execute` is sent, the planner plans with the shipped model and hands the plan to the bridge,
which streams it over b-CAP to the fake RC8; the twin's ground truth (/sim/clearance,
/sim/contact, /sim/fabric_obb) tells how close the fabric came. Bag mode replays a bag
through the pipeline instead and plans without executing.
"""

import dataclasses
import pathlib
import socket
import threading
import time

import numpy as np

from obb_fabric.cell_geometry import GOAL, START
from obb_fabric.obb import obb_corners_xz, obb_from_msg
from obb_fabric.ros_node import ros_args_with_defaults
from obb_fabric_app.bringup import (
    MODES,
    MULTITHREADED,
    SIM_OVERRIDES,
    NodeThreads,
    node_class,
    override_args,
)
from obb_fabric_planner.planner import naive_transport

#: The robot is at rest at the start within these [m], [m/s].
REST_TOLERANCE = 0.005
REST_SPEED = 0.002
#: Boxes in a row at rest, with the obstacle known, before the goal is sent (the model's L).
REST_BOXES = 5
#: Bag mode: the bag loops at this rate: its first pass shows the obstacle, and in the next the
#: bag's short rest phase (about seven frames) gives the L boxes at rest to plan from.
BAG_RATE = 0.5


@dataclasses.dataclass
class DemoReport:
    """What the main job prints [m]; observed values only in sim mode."""

    success: bool
    message: str
    control: list
    path_length: float
    naive_path_length: float
    naive_height: float
    predicted_d_min: float
    obstacles: list
    observed_d_min: float = float('nan')
    contact: bool | None = None
    candidates_safe: int = 0
    candidates_total: int = 0
    #: Which trajectory was sent: 'candidate' or 'naive' ('none': nothing).
    kind: str = ''
    naive_predicted_d_min: float = float('nan')
    #: The margin d*_min the planner used [m] and where it came from (clearance_source).
    margin: float = float('nan')
    margin_source: str = ''
    #: The motion monitor's decisions other than going on (issue 15): (time from the start
    #: [s], action, predicted d_min [m], chosen d_min [m], latency [s]), and how many it made.
    monitor_actions: list = dataclasses.field(default_factory=list)
    monitor_decisions: int = 0

    def lines(self) -> list[str]:
        """Return the human-readable report."""
        mm = 1000.0
        out = [f'plan: {"ok" if self.success else "FAILED"}: {self.message}']
        if self.margin_source:
            out.append(f'margin d*_min {self.margin * mm:.1f} mm ({self.margin_source})')
        for o in self.obstacles:
            out.append(f'obstacle detected from the camera: x {o[0] * mm:.1f}..{o[1] * mm:.1f}'
                       f' mm, top z {o[2] * mm:.1f} mm')
        if self.control and self.kind == 'naive':
            out.append(f'chosen: the naive path; {self.candidates_safe} of '
                       f'{self.candidates_total} candidates predicted safe')
        elif self.control:
            pc = ', '.join(f'{v * mm:.1f}' for v in self.control)
            out.append(f'chosen p_c = ({pc}) mm; {self.candidates_safe} of '
                       f'{self.candidates_total} candidates predicted safe')
            out.append(f'path length {self.path_length * mm:.1f} mm vs naive '
                       f'{self.naive_path_length * mm:.1f} mm (naive height '
                       f'{self.naive_height * mm:.1f} mm)')
            out.append(f'predicted d_min {self.predicted_d_min * mm:.1f} mm (naive path: '
                       f'{self.naive_predicted_d_min * mm:.1f} mm)')
        if self.monitor_decisions:
            out.append(f'motion monitor: {self.monitor_decisions} decisions, '
                       f'{len(self.monitor_actions)} interventions')
        for t, action, d_min, chosen, latency in self.monitor_actions:
            out.append(f'  at {t:.3f} s: {action} (predicted d_min {d_min * mm:.1f} mm, '
                       f'chosen {chosen * mm:.1f} mm; frame to bridge {latency * 1000:.0f} ms)')
        if self.contact is not None:
            out.append(f'observed d_min {self.observed_d_min * mm:.1f} mm; fabric touched the '
                       f'obstacle: {"YES" if self.contact else "no"}')
        return out


def free_port() -> int:
    """Return a TCP port on loopback that is free now (for the in-process fake RC8)."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class DemoClient:
    """A node that waits for the perception results, sends the goal, and watches the twin."""

    def __init__(self, execute: bool, obstacles: int = 1):
        """Create the client node with its subscriptions and the action client.

        obstacles: how many obstacles must be detected before planning (the twin's count).
        """
        self.expected_obstacles = obstacles
        from obb_fabric_msgs.action import PlanTransport
        from obb_fabric_msgs.msg import EndpointState, FabricObb, MonitorDecision, ObstacleArray
        from rclpy.action import ActionClient
        from rclpy.node import Node
        from std_msgs.msg import Bool, Float64

        from obb_fabric.qos import LATCHED_QOS, RELIABLE_QOS
        self.node = Node('obb_fabric_demo')
        self.execute = execute
        self.obstacles = None
        self.boxes, self.truth = [], []
        # Boxes seen in a row with the obstacle known (so cut out of them) and the robot at rest
        # at the start: the planner's window of L observed boxes.
        self.rest_boxes = 0
        self.endpoint = None
        self.clearances, self.contacts = [], []
        self.decisions = []
        self.watching = False
        self.feedback = ''
        self._lock = threading.Lock()
        node = self.node
        node.create_subscription(ObstacleArray, '/obstacles', self._on_obstacles, LATCHED_QOS)
        node.create_subscription(FabricObb, '/fabric/obb', self._on_box, RELIABLE_QOS)
        node.create_subscription(EndpointState, '/robot/endpoint', self._on_endpoint,
                                 RELIABLE_QOS)
        node.create_subscription(FabricObb, '/sim/fabric_obb', self._on_truth, RELIABLE_QOS)
        node.create_subscription(Float64, '/sim/clearance', self._on_clearance, RELIABLE_QOS)
        node.create_subscription(Bool, '/sim/contact', self._on_contact, RELIABLE_QOS)
        node.create_subscription(MonitorDecision, '/planner/monitor', self.decisions.append,
                                 RELIABLE_QOS)
        self.action = ActionClient(node, PlanTransport, 'plan_transport')
        self._goal_type = PlanTransport.Goal

    def _on_obstacles(self, msg):
        if msg.obstacles and len(msg.obstacles) >= self.expected_obstacles:
            self.obstacles = msg

    def _on_endpoint(self, msg):
        self.endpoint = msg

    def _at_rest_at_start(self) -> bool:
        if self.endpoint is None:
            return False
        p, v = self.endpoint.position, self.endpoint.velocity
        gap = np.linalg.norm(np.array([p.x, p.y, p.z]) - START)
        return gap < REST_TOLERANCE and np.linalg.norm([v.x, v.y, v.z]) < REST_SPEED

    def _on_box(self, msg):
        self.boxes.append(msg)
        at_rest = self.obstacles is not None and self._at_rest_at_start() and not msg.partial
        self.rest_boxes = self.rest_boxes + 1 if at_rest else 0

    def _on_truth(self, msg):
        if self.watching:
            self.truth.append(msg)

    def _on_clearance(self, msg):
        if self.watching:
            self.clearances.append(msg.data)

    def _on_contact(self, msg):
        if self.watching:
            self.contacts.append(msg.data)

    def wait_for_scene(self, timeout: float, say=print) -> None:
        """Wait until an obstacle is detected and the fabric has been seen at rest."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.rest_boxes >= REST_BOXES:
                return
            time.sleep(0.1)
        raise TimeoutError(f'after {timeout:.0f} s: {self.expected_obstacles} obstacle(s) '
                           f'{"detected" if self.obstacles else "not detected"}, '
                           f'{len(self.boxes)} fabric OBBs seen, {self.rest_boxes} in a row '
                           'at rest at the start')

    def plan(self, timeout: float, say=print):
        """Send the PlanTransport goal (executing it in sim mode); return the result."""
        from geometry_msgs.msg import Point
        if not self.action.wait_for_server(timeout_sec=10.0):
            raise TimeoutError('the plan_transport action server is not available')
        goal = self._goal_type(start=Point(x=START[0], y=START[1], z=START[2]),
                               goal=Point(x=GOAL[0], y=GOAL[1], z=GOAL[2]),
                               execute=self.execute)
        self.rest_box = obb_from_msg(self.boxes[-1])
        self.watching = self.execute
        future = self.action.send_goal_async(
            goal, feedback_callback=lambda f: setattr(self, 'feedback', f.feedback.stage))
        handle = _wait_future(future, 10.0, 'the planner did not accept the goal')
        if not handle.accepted:
            raise RuntimeError('the planner rejected the goal')
        result = _wait_future(handle.get_result_async(), timeout,
                              f'no result after {timeout:.0f} s').result
        time.sleep(0.5)            # the last frames of the settle at the goal
        self.watching = False
        return result


def _wait_future(future, timeout: float, message: str):
    end = time.monotonic() + timeout
    while not future.done():
        if time.monotonic() > end:
            raise TimeoutError(message)
        time.sleep(0.05)
    return future.result()


def _report(result, client: DemoClient) -> DemoReport:
    from obb_fabric_planner.plan_msgs import obstacles_from_msgs
    traj = result.trajectory
    obstacles = obstacles_from_msgs(client.obstacles.obstacles)
    naive = naive_transport(START, GOAL, obstacles, client.rest_box)
    report = DemoReport(
        success=result.success, message=result.message,
        control=[traj.control.x, traj.control.y, traj.control.z] if traj.positions else [],
        path_length=traj.path_length, naive_path_length=result.naive_path_length,
        naive_height=naive.height, predicted_d_min=traj.predicted_min_distance,
        obstacles=[[o.x_min, o.x_max, o.z_max] for o in client.obstacles.obstacles],
        candidates_safe=result.candidates_safe, candidates_total=result.candidates_total,
        kind=result.kind, naive_predicted_d_min=result.naive_predicted_min_distance,
        margin=traj.clearance_threshold, margin_source=result.clearance_source)
    if client.execute and result.success:
        clearances = np.asarray(client.clearances, dtype=float)
        report.observed_d_min = float(clearances.min()) if len(clearances) else float('nan')
        report.contact = bool(any(client.contacts))
    report.monitor_decisions = len(client.decisions)
    report.monitor_actions = [(d.time_from_start, d.action, d.predicted_min_distance,
                               d.chosen_min_distance, d.latency)
                              for d in client.decisions if d.action != 'continue']
    return report


def plot_demo(result, client: DemoClient, report: DemoReport, path) -> None:
    """Write the x-z plot: obstacle, the executed plan, predicted and observed true OBBs."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon, Rectangle

    mm = 1000.0
    fig, ax = plt.subplots(figsize=(8, 6))
    for o in client.obstacles.obstacles:
        ax.add_patch(Rectangle((o.x_min * mm, (o.z_max - 0.3) * mm), (o.x_max - o.x_min) * mm,
                               0.3 * mm, color='dimgray', alpha=0.8, label='obstacle (detected)'))
    traj = result.trajectory
    xs = [p.x * mm for p in traj.positions]
    zs = [p.z * mm for p in traj.positions]
    ax.plot(xs, zs, color='darkorange', lw=2,
            label=f'planned path {report.path_length * mm:.0f} mm')
    for i, box in enumerate(traj.predicted.boxes[::2]):
        corners = obb_corners_xz(obb_from_msg(box)) * mm
        ax.add_patch(Polygon(corners, fill=False, color='tab:blue', lw=0.6, alpha=0.7,
                             label='predicted OBB' if i == 0 else None))
    for i, box in enumerate(client.truth[::2]):
        corners = obb_corners_xz(obb_from_msg(box)) * mm
        ax.add_patch(Polygon(corners, fill=False, color='tab:green', lw=0.6, alpha=0.7,
                             label='true fabric OBB (twin)' if i == 0 else None))
    ax.set_xlabel('x [mm]')
    ax.set_ylabel('z [mm]')
    ax.set_aspect('equal')
    ax.invert_xaxis()
    ax.autoscale_view()
    ax.set_ylim(min(zs) - 600, max(zs) + 80)
    ax.grid(alpha=0.3)
    ax.legend(loc='lower left', fontsize=8)
    touched = {None: '', True: ', TOUCHED', False: ', no contact'}[report.contact]
    ax.set_title(f'predicted d_min {report.predicted_d_min * mm:.1f} mm, observed '
                 f'{report.observed_d_min * mm:.1f} mm{touched}')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_demo(obstacle='case1', bag: str | None = None, model: str = '',
             plot: str | None = 'out/demo.png', seed: int = 0, timeout: float = 240.0,
             say=print, gust=None, fabric: str = '') -> DemoReport:
    """Run the main job; return its report (also printed through `say`).

    obstacle: the twin's obstacle (a name or 'XMIN,XMAX,ZMAX' [m]) or a list of them;
    gust: (speed [m/s], time [s after the motion starts]) of a gust the plan does not know
    (issue 15: the motion monitor reacts to it), or None; fabric: the twin's fabric ('': A).
    """
    obstacles = [obstacle] if isinstance(obstacle, str) else list(obstacle)
    import rclpy

    mode = 'bag' if bag else 'sim'
    overrides = [f'{node}:model:={model}' for node in ('transport_planner', 'fabric_predictor')
                 if model]
    # An obstacle beside the fabric would join its box before the obstacle is known.
    overrides.append('fabric_perception:wait_for_obstacles:=true')
    if mode == 'sim':
        port = free_port()
        overrides += SIM_OVERRIDES + [
            f'sim_cell:obstacle:={";".join(obstacles)}', f'sim_cell:seed:={seed}',
            f'sim_cell:fake_rc8_port:={port}', f'denso_bridge:controller:=tcp:127.0.0.1:{port}']
        if gust is not None:
            overrides += [f'sim_cell:gust_speed:={float(gust[0])}',
                          f'sim_cell:gust_time:={float(gust[1])}']
        if fabric:
            overrides.append(f'sim_cell:fabric:={fabric}')
    else:
        overrides += [f'bag_player:bag_path:={bag}', f'bag_player:rate:={BAG_RATE}',
                      'bag_player:loop:=true']
    rclpy.init(args=ros_args_with_defaults(['obb-fabric-demo'], override_args(overrides)))
    threads = NodeThreads()
    try:
        client = DemoClient(execute=mode == 'sim',
                            obstacles=len(obstacles) if mode == 'sim' else 1)
        threads.add(client.node)
        for name in MODES[mode]:
            say(f'starting {name}')
            threads.add(node_class(name)(), name in MULTITHREADED)
        say('waiting for the obstacle and the fabric at rest ...')
        client.wait_for_scene(timeout / 2)
        say('planning' + (' and executing through denso_bridge -> b-CAP -> fake RC8 ...'
                          if client.execute else ' ...'))
        result = client.plan(timeout)
        report = _report(result, client)
        for line in report.lines():
            say(line)
        if plot and result.trajectory.positions:
            pathlib.Path(plot).parent.mkdir(parents=True, exist_ok=True)
            plot_demo(result, client, report, plot)
            say(f'plot written to {plot}')
        return report
    finally:
        threads.stop()
        rclpy.try_shutdown()
