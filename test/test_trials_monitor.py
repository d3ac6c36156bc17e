"""The twin's monitored executions (obb_fabric_app.monitored_trial) and their scenario keys.

Issue 15's disturbances: a gust, a fabric other than the planned one, an obstacle seen late.
"""

import numpy as np
import pytest

from obb_fabric.cell_geometry import GOAL, START
from obb_fabric.trajectory import TransportTrajectory
from obb_fabric_app.monitored_trial import Disturbance, monitor_summary, run_monitored
from obb_fabric_app.trials import Scenario, case_obstacles
from obb_fabric_planner.monitor import STOP, Monitor, MonitorSettings
from obb_fabric_predictor.baselines import RigidPredictor
from obb_fabric_sim.cell import run_trial
from obb_fabric_sim.disturbances import Gust

PLAN = TransportTrajectory(START, [0.0, START[1], -0.97], GOAL)


def test_scenario_keys_build_the_disturbance(tmp_path):
    path = tmp_path / 's.yaml'
    path.write_text('cases: [case2]\nmonitor: true\nexecuted_fabric: B\n'
                    'gust: {speed: 0.6, time: 0.2, rise: 0.1, direction: [-1, 0, 0]}\n'
                    "late_obstacles: ['-0.12,-0.02,-1.36']\nlate_obstacle_time: 0.4\n")
    scenario = Scenario.load(path)
    d = scenario.disturbance
    assert scenario.monitor and d.active and d.fabric == 'B' and d.late_time == 0.4
    assert d.gust == Gust(0.6, 0.2, 0.1, (-1, 0, 0))
    np.testing.assert_allclose(d.gust(0.35), [-0.6, 0, 0])
    assert [o.x_max for o in d.late_obstacles] == [-0.02]
    path.write_text('cases: [case2]\ngust: {speed: 0.6, when: 0.2}\n')
    with pytest.raises(ValueError, match='gust'):
        Scenario.load(path)
    assert not Scenario().disturbance.active


def test_open_loop_is_the_twins_own_trial_and_a_gust_changes_it():
    # The wiring, on the cheaper cloth model 'v1' (CI's budget).
    cases = case_obstacles('case2')
    trial = run_trial(PLAN, cases, seed=5, render=False, camera=None, physics='v1')
    same = run_monitored(PLAN, cases, 5, 'A', [], physics='v1')
    assert same.min_distance == pytest.approx(trial.min_distance, abs=1e-12)
    assert same.contact == trial.contact and same.reached_goal and not same.decisions
    gusty = run_monitored(PLAN, cases, 5, 'A', [], disturbance=Disturbance(gust=Gust(0.6, 0.2)),
                          physics='v1')
    assert abs(gusty.min_distance - same.min_distance) > 1e-3
    # a monitor that never acts renders and decides on every frame, and changes nothing:
    # execute_pair copies such an execution as its open-loop twin
    watched = run_monitored(PLAN, cases, 5, 'A', [], monitor=Monitor(
        RigidPredictor(), MonitorSettings(margin=-1.0)), physics='v1')
    assert watched.frames_decided > 10 and not any(
        d['action'] != 'continue' for d in watched.decisions)
    assert watched.min_distance == pytest.approx(same.min_distance, abs=1e-12)
    assert watched.contact == same.contact
    assert watched.path_length == same.path_length


def test_the_monitor_sees_a_late_obstacle_and_acts_before_the_contact():
    # On the cloth model 'v1': there the late obstacle is in the open-loop path; 'v2''s fabric A
    # swings over it (31.5 mm clear), and the test is about the monitor's decisions.
    late = Disturbance(late_obstacles=tuple(case_obstacles('-0.12,-0.02,-1.36')), late_time=0.4)
    blind = run_monitored(PLAN, [], 5, 'A', [], disturbance=late, physics='v1')
    assert blind.contact
    # the rigid baseline: the fabric moved with the clamp, no lift clears it, a stop does
    seen = run_monitored(PLAN, [], 5, 'A', [], monitor=Monitor(RigidPredictor()),
                         disturbance=late, physics='v1')
    assert seen.decisions and all(d['time'] >= 0.4 for d in seen.decisions)
    assert seen.decisions[0]['action'] == STOP and not seen.reached_goal
    assert not seen.contact and seen.min_distance > 0.05
    rows = [dict(blind.row(), case='c'), dict(seen.row(), case='c')]
    open_loop, monitored = monitor_summary(rows)
    assert (open_loop['collisions'], monitored['collisions']) == (1, 0)
    assert monitored['stops'] == 1 and monitored['false_stops'] == 0
    assert monitored['interventions'] == 1 and open_loop['interventions'] == 0
