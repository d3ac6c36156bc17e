"""The planner's action under bursts, cancels and bad goals, over DDS (planner in its own process).

A stand-in for the driver's `execute_trajectory` action (in the test process) executes slowly
and honours cancels, so that a cancel during execution can be watched arriving there.
"""

import math
import os
import subprocess
import sys
import threading
import time

import pytest
from test_planner_doubles import obstacle, rigid_low_top
from wait_helpers import future_result, wait_until

os.environ['ROS_DOMAIN_ID'] = '125'

import rclpy  # noqa: E402
from action_msgs.msg import GoalStatus  # noqa: E402
from obb_fabric_msgs.action import ExecuteTrajectory, PlanTransport  # noqa: E402
from obb_fabric_msgs.msg import ObstacleArray, PlannedTrajectory  # noqa: E402
from rclpy.action import ActionClient, ActionServer, CancelResponse  # noqa: E402
from rclpy.callback_groups import ReentrantCallbackGroup  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402

from obb_fabric.processes import stop_processes  # noqa: E402
from obb_fabric.qos import LATCHED_QOS  # noqa: E402

LOW_TOP = rigid_low_top()


def good_goal(**fields):
    return PlanTransport.Goal(obstacles=[obstacle(0.0, 0.2, LOW_TOP)], **fields)


class Cell:
    """Test node: the PlanTransport client, a slow ExecuteTrajectory server, the plan topic."""

    def __init__(self):
        self.node = rclpy.create_node('reliability_client')
        group = ReentrantCallbackGroup()
        self.action = ActionClient(self.node, PlanTransport, 'plan_transport',
                                   callback_group=group)
        self.executions, self.cancels = [], []
        ActionServer(self.node, ExecuteTrajectory, 'slow_execute', self._slow_execute,
                     cancel_callback=self._on_cancel, callback_group=group)
        self.trajectories = []
        self.node.create_subscription(PlannedTrajectory, '/planner/trajectory',
                                      self.trajectories.append, LATCHED_QOS)
        self.obstacles = self.node.create_publisher(ObstacleArray, '/obstacles', LATCHED_QOS)
        self.executor = MultiThreadedExecutor(num_threads=4)
        self.executor.add_node(self.node)
        threading.Thread(target=self.executor.spin, daemon=True).start()

    def _on_cancel(self, _):
        self.cancels.append(time.monotonic())
        return CancelResponse.ACCEPT

    def _slow_execute(self, handle):
        self.executions.append(time.monotonic())
        end = time.monotonic() + 20.0
        while time.monotonic() < end:
            if handle.is_cancel_requested:
                handle.canceled()
                return ExecuteTrajectory.Result(success=False, message='braked on cancel')
            time.sleep(0.02)
        handle.succeed()
        return ExecuteTrajectory.Result(success=True, message='done')

    def send(self, goal, timeout=30.0, feedback=None):
        """Return the goal handle (None: no answer within `timeout`)."""
        return future_result(self.action.send_goal_async(goal, feedback_callback=feedback), timeout)


@pytest.fixture(scope='module')
def cell(tmp_path_factory):
    log_path = tmp_path_factory.mktemp('planner') / 'planner.log'
    log_file = open(log_path, 'w')  # noqa: SIM115 (a pipe nobody reads would fill and block)
    process = subprocess.Popen(
        [sys.executable, '-m', 'obb_fabric_planner.transport_planner_node', '--ros-args',
         '-p', 'model:=rigid', '-p', 'batch_size:=1', '-p', 'search:=paper',
         '-p', 'execute_action:=slow_execute', '-p', 'max_queued_goals:=60'],
        stdout=log_file, stderr=subprocess.STDOUT, text=True)
    rclpy.init()
    test_cell = Cell()
    try:
        assert test_cell.action.wait_for_server(timeout_sec=60), 'planner did not come up'
        time.sleep(1.0)
        handle = None
        for _ in range(3):   # the very first request right after discovery may be lost
            handle = test_cell.send(good_goal(), timeout=10.0)
            if handle is not None:
                break
        assert handle is not None and future_result(handle.get_result_async(), 60).result.success
        yield test_cell
    finally:
        test_cell.executor.shutdown()
        test_cell.node.destroy_node()
        rclpy.shutdown()
        stop_processes([process])
        log_file.close()
        print(log_path.read_text()[-5000:])


def test_a_burst_of_50_goals_loses_none(cell):
    futures = [cell.action.send_goal_async(good_goal()) for _ in range(50)]
    handles = [future_result(f, 30.0) for f in futures]
    assert all(h is not None for h in handles), \
        f'{sum(h is None for h in handles)} of 50 goals got no answer within 30 s'
    assert all(h.accepted for h in handles)
    results = [future_result(h.get_result_async(), 300.0) for h in handles]
    assert all(r is not None for r in results)
    assert all(r.status == GoalStatus.STATUS_SUCCEEDED and r.result.success for r in results)


@pytest.mark.parametrize('bad', ['nan', 'inverted', 'inf_start'])
def test_a_malformed_goal_is_rejected_and_does_not_poison_the_next(cell, bad):
    goal = good_goal()
    if bad == 'nan':
        goal.obstacles[0].x_max = math.nan
    elif bad == 'inverted':
        goal.obstacles[0].x_min, goal.obstacles[0].x_max = 0.2, 0.0
    else:
        goal.start.x = math.inf
    handle = cell.send(goal, timeout=10.0)
    assert handle is not None and not handle.accepted
    handle = cell.send(good_goal(), timeout=10.0)
    assert handle.accepted and future_result(handle.get_result_async(), 60).result.success


def test_a_malformed_latched_obstacle_is_dropped_on_arrival(cell):
    cell.obstacles.publish(ObstacleArray(obstacles=[obstacle(0.0, 0.2, LOW_TOP)]))
    time.sleep(0.5)
    bad = obstacle(0.2, 0.0, math.nan)
    cell.obstacles.publish(ObstacleArray(obstacles=[bad]))
    time.sleep(0.5)
    handle = cell.send(PlanTransport.Goal(), timeout=10.0)   # obstacles from the topic
    result = future_result(handle.get_result_async(), 60).result
    assert result.success, result.message


@pytest.mark.parametrize('where', [{'start': (-5.0, 0.45, -1.0)}, {'goal': (-0.25, 0.45, 2.0)}])
def test_a_goal_outside_the_workspace_is_refused_and_nothing_published(cell, where):
    time.sleep(0.5)
    before = len(cell.trajectories)
    goal = good_goal()
    goal.start.x, goal.start.y, goal.start.z = (0.35, 0.45, -1.0)
    goal.goal.x, goal.goal.y, goal.goal.z = (-0.25, 0.45, -1.0)
    for name, (x, y, z) in where.items():
        point = getattr(goal, name)
        point.x, point.y, point.z = x, y, z
    handle = cell.send(goal, timeout=10.0)
    outcome = future_result(handle.get_result_async(), 60)
    assert outcome.status == GoalStatus.STATUS_ABORTED
    assert "outside the bridge's workspace" in outcome.result.message
    time.sleep(0.5)
    assert len(cell.trajectories) == before


def test_cancel_during_planning(cell):
    feedback = []
    handle = cell.send(good_goal(), feedback=feedback.append)
    assert handle.accepted
    assert wait_until(lambda: any(f.feedback.stage == 'predicting' for f in feedback), 30.0,
                      period=0.005), 'no feedback'
    response = future_result(handle.cancel_goal_async(), 10.0)
    assert response is not None and len(response.goals_canceling) == 1
    outcome = future_result(handle.get_result_async(), 30)
    assert outcome.status == GoalStatus.STATUS_CANCELED, outcome.result.message
    assert 'cancelled during planning' in outcome.result.message


def test_cancel_during_execution_reaches_the_driver(cell):
    handle = cell.send(good_goal(execute=True))
    assert handle.accepted
    count = len(cell.executions)
    assert wait_until(lambda: len(cell.executions) > count, 60.0), \
        'the plan never reached the driver'
    time.sleep(0.3)
    future_result(handle.cancel_goal_async(), 10.0)
    outcome = future_result(handle.get_result_async(), 30)
    assert outcome.status == GoalStatus.STATUS_CANCELED, outcome.result.message
    assert 'cancelled during execution' in outcome.result.message
    assert 'braked on cancel' in outcome.result.message and cell.cancels
