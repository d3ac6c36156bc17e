"""The transport_planner node in its own process, over DDS: action, feedback, latched topics."""

import os
import subprocess
import sys
import threading
import time

import pytest
from test_planner_doubles import obstacle, rigid_low_top
from wait_helpers import future_result, wait_until

os.environ['ROS_DOMAIN_ID'] = '91'

import rclpy  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from obb_fabric_msgs.action import PlanTransport  # noqa: E402
from obb_fabric_msgs.msg import ObstacleArray, PlannedTrajectory  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from obb_fabric.qos import LATCHED_QOS  # noqa: E402

LOW_TOP = rigid_low_top()


class Client:
    """A test node with the action client and subscribers of the planner's outputs."""

    def __init__(self):
        self.node = rclpy.create_node('planner_test_client')
        self.action = ActionClient(self.node, PlanTransport, 'plan_transport')
        self.received = {'trajectory': [], 'path': [], 'markers': []}
        for key, kind, topic in (('trajectory', PlannedTrajectory, '/planner/trajectory'),
                                 ('path', Path, '/planner/path'),
                                 ('markers', MarkerArray, '/planner/markers')):
            self.node.create_subscription(kind, topic, self.received[key].append, LATCHED_QOS)
        self.obstacles = self.node.create_publisher(ObstacleArray, '/obstacles', LATCHED_QOS)
        self.executor = MultiThreadedExecutor()
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def plan(self, goal, timeout=60.0):
        """Send a goal; return its result and the feedback messages."""
        return send_goal(self.action, goal, timeout)

    def close(self):
        """Stop spinning and destroy the node."""
        self.executor.shutdown()
        self.node.destroy_node()


def send_goal(action, goal, timeout=60.0, tries=3):
    """Send a goal and return (result, feedback messages).

    A goal request sent right after discovery is sometimes lost by DDS (the server has not yet
    matched the client): it is resent when not answered within 10 s.
    """
    for _ in range(tries):
        feedback = []
        handle = future_result(action.send_goal_async(goal, feedback_callback=feedback.append),
                               10.0)
        if handle is not None:
            break
    assert handle is not None, f'no answer to the goal in {tries} tries of 10 s'
    assert handle.accepted
    outcome = future_result(handle.get_result_async(), timeout)
    assert outcome is not None, f'no result within {timeout} s'
    return outcome.result, feedback


def stop(process):
    """Stop a node process: SIGTERM, then SIGKILL if it has not exited within 10 s."""
    process.terminate()
    try:
        return process.communicate(timeout=10)[0]
    except subprocess.TimeoutExpired:
        process.kill()
        return process.communicate()[0] + '\n(killed: no exit within 10 s of SIGTERM)'


@pytest.fixture(scope='module')
def client():
    process = subprocess.Popen(
        [sys.executable, '-m', 'obb_fabric_planner.transport_planner_node', '--ros-args',
         '-p', 'model:=rigid', '-p', 'batch_size:=5'], env=dict(os.environ),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rclpy.init()
    test_client = Client()
    try:
        assert test_client.action.wait_for_server(timeout_sec=60), 'planner did not come up'
        time.sleep(1.0)    # let the server match the client's topics too
        yield test_client
    finally:
        test_client.close()
        rclpy.shutdown()
        print(stop(process))


def test_impossible_obstacle_fails_and_publishes_no_plan(client):
    goal = PlanTransport.Goal(obstacles=[obstacle(0.0, 0.1, -1.05)])
    result, feedback = client.plan(goal)
    assert not result.success and result.kind == 'none'
    assert 'no candidate' in result.message and 'above the workspace' in result.message
    # The scene search's first level: 25 points less those beyond the acceleration limit.
    assert 0 < result.candidates_total <= 25 and result.candidates_safe == 0
    # The closest candidate comes back, with its (unsafe) predicted d_min.
    assert result.trajectory.predicted_min_distance <= result.trajectory.clearance_threshold
    assert len(result.trajectory.positions) == len(result.trajectory.time_from_start) > 100
    total = result.candidates_total
    expected = [min(n, total) for n in range(5, total + 5, 5)]

    def evaluated():
        return [f.feedback.candidates_evaluated for f in feedback
                if f.feedback.stage == 'predicting']
    # Feedback has its own topic: under load its last messages can land after the result.
    wait_until(lambda: len(evaluated()) >= len(expected))
    assert evaluated() == expected
    assert wait_until(lambda: client.received['markers'])
    time.sleep(0.5)
    assert client.received['trajectory'] == [] and client.received['path'] == []


def test_plan_with_obstacles_from_the_topic(client):
    client.obstacles.publish(ObstacleArray(obstacles=[obstacle(0.0, 0.2, LOW_TOP)]))
    time.sleep(0.5)
    result, _ = client.plan(PlanTransport.Goal())
    assert result.success, result.message
    plan = result.trajectory
    assert plan.predicted_min_distance > plan.clearance_threshold == pytest.approx(0.0156)
    # clearance: calibrated by default; 'rigid' has no calibration file: the configured margin
    assert result.clearance_source == \
        "configured (no calibration: predictor 'rigid' is not a checkpoint)"
    assert plan.start.x == pytest.approx(0.35) and plan.goal.x == pytest.approx(-0.25)
    assert 0.6 < plan.path_length < 0.66
    assert 0 < result.candidates_safe < 25
    assert len(plan.predicted.boxes) > 20
    assert wait_until(lambda: client.received['trajectory'] and client.received['path'])
    latched = client.received['trajectory'][-1]
    assert latched.control == plan.control
    assert len(client.received['path'][-1].poses) == len(plan.positions)
    namespaces = {m.ns for m in client.received['markers'][-1].markers}
    assert {'obstacles', 'candidates', 'chosen', 'predicted_obbs'} <= namespaces


def test_a_mid_path_obstacle_and_two_obstacles_plan_over_dds(client):
    # Mid-path, in the goal; then two boxes, one near the start and one mid-path, on the topic.
    mid = obstacle(-0.05, 0.10, -1.35)
    result, _ = client.plan(PlanTransport.Goal(obstacles=[mid], clearance_threshold=0.0179))
    assert result.success and result.kind == 'candidate', result.message
    assert result.trajectory.path_length < result.naive_path_length
    assert result.trajectory.predicted_min_distance > 0.0179
    assert result.candidates_total > 25                  # the first level, then refined
    client.obstacles.publish(ObstacleArray(obstacles=[obstacle(0.18, 0.30, -1.345), mid]))
    time.sleep(0.5)
    before = len(client.received['markers'])
    result, _ = client.plan(PlanTransport.Goal())
    assert result.success and result.kind in ('candidate', 'naive'), result.message
    assert result.trajectory.path_length <= result.naive_path_length + 1e-9
    assert result.naive_predicted_min_distance > 0.0
    assert wait_until(lambda: len(client.received['markers']) > before)
    boxes = [m for m in client.received['markers'][-1].markers if m.ns == 'obstacles']
    assert len(boxes) == 2


def test_an_obstacle_under_the_fabric_at_the_goal_is_refused_by_name(client):
    before = len(client.received['trajectory'])
    result, _ = client.plan(PlanTransport.Goal(obstacles=[obstacle(0.0, 0.1, -1.35),
                                                          obstacle(-0.25, -0.1, -1.34)]))
    assert not result.success and result.kind == ''
    assert 'obstacle 1 (x -250..-100 mm' in result.message and 'at the goal' in result.message
    time.sleep(0.3)
    assert len(client.received['trajectory']) == before


def test_goal_threshold_overrides_the_default(client):
    goal = PlanTransport.Goal(obstacles=[obstacle(0.0, 0.2, LOW_TOP)],
                              clearance_threshold=0.1)
    result, _ = client.plan(goal)
    assert result.trajectory.clearance_threshold == pytest.approx(0.1)
    assert 'd*_min = 100.0 mm' in result.message and result.clearance_source == 'explicit (goal)'
    # A margin wider than the gap to the fabric at rest is no refusal (the scene check at rest
    # uses the perception tolerance, issue 14): no candidate keeps it, so the fallback decides.
    result, _ = client.plan(PlanTransport.Goal(obstacles=[obstacle(0.0, 0.2, LOW_TOP)],
                                               clearance_threshold=0.5))
    assert result.kind in ('naive', 'none') and 'refused' not in result.message


def test_service_predictor_mode(client):
    from obb_fabric_msgs.srv import PredictFabricMotion

    from obb_fabric.obb import obb_from_msg, obb_to_msg
    from obb_fabric_predictor.baselines import RigidPredictor

    rigid, calls = RigidPredictor(), []

    def predict(request, response):
        calls.append(len(request.future_endpoint))
        pv = [[e.position.x, e.position.y, e.position.z, e.velocity.x, e.velocity.y,
               e.velocity.z] for e in (*request.observed_endpoint, *request.future_endpoint)]
        observed = len(request.observed)
        states = rigid.rollout([obb_from_msg(b) for b in request.observed], pv[:observed],
                               [pv[observed:]])[0]
        response.predicted.boxes = [obb_to_msg(s, e.header.stamp) for s, e in
                                    zip(states, request.future_endpoint, strict=True)]
        response.success = True
        return response

    client.node.create_service(PredictFabricMotion, 'test_predict', predict)
    process = subprocess.Popen(
        [sys.executable, '-m', 'obb_fabric_planner.transport_planner_node', '--ros-args',
         '-r', '__node:=service_planner', '-p', 'predictor_mode:=service',
         '-p', 'service_name:=test_predict', '-p', 'action_name:=plan_by_service',
         '-p', 'search:=paper', '-p', 'early_stop:=false',
         '-p', 'trajectory_topic:=/service_planner/trajectory'], env=dict(os.environ),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        action = ActionClient(client.node, PlanTransport, 'plan_by_service')
        assert action.wait_for_server(timeout_sec=60)
        time.sleep(1.0)
        goal = PlanTransport.Goal(obstacles=[obstacle(0.0, 0.2, LOW_TOP)])
        result, _ = send_goal(action, goal)
        assert result.success, result.message
        # Per goal sent: the 25 candidates, then the naive path (a longer horizon).
        assert len(calls) % 26 == 0 and len(calls) > 0 and len(set(calls[:25])) == 1
        assert calls[25] > calls[0]
    finally:
        print(stop(process))


def test_observed_boxes_seed_the_prediction(client):
    from obb_fabric_msgs.msg import EndpointState, FabricObb

    from obb_fabric.cell_geometry import AT_REST, START
    from obb_fabric.obb import obb_corners_3d, obb_to_msg

    # The observed fabric hangs 0.1 m shorter than the at-rest box: the straight path clears.
    box = AT_REST.copy()
    box[:3] += START
    box[2] += 0.05
    box[3] -= 0.1
    boxes = client.node.create_publisher(FabricObb, '/fabric/obb', 10)
    endpoints = client.node.create_publisher(EndpointState, '/robot/endpoint', 10)
    time.sleep(0.5)
    endpoint = EndpointState()
    endpoint.position.x, endpoint.position.y, endpoint.position.z = (float(v) for v in START)
    endpoints.publish(endpoint)
    boxes.publish(obb_to_msg(box, client.node.get_clock().now().to_msg()))
    time.sleep(0.5)
    goal = PlanTransport.Goal(obstacles=[obstacle(0.0, 0.2, LOW_TOP)])
    result, feedback = client.plan(goal)
    assert 'observed' in feedback[0].feedback.stage
    # early stop (the default): the shortest chunk (batch_size 5) is all safe, nothing else
    assert result.success and result.candidates_safe == 5
    assert result.trajectory.path_length == pytest.approx(0.6)
    lowest = obb_corners_3d(box)[:, 2].min()
    assert result.trajectory.predicted_min_distance == pytest.approx(lowest - LOW_TOP, abs=1e-6)


def test_3d_goal_plans_over_a_box_of_control_points(client):
    from geometry_msgs.msg import Point

    box = obstacle(0.0, 0.2, LOW_TOP)
    box.min_corner = Point(x=0.0, y=0.3, z=LOW_TOP - 0.5)
    box.max_corner = Point(x=0.2, y=0.6, z=LOW_TOP)
    goal = PlanTransport.Goal(start=Point(x=0.35, y=0.35, z=-1.0),
                              goal=Point(x=-0.25, y=0.45, z=-1.0), obstacles=[box])
    result, _ = client.plan(goal)
    assert result.success, result.message
    assert result.candidates_total == 5 * 3 * 5          # x, y (0.35 .. 0.45), z
    plan = result.trajectory
    assert plan.positions[0].y == pytest.approx(0.35)
    assert plan.positions[-1].y == pytest.approx(0.45)
    assert plan.predicted_min_distance > plan.clearance_threshold
