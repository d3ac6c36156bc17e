"""The motion monitor (obb_fabric_planner.monitor): tails, stops and decisions, no ROS graph."""

import numpy as np
import pytest

from obb_fabric.cell_geometry import GOAL, START
from obb_fabric.clearance import BoxObstacle
from obb_fabric.trajectory import LiftMoveLower, TransportTrajectory
from obb_fabric_planner.monitor import (
    CONTINUE,
    REPLAN,
    STOP,
    BlendTail,
    LiftTail,
    Monitor,
    MonitorSettings,
    SampledMotion,
    StopTail,
    path_length,
    plan_of,
    plan_time,
    tail_samples,
)
from obb_fabric_predictor.baselines import RigidPredictor, at_rest_observation

PLAN = TransportTrajectory(START, [0.05, START[1], -0.96], GOAL)


def _state(motion, t):
    return [np.asarray(x).reshape(-1, 3)[0] for x in motion.sample(np.array([t]))]


HIGHER = TransportTrajectory(START, [0.05, START[1], -0.92], GOAL)


@pytest.mark.parametrize('tail', [LiftTail(PLAN, 0.4, 0.06, 0.3, 0.6), StopTail(PLAN, 0.4, 0.4),
                                  BlendTail(PLAN, HIGHER, 0.4, 0.25, 0.04)])
def test_tails_continue_the_motion_in_position_velocity_and_acceleration(tail):
    before = np.linspace(0.0, 0.4, 50)
    for a, b in zip(tail.sample(before), PLAN.sample(before), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    for eps in (1e-4, 1e-3):  # just after the splice point: no jump in p, v or a
        for a, b in zip(_state(tail, 0.4 + eps), _state(PLAN, 0.4 + eps), strict=True):
            assert np.linalg.norm(a - b) < 200 * eps
    p, v, a = _state(tail, tail.duration + 0.1)
    assert np.linalg.norm(v) < 1e-9 and np.linalg.norm(a) < 1e-9


def test_tail_derivatives_match_finite_differences():
    for tail in (LiftTail(PLAN, 0.3, 0.08, 0.3, 0.5), StopTail(PLAN, 0.5, 0.3),
                 BlendTail(PLAN, HIGHER, 0.4, 0.25, 0.04)):
        t = np.linspace(0.0, tail.duration, 4001)
        p, v, a = tail.sample(t)
        dt = t[1] - t[0]
        np.testing.assert_allclose(np.gradient(p, dt, axis=0)[2:-2], v[2:-2], atol=2e-3)
        np.testing.assert_allclose(np.gradient(v, dt, axis=0)[2:-2], a[2:-2], atol=0.1)


def test_lift_tail_ends_at_the_goal_and_stop_on_the_path():
    lift = LiftTail(PLAN, 0.3, 0.05, 0.3, 0.6)
    np.testing.assert_allclose(_state(lift, lift.duration)[0], GOAL, atol=1e-12)
    assert max(lift.sample(np.linspace(0, lift.duration, 500))[0][:, 2]) > PLAN.control[2] + 0.04
    assert path_length(lift) > PLAN.path_length() + 0.05  # at least the lowering
    assert path_length(PLAN) == pytest.approx(PLAN.path_length(), abs=1e-4)
    stop = StopTail(PLAN, 0.5, 0.4)
    np.testing.assert_allclose(_state(stop, 2.0)[0], _state(PLAN, 0.7)[0], atol=1e-12)
    # the peak deceleration is about 1.9 |v| / stop time
    speed = np.linalg.norm(_state(PLAN, 0.5)[1])
    peak = np.abs(stop.sample(np.linspace(0.5, 0.9, 400))[2]).max()
    assert peak < 1.9 * speed / 0.4 + np.abs(PLAN.sample(np.linspace(0, 1.5, 400))[2]).max()


def _observed_at(motion, t):
    """Return a rigidly hanging fabric's last box and endpoint state at time t of a motion."""
    s, pv = at_rest_observation(START)
    p, v, _ = _state(motion, t)
    s = s.copy()
    s[:, :3] += p - START
    pv = np.tile(np.concatenate([p, v]), (len(s), 1))
    return s, pv


def test_monitor_goes_on_when_clear_and_lifts_before_a_predicted_contact():
    monitor = Monitor(RigidPredictor(), MonitorSettings(margin=0.0156))
    s, pv = _observed_at(PLAN, 0.2)
    lowest = (s[-1, 2] - 0.5 * s[-1, 3])  # bottom of the rigid box (theta = pi/2)
    clear = BoxObstacle(-0.05, 0.05, lowest - 0.2)
    decision = monitor.decide(PLAN, 0.2, s, pv, [clear])
    assert decision.action == CONTINUE and decision.motion is PLAN
    assert decision.d_min > 0.15
    # an obstacle whose top the rigid fabric under the plan grazes: a lift clears it
    bottom_at_x = lowest + (PLAN.control[2] - START[2])
    low = BoxObstacle(-0.05, 0.05, bottom_at_x + 0.005)
    decision = monitor.decide(PLAN, 0.2, s, pv, [low])
    assert decision.d_min < 0.0156
    assert decision.action == REPLAN and isinstance(decision.motion, BlendTail)
    assert decision.chosen_d_min >= 0.0156
    # the least extra lift predicted safe (rigid: d_min rises one for one with the lift)
    safe = [lift for lift, (_, d) in zip(monitor.settings.lifts, decision.alternatives[1:4],
                                         strict=True) if d >= 0.0156]
    assert decision.motion.lift == min(safe) < max(monitor.settings.lifts)
    assert plan_of(decision.motion) is PLAN
    # the same decision when every tail is rolled out (the rigid predictor follows any motion)
    rolled = Monitor(RigidPredictor(), MonitorSettings(margin=0.0156, tail_prediction='rollout'))
    again = rolled.decide(PLAN, 0.2, s, pv, [low])
    np.testing.assert_allclose([d for _, d in again.alternatives],
                               [d for _, d in decision.alternatives], atol=1e-9)
    assert decision.splice_time == pytest.approx(0.2 + monitor.settings.lead_time)
    assert len(decision.alternatives) == 1 + 3 + 2


def test_monitor_goes_on_within_the_tolerance_below_the_margin():
    # a rigid fabric whose plan clears an obstacle by 12 mm: between margin - tolerance
    # (15.6 - 6 mm) and the margin it goes on; with no tolerance it lifts
    s, pv = _observed_at(PLAN, 0.2)
    strict = Monitor(RigidPredictor(), MonitorSettings(margin=0.0156, tolerance=0.0))
    probe = strict.decide(PLAN, 0.2, s, pv, [BoxObstacle(-0.05, 0.05, -1.4)]).d_min
    top = -1.4 + probe - 0.012   # the obstacle's top 12 mm below the rigid fabric's path
    obstacle = BoxObstacle(-0.05, 0.05, top)
    banded = Monitor(RigidPredictor(), MonitorSettings(margin=0.0156, tolerance=0.006))
    decision = banded.decide(PLAN, 0.2, s, pv, [obstacle])
    assert 0.0096 < decision.d_min < 0.0156
    assert decision.action == CONTINUE and decision.motion is PLAN
    assert strict.decide(PLAN, 0.2, s, pv, [obstacle]).action == REPLAN
    # below the band it acts, and the tail it takes is predicted >= the margin itself
    deeper = BoxObstacle(-0.05, 0.05, top + 0.007)
    decision = banded.decide(PLAN, 0.2, s, pv, [deeper])
    assert decision.action == REPLAN and decision.chosen_d_min >= 0.0156
    with pytest.raises(ValueError, match='tolerance'):
        MonitorSettings(tolerance=-0.001)
    # no tail predicted safe and going on predicted clear (inside the margin, not touching):
    # a tail that is still inside the margin is not worth its detour
    small = Monitor(RigidPredictor(), MonitorSettings(margin=0.0156, lifts=(0.005,)))
    decision = small.decide(PLAN, 0.2, s, pv, [deeper])
    assert 0 < decision.d_min < 0.0096 and decision.action == CONTINUE
    lifted = decision.alternatives[1][1]   # clearly better than going on, still inside
    assert decision.d_min + small.settings.min_gain < lifted < 0.0156


def test_monitor_stops_when_no_tail_is_safe():
    # a wall too high to lift over, ahead of the fabric: only stopping keeps clear of it
    monitor = Monitor(RigidPredictor(), MonitorSettings(margin=0.0156, lifts=(0.03,)))
    s, pv = _observed_at(PLAN, 0.2)
    wall = BoxObstacle(-0.1, 0.0, -0.75)
    decision = monitor.decide(PLAN, 0.2, s, pv, [wall])
    assert decision.action == STOP and isinstance(decision.motion, StopTail)
    assert decision.chosen_d_min > decision.d_min


def test_the_naive_path_gets_a_lift_and_a_blend_ends_on_its_target():
    naive = LiftMoveLower([START, START + [0, 0, 0.1], GOAL + [0, 0, 0.1], GOAL])
    monitor = Monitor(RigidPredictor())
    tails = monitor.alternatives(naive, 1.0)
    assert [type(t) for t in tails] == [LiftTail] * 3 + [StopTail] * 2
    blend = BlendTail(PLAN, HIGHER, 0.4, 0.25, 0.04)
    late = np.linspace(0.7, 1.5, 20)
    np.testing.assert_allclose(blend.sample(late)[0], HIGHER.sample(late)[0], atol=1e-12)


def test_settings_are_checked():
    with pytest.raises(ValueError, match='lead_time'):
        MonitorSettings(lead_time=0.0)
    with pytest.raises(ValueError, match='lifts'):
        MonitorSettings(lifts=(-0.01,))


def test_a_plan_from_its_samples_and_where_along_it_the_arm_is():
    times, p, v, a = tail_samples(PLAN, 0.0, 0.008)
    assert times[-1] == pytest.approx(PLAN.duration) and np.all(np.diff(times) > 0)
    sampled = SampledMotion(times, p, v, a)
    t = np.linspace(0.0, PLAN.duration, 97)
    np.testing.assert_allclose(sampled.sample(t)[0], PLAN.sample(t)[0], atol=1e-4)
    np.testing.assert_allclose(sampled.sample(t)[1][1:-1], PLAN.sample(t)[1][1:-1], atol=0.02)
    for when in (0.1, 0.6, 1.3):
        assert plan_time(PLAN, _state(PLAN, when)[0]) == pytest.approx(when, abs=0.004)
    assert plan_time(PLAN, START) == 0.0
    tail_t, tail_p, _, _ = tail_samples(LiftTail(PLAN, 0.4, 0.05, 0.3, 0.6), 0.4, 0.008)
    assert tail_t[0] == 0.0 and np.linalg.norm(tail_p[0] - _state(PLAN, 0.4)[0]) < 1e-12


def test_the_node_parameters_and_their_yaml_file():
    import dataclasses

    import yaml

    from obb_fabric.paths import config_dir
    from obb_fabric_planner.monitor_params import MonitorParams
    values = yaml.safe_load((config_dir() / 'motion_monitor.yaml').read_text())[
        'motion_monitor']['ros__parameters']
    fields = {f.name: f.default for f in dataclasses.fields(MonitorParams)}
    assert set(values) == set(fields)
    for name, default in fields.items():
        assert (tuple(values[name]) if isinstance(values[name], list) else values[name]) \
            == default, name
    assert MonitorParams().settings(0.02) == MonitorSettings(margin=0.02)
    with pytest.raises(ValueError, match='margin'):
        MonitorParams(margin='wide')
