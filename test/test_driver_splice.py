"""Splicing a tail or a stop into a running stream (obb_fabric_driver.splice) on fake_rc8.

Over real sockets: the controller sees one continuous stream within its limits.
"""

import threading

import numpy as np
import pytest
from wait_helpers import wait_until

from obb_fabric.cell_geometry import GOAL, START
from obb_fabric.trajectory import TransportTrajectory
from obb_fabric_app.bringup import SIM_OVERRIDES
from obb_fabric_driver.bridge_params import SPLICE_REQUEST_CYCLES, BridgeParams
from obb_fabric_driver.fake_rc8 import FakeRc8
from obb_fabric_driver.splice import StreamSplicer, hermite_state
from obb_fabric_driver.streaming import DensoSession, SessionConfig, run_trajectory
from obb_fabric_driver.trajectory_check import (
    MotionLimits,
    make_trajectory,
    plan_stream,
    resample,
)
from obb_fabric_planner.monitor import LiftTail
from obb_fabric_planner.monitor_params import MonitorParams

LIMITS = MotionLimits()
CYCLE = 0.008
PLAN = TransportTrajectory(START, [0.05, START[1], -0.96], GOAL)
EMPTY_CYCLES, CYCLE_TIMEOUT = 10, 0.3   # the shared test machine stalls (test_driver_streaming)


def _samples(motion, begin=0.0, rate=125.0):
    """Return a motion's samples from `begin` [s] as a checked Trajectory (t from 0)."""
    times = np.append(np.arange(begin, motion.duration, 1.0 / rate), motion.duration)
    return make_trajectory(times - begin, *motion.sample(times))


def test_hermite_state_reproduces_a_quintic_plan():
    traj = _samples(PLAN)
    for t in (0.0, 0.3111, 0.7, 1.2345):
        for got, want in zip(hermite_state(traj, t), PLAN.sample(np.array([t])), strict=True):
            np.testing.assert_allclose(got, want[0], atol=1e-9)


@pytest.fixture()
def fake():
    with FakeRc8(port=0, max_empty_cycles=EMPTY_CYCLES) as server:
        yield server


def _run(fake, traj, splicer, **config):
    config = SessionConfig(connection=f'tcp:127.0.0.1:{fake.port}', timeout_s=1.0,
                           cycle_timeout_s=CYCLE_TIMEOUT, **config)
    out = {}

    def body():
        with DensoSession(config) as session:
            out['result'] = run_trajectory(session, traj, LIMITS, splicer=splicer)
    thread = threading.Thread(target=body)
    thread.start()
    return thread, out


def _wait_moving(fake, poses=30, timeout=10.0):
    assert wait_until(lambda: fake.moves >= poses, timeout, period=0.002)


def _assert_continuous(poses_m):
    """Speeds and accelerations of the commanded stream, as the controller sees them."""
    velocity = np.diff(poses_m, axis=0) / CYCLE
    accel = np.linalg.norm(np.diff(velocity, axis=0), axis=1) / CYCLE
    assert np.linalg.norm(velocity, axis=1).max() <= LIMITS.max_speed
    assert accel.max() <= LIMITS.max_accel
    return accel


def test_a_lift_tail_spliced_into_the_running_stream_reaches_the_controller(fake):
    np.testing.assert_allclose(fake.commanded_endpoint(), START, atol=1e-6)
    splicer = StreamSplicer(LIMITS, CYCLE)
    thread, out = _run(fake, _samples(PLAN), splicer)
    _wait_moving(fake)
    splice_time = fake.moves * CYCLE + 0.1
    tail = LiftTail(PLAN, splice_time, 0.06, 0.3, 0.6)
    answer = splicer.request_tail(splice_time, _samples(tail, splice_time))
    thread.join(10.0)
    assert answer.accepted, answer.message
    result = out['result']
    assert result.success, result.reason
    _, poses = fake.pose_log()
    poses_m = poses[:, :3] / 1000
    # one stream: the plan up to the splice cycle, then the tail, then the goal held
    cycle = int(round(answer.splice_time / CYCLE))
    times = np.arange(len(poses_m) - 3) * CYCLE
    expected = np.where((times < answer.splice_time)[:, None],
                        PLAN.sample(times)[0], tail.sample(times)[0])
    np.testing.assert_allclose(poses_m[:-3], expected, atol=2e-6)
    assert len(poses_m) == len(resample(_samples(tail), CYCLE)) + 3
    assert poses_m[:, 2].max() > PLAN.control[2] + 0.05   # it did lift
    np.testing.assert_allclose(poses_m[-1], GOAL, atol=1e-9)
    _assert_continuous(poses_m)
    assert cycle > 30 and fake.error_code == 0


def test_a_stop_brings_the_arm_to_rest_on_the_path_within_the_limits(fake):
    splicer = StreamSplicer(LIMITS, CYCLE)
    thread, out = _run(fake, _samples(PLAN), splicer)
    _wait_moving(fake, 40)
    answer = splicer.request_stop(fake.moves * CYCLE + 0.05, 4.0)
    thread.join(10.0)
    assert answer.accepted, answer.message
    assert out['result'].success and fake.error_code == 0
    _, poses = fake.pose_log()
    poses_m = poses[:, :3] / 1000
    accel = _assert_continuous(poses_m)
    assert accel[int(answer.splice_time / CYCLE) + 2:].max() < 4.0 + 1.0
    assert np.linalg.norm(poses_m[-1] - GOAL) > 0.1              # stopped short of the goal
    assert np.linalg.norm(poses_m[-1] - poses_m[-4]) == 0.0      # at rest


def test_bad_splices_are_refused_and_the_stream_goes_on(fake):
    splicer = StreamSplicer(LIMITS, CYCLE)
    assert 'nothing is streaming' in splicer.request_stop(0.5, 4.0).message
    thread, out = _run(fake, _samples(PLAN), splicer)
    _wait_moving(fake, 40)
    now = fake.moves * CYCLE
    past = splicer.request_tail(now - 0.1, _samples(LiftTail(PLAN, now - 0.1, 0.05, 0.3, 0.6),
                                                    now - 0.1))
    assert not past.accepted and 'future' in past.message
    later = now + 0.2
    jump = _samples(LiftTail(PLAN, later - 0.05, 0.05, 0.3, 0.6), later)   # 50 ms off
    refused = splicer.request_tail(later, jump)
    assert not refused.accepted and 'not continuous' in refused.message
    steep = _samples(LiftTail(PLAN, later, 0.1, 0.05, 0.6), later)   # 0.1 m in 50 ms
    refused = splicer.request_tail(later, steep)
    assert not refused.accepted and 'exceeds' in refused.message
    thread.join(10.0)
    assert out['result'].success
    np.testing.assert_allclose(fake.pose_log()[1][-1, :3] / 1000, GOAL, atol=1e-9)


def test_a_buffered_stream_splices_after_its_queue(fake):
    """Buffered (a cell's default), the controller already holds `buffer_lead` poses.

    A splice only 3 cycles after the robot (enough when synchronous) is refused: those
    cycles are queued. One after the queue and the splicer's lead is taken, and the robot
    runs the plan, then the tail, as one stream.
    """
    lead = SessionConfig().buffer_lead
    splicer = StreamSplicer(LIMITS, CYCLE)
    thread, out = _run(fake, _samples(PLAN), splicer, stream_mode='buffered')
    assert wait_until(lambda: len(fake.pose_log()[0]) >= 30, 10.0, period=0.002)
    robot = len(fake.pose_log()[0]) * CYCLE       # the cycles the robot has run
    near = robot + (splicer.min_lead_cycles + 1) * CYCLE
    refused = splicer.request_tail(near, _samples(LiftTail(PLAN, near, 0.06, 0.3, 0.6), near))
    assert not refused.accepted and 'future' in refused.message
    splice_time = len(fake.pose_log()[0]) * CYCLE + (lead + splicer.min_lead_cycles + 8) * CYCLE
    tail = LiftTail(PLAN, splice_time, 0.06, 0.3, 0.6)
    answer = splicer.request_tail(splice_time, _samples(tail, splice_time))
    thread.join(10.0)
    assert answer.accepted, answer.message
    assert out['result'].success, out['result'].reason
    poses_m = fake.pose_log()[1][:, :3] / 1000
    times = np.arange(len(poses_m) - 3) * CYCLE
    expected = np.where((times < answer.splice_time)[:, None],
                        PLAN.sample(times)[0], tail.sample(times)[0])
    np.testing.assert_allclose(poses_m[:-3], expected, atol=2e-6)
    _assert_continuous(poses_m)
    assert fake.error_code == 0


@pytest.mark.parametrize('mode', ['buffered', 'sync'])
def test_a_splice_the_monitor_s_margin_ahead_of_the_arm_is_taken_by_the_bridge(mode):
    """The monitor's splice_margin is the bridge's (one rule: BridgeParams.splice_margin).

    When the request leaves, the arm is at cycle `arm`; it reaches the streaming loop
    SPLICE_REQUEST_CYCLES later, when the loop's next pose is ahead of the arm by the poses
    sent and not yet run (buffered: buffer_lead + 1; sync: 1). A splice point splice_margin
    after the arm is taken there, one cycle earlier is refused.
    """
    bridge = BridgeParams(stream_mode=mode)
    margin = bridge.splice_margin()
    if mode == 'buffered':   # a cell's bridge: the monitor's default
        assert MonitorParams().splice_margin == margin
    else:                    # the twin's synchronous bridge: bringup's override
        assert f'motion_monitor:splice_margin:={margin}' in SIM_OVERRIDES
    traj = _samples(PLAN)
    stream = plan_stream(traj, START, LIMITS, CYCLE)
    arm = 40
    queued = bridge.buffer_lead + 1 if mode == 'buffered' else 1
    at_loop = arm + queued + SPLICE_REQUEST_CYCLES
    for lead, accepted in ((margin, True), (margin - CYCLE, False)):
        splicer = StreamSplicer(LIMITS, CYCLE, bridge.settle_cycles, bridge.splice_lead_cycles)
        splicer.begin(traj, stream)
        splicer.poll(at_loop, stream)
        done = threading.Event()

        def loop(splicer=splicer, done=done):
            while not done.wait(0.001):
                splicer.poll(at_loop, stream)
        thread = threading.Thread(target=loop)
        thread.start()
        when = arm * CYCLE + lead
        answer = splicer.request_tail(when, _samples(LiftTail(PLAN, when, 0.06, 0.3, 0.6), when))
        done.set()
        thread.join()
        assert answer.accepted == accepted, (lead, answer.message)
