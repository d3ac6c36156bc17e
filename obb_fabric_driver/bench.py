"""Benchmark `obb-fabric bench driver`: streaming to the default, strict fake RC8 on loopback.

The fake controller runs in its own process (like a real controller it shares no interpreter
lock with the bridge) with its defaults: one empty cycle while the robot moves is fatal
(E_BUF_EMPTY), and the bridge keeps its default 50 ms reply limit. Its control cycle is paced
on absolute deadlines (the project's `DeadlinePacer`) or, as the baseline, with the naive
`time.sleep(period)` per cycle. Each row streams the same out-and-back trajectory `--streams`
times and reports every stream, aborted ones included: how many aborted and why, the cycle
period where the bridge sees it (between slvMove replies: p50/p99/max), |period - cycle| p99,
replies later than 1.5 cycles, and (synchronous rows) missed cycles from the controller's own
timestamps (a gap of n cycles between two accepted poses = n - 1 missed). The buffered row
streams with the bridge pacing itself and `buffer_lead` poses queued: its periods are the
bridge's own loop, and a cycle the controller finds empty aborts the stream. A deadline-paced
cycle that fires late is followed by a short one (it keeps the grid), so |period - cycle|
counts each delay twice; the period's p1 shows those short cycles. After an aborted stream
the robot is first brought back to the start (not measured).

`--soak S` streams back to back for S seconds (10 min by default) and reports the same
figures; `--fuzz N` sends N fuzzed inputs to the codec and to a fake (obb_fabric_driver.fuzz).
"""

import os
import re
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np

from obb_fabric.cell_geometry import START
from obb_fabric_driver.cycle_clock import make_realtime
from obb_fabric_driver.demo_trajectory import out_and_back, rest_to_rest
from obb_fabric_driver.fake_rc8 import FakeRc8
from obb_fabric_driver.fuzz import fuzz_codec, fuzz_packets, fuzz_server
from obb_fabric_driver.p_pose import position_m
from obb_fabric_driver.streaming import DensoSession, SessionConfig, run_trajectory
from obb_fabric_driver.trajectory_check import MotionLimits

#: The bench trajectory turns this far from the start [m, base_link].
TURN_OFFSET = np.array([-0.4, 0.0, 0.06])


def start_fake(pacing: str, cycle_s: float, protocol: str,
               realtime: bool) -> tuple[subprocess.Popen, int]:
    """Start the default (strict) fake_rc8 in a subprocess on a free port; -> (process, port)."""
    command = [sys.executable, '-m', 'obb_fabric_driver.fake_rc8', '--port', '0',
               '--pacing', pacing, '--cycle', str(cycle_s)]
    command += ['--no-udp'] if protocol == 'tcp' else []
    command += ['--realtime'] if realtime else []
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                               text=True)
    line = process.stdout.readline()
    if 'listening on' not in line:
        process.kill()
        raise RuntimeError(f'fake_rc8 did not start: {line!r}')
    return process, int(line.rsplit(':', 1)[1])


def _stop_fake(process: subprocess.Popen) -> int | None:
    """Stop the fake (SIGTERM); -> how often its own cycle ran late (None: not reported)."""
    process.terminate()
    try:
        out, _ = process.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        out, _ = process.communicate()
    found = re.search(r'ran late (\d+) times', out or '')
    return int(found.group(1)) if found else None


class Rejected(RuntimeError):
    """A bench stream was rejected before any motion (the options cannot be run)."""


def _back_to_start(session, limits, attempts: int = 10) -> None:
    """Bring the robot back to the start, buffered 9 cycles deep (not measured).

    The strict fake may abort this too on a loaded machine: retry.
    """
    measured = session.config
    session.config = replace(measured, stream_mode='buffered', buffer_lead=9)
    try:
        for _ in range(attempts):
            here = position_m(session.current_pose())
            if np.linalg.norm(here - START) <= 5e-4:
                return
            result = run_trajectory(session, rest_to_rest(here, START, 2.0), limits)
    finally:
        session.config = measured
    raise RuntimeError(f'could not return to the start: {result.reason}')


def measure(pacing: str, seconds: float, cycle_s: float, protocol: str, streams: int = 1,
            soak_s: float = 0.0, stream_mode: str = 'sync', realtime: bool = False,
            buffer_lead: int | None = None) -> dict:
    """Stream `streams` times (or for `soak_s` [s]) to a fake paced by `pacing`; -> figures.

    buffer_lead: poses the buffered bridge keeps queued (None: SessionConfig's default).
    """
    process, port = start_fake(pacing, cycle_s, protocol, realtime)
    limits = MotionLimits()
    periods, missed, late, aborts, poses, started = [], 0, 0, [], 0, time.monotonic()
    count = 0
    try:
        config = SessionConfig(connection=f'{protocol}:127.0.0.1:{port}', cycle_s=cycle_s,
                               stream_mode=stream_mode)
        if buffer_lead is not None:
            config = replace(config, buffer_lead=buffer_lead)
        with DensoSession(config) as session:
            while count < streams or time.monotonic() - started < soak_s:
                _back_to_start(session, limits)
                result = run_trajectory(session, out_and_back(START, START + TURN_OFFSET,
                                                              seconds), limits)
                if result.reason.startswith('rejected'):
                    raise Rejected(result.reason)
                count += 1
                poses += result.poses_sent
                if not result.success:
                    aborts.append(f'{result.reason} after {result.poses_sent} poses'
                                  f' ({result.controller_error or "no controller error"})')
                if result.poses_sent < 2:
                    continue
                step = result.periods()
                periods.append(step)
                late += int(np.sum(step > 1.5 * cycle_s))
                if stream_mode == 'sync':  # buffered replies come in bursts: no count
                    ticks = np.round(np.diff(result.controller_times) / cycle_s).astype(int)
                    missed += int(np.sum(np.maximum(ticks - 1, 0)))
    finally:
        fake_late = _stop_fake(process)
    periods = np.concatenate(periods) if periods else np.full(1, np.nan)
    return {
        'pacing': pacing, 'mode': stream_mode, 'lead': config.buffer_lead, 'streams': count,
        'aborted': len(aborts),
        'aborts': aborts, 'poses': poses, 'wall_s': time.monotonic() - started,
        'p1': np.percentile(periods, 1), 'p50': np.percentile(periods, 50),
        'p99': np.percentile(periods, 99), 'max': np.max(periods),
        'jitter_p99': np.percentile(np.abs(periods - cycle_s), 99), 'late': late,
        'missed': missed, 'fake_late': fake_late,
    }


def report(row: dict, cycle_s: float) -> str:
    """Two lines of the benchmark table [ms]: the figures, then why streams aborted."""
    line = (f"{row['pacing']:>8} {row['mode']:>8}  streams {row['streams']:3d}  aborted "
            f"{row['aborted']:3d}  poses {row['poses']:6d} in {row['wall_s']:7.1f} s  "
            f"period p1 {row['p1'] * 1e3:6.3f} p50 {row['p50'] * 1e3:6.3f} "
            f"p99 {row['p99'] * 1e3:6.3f} max {row['max'] * 1e3:7.3f} ms  "
            f"|period-{cycle_s * 1e3:g}| p99 {row['jitter_p99'] * 1e3:6.3f} ms  "
            f"late (>1.5 cycles) {row['late']:4d}  missed cycles "
            + (f"{row['missed']:5d}" if row['mode'] == 'sync' else
               f"n/a (buffered, {row['lead']} poses queued: a starved cycle is an abort)")
            + f"  the fake's own cycle late {row['fake_late']} times")
    reasons = '; '.join(row['aborts'][:3]) + (' ...' if len(row['aborts']) > 3 else '')
    return line + (f'\n{"":>18}aborted: {reasons}' if reasons else '')


def _header(args, realtime: bool) -> str:
    priority = 'SCHED_FIFO' if realtime else 'normal priority'
    return (f'bench driver: the default strict fake_rc8 (no empty cycle tolerated) in its own '
            f'process, {args.transport} loopback, {args.cycle * 1e3:g} ms cycle, 50 ms reply '
            f'limit, {priority}; load average {os.getloadavg()[0]:.2f} on '
            f'{os.cpu_count()} CPUs')


def run_bench(args) -> int:
    """Run the chosen benchmark; 0 when it ran (aborted streams are figures, not failures)."""
    if args.fuzz:
        return run_fuzz(args.fuzz)
    if args.wakeup:
        return run_wakeup(args.wakeup, args.realtime and make_realtime())
    cycle_s = args.cycle
    realtime = args.realtime and make_realtime()
    if args.realtime and not realtime:
        print('SCHED_FIFO not permitted: measuring with normal priority')
    try:
        if args.soak:
            rows = [measure('deadline', args.seconds, cycle_s, args.transport,
                            soak_s=args.soak, stream_mode=args.stream_mode, realtime=realtime,
                            buffer_lead=args.buffer_lead)]
        else:
            rows = [measure('deadline', args.seconds, cycle_s, args.transport, args.streams,
                            stream_mode=mode, realtime=realtime, buffer_lead=args.buffer_lead)
                    for mode in ('sync', 'buffered')]
            rows.append(measure('sleep', args.baseline_seconds, cycle_s, args.transport,
                                args.streams, realtime=realtime))
    except (Rejected, RuntimeError) as exc:
        print(f'bench driver failed: {exc}')
        return 1
    print(_header(args, realtime) + (f'; soak {args.soak:g} s' if args.soak else ''))
    for row in rows:
        print(report(row, cycle_s))
    ours = rows[0]
    if not args.soak:
        naive = rows[-1]
        print(f"baseline / deadline (sync): |period-{cycle_s * 1e3:g}| p99 "
              f"x{naive['jitter_p99'] / ours['jitter_p99']:.1f}, missed cycles "
              f"{naive['missed']} vs {ours['missed']}, aborted {naive['aborted']} vs "
              f"{ours['aborted']} of {ours['streams']}")
    over = ours['p99'] - cycle_s

    def verdict(ok):
        return 'met' if ok else 'not met'
    print(f"target p99 jitter <= 1 ms: period p99 - {cycle_s * 1e3:g} ms = {over * 1e3:.3f} ms "
          f"({verdict(over <= 1e-3)}); no abort: {verdict(ours['aborted'] == 0)}; no missed "
          f"cycle: {verdict(ours['missed'] == 0)} ({ours['mode']}, "
          f"{'SCHED_FIFO' if realtime else 'normal priority'})")
    return 0


def wakeup_lateness(seconds: float, period_s: float = 0.002) -> np.ndarray:
    """Sleep to absolute deadlines every `period_s` [s] for `seconds`; -> lateness [s] of each.

    What this machine grants a thread that only sleeps: the floor under any cycle loop.
    """
    late, deadline = [], time.perf_counter()
    end = deadline + seconds
    while deadline < end:
        deadline += period_s
        pause = deadline - time.perf_counter()
        if pause > 0:
            time.sleep(pause)
        late.append(time.perf_counter() - deadline)
    return np.asarray(late)


def run_wakeup(seconds: float, realtime: bool) -> int:
    """Print the wakeup lateness of a sleeping thread at the calling priority [ms]."""
    late = wakeup_lateness(seconds) * 1e3
    print(f"wakeup lateness, {'SCHED_FIFO' if realtime else 'normal priority'}, 2 ms deadlines "
          f"for {seconds:g} s, load average {os.getloadavg()[0]:.2f}: p50 "
          f"{np.percentile(late, 50):.3f} p99 {np.percentile(late, 99):.3f} max "
          f"{late.max():.2f} ms; later than one 8 ms cycle: {int(np.sum(late > 8))} of "
          f"{late.size}")
    return 0


def run_fuzz(count: int) -> int:
    """Fuzz the codec and a fake's server with `count` inputs each; print the counts."""
    rng = np.random.default_rng()
    started = time.monotonic()
    codec = fuzz_codec(fuzz_packets(rng, count))
    print(f'fuzz codec: {count} inputs in {time.monotonic() - started:.1f} s: {codec}')
    with FakeRc8(port=0, frame_timeout_s=0.05) as fake:
        ok = codec['crashes'] == 0
        for protocol, n in (('udp', count - count // 5), ('tcp', count // 5)):
            started = time.monotonic()
            counts = fuzz_server(fake.port, fuzz_packets(rng, n), protocol)
            print(f'fuzz server {protocol}: {n} inputs in {time.monotonic() - started:.1f} s: '
                  f'{counts}')
            ok &= counts['stalls'] == 0
        print(f'fuzz: malformed inputs answered {fake.malformed}; no crash and no stall: '
              f'{"yes" if ok else "NO"}')
    return 0 if ok else 1
