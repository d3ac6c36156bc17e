"""The whole handshake and 8 ms streaming against fake_rc8 over real sockets, and every fault.

Each fault test ends with the robot stopped (its commanded pose no longer changes, slave mode
left or the controller in error) and the bridge's result saying why.
"""

import threading
import time

import numpy as np
import pytest

from obb_fabric_driver import bcap_protocol as bp
from obb_fabric_driver import vs087_kinematics as kin
from obb_fabric_driver.demo_trajectory import rest_to_rest
from obb_fabric_driver.fake_rc8 import FakeRc8
from obb_fabric_driver.streaming import DensoSession, SessionConfig, run_trajectory
from obb_fabric_driver.trajectory_check import MotionLimits

LIMITS = MotionLimits()
OFFSET = np.array([-0.08, 0.0, 0.04])
# The 2 shared CPUs of the test machine stall processes for tens of ms under load: the fake
# tolerates 10 empty cycles (80 ms) and the bridge waits 0.3 s for a reply. The benchmark and
# a real RC8 are strict.
EMPTY_CYCLES = 10
CYCLE_TIMEOUT = 0.3


@pytest.fixture()
def fake():
    with FakeRc8(port=0, max_empty_cycles=EMPTY_CYCLES) as server:
        yield server


def stream(fake, protocol='tcp', duration=1.0, goal=None, config=None, **kw):
    start = fake.commanded_endpoint()
    traj = rest_to_rest(start, start + OFFSET if goal is None else goal, duration)
    config = SessionConfig(connection=f'{protocol}:127.0.0.1:{fake.port}', timeout_s=1.0,
                           cycle_timeout_s=CYCLE_TIMEOUT, **(config or {}))
    with DensoSession(config) as session:
        return run_trajectory(session, traj, LIMITS, **kw)


def assert_stopped(fake):
    before = fake.commanded_endpoint()
    time.sleep(0.05)
    np.testing.assert_array_equal(fake.commanded_endpoint(), before)
    assert fake.slave_mode == 0 or fake.error_code != 0


@pytest.mark.parametrize('protocol', ['tcp', 'udp'])
def test_streamed_poses_are_the_plan(fake, protocol):
    start = fake.commanded_endpoint()
    result = stream(fake, protocol)
    assert result.success, result.reason
    times, poses = fake.pose_log()
    assert len(poses) == result.poses_sent == len(result.planned) == 129
    np.testing.assert_allclose(poses[:, :3] / 1000, result.planned, atol=1e-9)
    np.testing.assert_array_equal(poses[:, 3:], np.tile([180.0, 0, 0, 5], (len(poses), 1)))
    np.testing.assert_allclose(result.planned[0], start, atol=1e-12)
    np.testing.assert_allclose(fake.commanded_endpoint(), start + OFFSET, atol=1e-12)
    np.testing.assert_allclose(np.array(result.received)[:, :3], poses[:, :3])
    assert np.median(np.diff(times)) == pytest.approx(0.008, abs=1e-6)
    assert not fake.arm_taken and fake.slave_mode == 0 and fake.error_code == 0
    assert fake.controller.handle_count() == 0


def test_a_trajectory_outside_the_workspace_is_rejected_before_the_first_pose(fake):
    start = fake.commanded_endpoint()
    result = stream(fake, goal=start + [0, 0, 0.4])
    assert not result.success and not result.faulted
    assert 'outside the workspace' in result.reason
    assert fake.moves == 0 and not fake.arm_taken and fake.pose_log()[0].size == 0


def test_dry_run_validates_and_sends_nothing(fake):
    result = stream(fake, dry_run=True)
    assert result.success and 'dry run' in result.reason and result.poses_sent == 0
    assert fake.moves == 0 and not fake.arm_taken


def test_controller_killed_mid_stream(fake):
    fake.inject('kill', after_moves=40)
    result = stream(fake)
    assert result.faulted and 'link to the controller lost' in result.reason
    assert result.poses_sent == 40
    assert any('link lost' in e for e in result.leave_errors)
    assert_stopped(fake)
    assert fake.error_code == bp.E_BUF_EMPTY  # the controller stopped the starving robot


def test_garbage_before_replies_is_skipped_and_the_stream_completes(fake):
    fake.inject('garbage', after_moves=30, count=3)
    result = stream(fake)
    assert result.success, result.reason
    np.testing.assert_allclose(fake.pose_log()[1][:, :3] / 1000, result.planned, atol=1e-9)
    assert_stopped(fake)


def test_garbage_instead_of_a_reply_is_a_timeout(fake):
    fake.inject('garbage_only', after_moves=30)
    result = stream(fake)
    assert not result.success and result.reason.startswith('timeout')
    assert result.poses_sent == 30
    assert 'buffer is empty' in result.controller_error
    assert not fake.arm_taken
    assert_stopped(fake)


def test_an_error_reply_to_slvmove(fake):
    fake.inject('error', after_moves=25, hresult=0x83204071)
    result = stream(fake)
    assert result.faulted and not result.success and '0x83204071' in result.reason
    assert result.controller_error.startswith('0x83204071')
    assert fake.moves == 26 and result.poses_sent == 25
    assert not fake.arm_taken
    assert_stopped(fake)


def test_slow_replies_time_out_and_the_bridge_still_leaves_slave_mode(fake):
    fake.inject('slow', after_moves=20, delay_s=0.6)
    result = stream(fake)
    assert not result.success and result.reason.startswith('timeout')
    assert result.leave_errors == []  # E_BUSY_PROC while the slow call ran, then accepted
    assert 'buffer is empty' in result.controller_error
    assert fake.slave_mode == 0 and not fake.arm_taken
    assert_stopped(fake)


@pytest.mark.parametrize('count, success', [(2, True), (5, False)])
def test_buffer_full_is_retried_a_few_times_then_stops(fake, count, success):
    fake.inject('buf_full', after_moves=50, count=count)
    result = stream(fake, config={'max_buf_full_retries': 3})
    assert result.success is success, result.reason
    if success:
        np.testing.assert_allclose(fake.pose_log()[1][:, :3] / 1000, result.planned, atol=1e-9)
    else:
        assert 'E_BUF_FULL' in result.reason and result.poses_sent == 50
    assert_stopped(fake)


def test_cancel_stops_along_the_path_within_the_deceleration_limit(fake):
    cancel_at = 60

    def on_cycle(k, *_):
        nonlocal cancel_at
        cancel_at -= 1

    result = stream(fake, should_cancel=lambda: cancel_at <= 0, on_cycle=on_cycle)
    assert not result.success and not result.faulted
    assert result.reason.startswith('cancelled')
    _, poses = fake.pose_log()
    assert 60 < len(poses) < len(result.planned)
    velocity = np.diff(poses[:, :3] / 1000, axis=0) / 0.008
    accel = np.linalg.norm(np.diff(velocity, axis=0), axis=1) / 0.008
    assert accel[58:].max() <= LIMITS.max_accel * 1.2
    assert np.linalg.norm(velocity[-1]) == 0.0 and fake.error_code == 0
    assert_stopped(fake)


def stream_on_owner_clock(fake, before_cycle):
    """Stream 0.5 s while a thread runs the fake's cycles, calling before_cycle() before each."""
    running = True

    def clock():
        k = 0
        while running:
            before_cycle()
            k += 1
            fake.run_cycle(k * 0.008)

    thread = threading.Thread(target=clock, daemon=True)
    thread.start()
    try:
        return stream(fake, duration=0.5)
    finally:
        running = False
        thread.join()


def test_an_externally_clocked_fake_follows_its_owner_clock():
    # The digital twin runs the controller cycle on its simulation clock.
    seen = []
    with FakeRc8(port=0, self_paced=False, max_empty_cycles=EMPTY_CYCLES,
                 on_pose=lambda t, p: seen.append((t, p))) as fake:
        result = stream_on_owner_clock(fake, lambda: time.sleep(0.01))  # slower than real time
    assert result.success, result.reason
    cycles = np.diff([t for t, _ in seen]) / 0.008  # poses only on the owner's cycles
    np.testing.assert_allclose(cycles, np.round(cycles), atol=1e-9)
    assert np.median(np.round(cycles)) == 1
    np.testing.assert_allclose(seen[-1][1], result.planned[-1], atol=1e-12)


def test_a_lockstep_owner_never_starves_a_strict_controller():
    # The twin waits for each pose before its cycle: even a clock far faster than the client
    # (no sleep at all) gives a strict controller (no empty cycle tolerated) a pose every cycle.
    with FakeRc8(port=0, self_paced=False, max_empty_cycles=0) as fake:
        waits = []
        result = stream_on_owner_clock(fake, lambda: waits.append(fake.wait_for_sync_pose(1.0)))
        assert result.success, result.reason
        assert fake.missed_cycles == 0 and fake.error_code == 0
        steps = np.round(np.diff(result.controller_times) / 0.008)
        assert set(steps) == {1.0}                     # one pose per simulated cycle
        assert all(waits)                              # outside slave mode it never waits


def test_controller_timestamps_are_unwrapped_across_the_i4_wrap(fake):
    fake.controller._tick = 2**31 // 8000 - 20  # 20 cycles before the I4 microsecond stamp wraps
    result = stream(fake, duration=0.5)
    assert result.success, result.reason
    steps = np.round(np.diff(result.controller_times) / 0.008)
    assert steps.min() >= 1 and np.median(steps) == 1


def test_a_separate_udp_streaming_connection_beside_the_tcp_command_one(fake):
    seen = []
    result = stream(fake, config={'stream_connection': f'udp:127.0.0.1:{fake.port}'},
                    on_cycle=lambda *a: seen.append(fake.clients))
    assert result.success, result.reason
    assert set(seen) == {2}  # a TCP command and a UDP motion session, as DENSO's driver
    np.testing.assert_allclose(fake.pose_log()[1][:, :3] / 1000, result.planned, atol=1e-9)
    assert fake.controller.handle_count() == 0 and not fake.arm_taken


def test_joint_streaming_follows_the_plan_through_the_vs087_model(fake):
    result = stream(fake, config={'pose_type': 'J'})
    assert result.success, result.reason
    _, poses = fake.pose_log()
    np.testing.assert_allclose(poses[:, :3] / 1000, result.planned, atol=1e-9)
    down = kin.pose_from_p([0, 0, 0, 180.0, 0, 0])  # the orientation kept, via the joints
    assert max(kin.rotation_angle(kin.pose_from_p(p), down) for p in poses) < 1e-9
    assert set(poses[:, 6]) == {5.0}


def test_joint_streaming_rejects_an_unreachable_plan_before_any_motion(fake):
    start = fake.commanded_endpoint()
    with FakeRc8(port=0, workspace_min_m=(-2, -2, -3), workspace_max_m=(2, 2, 1)) as wide:
        result = stream(wide, goal=start + [0.0, 0.0, -0.5], duration=1.5,
                        config={'pose_type': 'J'})
        assert not result.success and 'rejected before any motion: pose' in result.reason
        assert wide.moves == 0 and not wide.arm_taken


def _stall_once(at, seconds):
    def on_cycle(k, *_):
        if k == at:
            time.sleep(seconds)  # the bridge's host holds it up for a few cycles
    return on_cycle


def test_a_late_bridge_aborts_a_strict_synchronous_stream_but_not_a_buffered_one():
    with FakeRc8(port=0, max_empty_cycles=0) as strict:
        late = stream(strict, on_cycle=_stall_once(40, 0.03))
        assert late.faulted and f'0x{bp.E_BUF_EMPTY:08X}' in late.controller_error
    with FakeRc8(port=0, max_empty_cycles=0) as strict:
        buffered = stream(strict, config={'stream_mode': 'buffered', 'buffer_lead': 8},
                          on_cycle=_stall_once(40, 0.03))
        assert buffered.success, buffered.reason + buffered.controller_error
        np.testing.assert_allclose(strict.pose_log()[1][:, :3] / 1000, buffered.planned,
                                   atol=1e-9)
        assert strict.error_code == 0 and strict.missed_cycles == 0
