"""Benchmark `obb-fabric bench driver`: streaming to the fake RC8 on loopback.

The fake controller runs in its own process (like a real controller, it shares no interpreter
lock with the bridge) and paces its control cycle either on absolute deadlines (the project's
`DeadlinePacer`) or with the naive `time.sleep(period)` per cycle (the baseline). The bridge
streams the same out-and-back trajectory to each in synchronous slave mode; the cycle period is
measured where the bridge sees it (between slvMove replies) and the missed cycles from the
controller's own timestamps (a gap of n cycles between two accepted poses = n - 1 missed).
A deadline-paced cycle that fires late is followed by a short one (it keeps the grid), so its
|period - cycle| counts each delay twice; the period's p1 shows those short cycles.
"""

import os
import subprocess
import sys
import time

import numpy as np

from obb_fabric.cell_geometry import START
from obb_fabric_driver.cycle_clock import make_realtime
from obb_fabric_driver.demo_trajectory import out_and_back
from obb_fabric_driver.streaming import DensoSession, SessionConfig, run_trajectory
from obb_fabric_driver.trajectory_check import MotionLimits

#: The bench trajectory turns this far from the start [m, base_link].
TURN_OFFSET = np.array([-0.4, 0.0, 0.06])


def start_fake(pacing: str, cycle_s: float, protocol: str,
               realtime: bool) -> tuple[subprocess.Popen, int]:
    """Start fake_rc8 in a subprocess on a free loopback port; -> (process, port)."""
    command = [sys.executable, '-m', 'obb_fabric_driver.fake_rc8', '--port', '0',
               '--pacing', pacing, '--cycle', str(cycle_s), '--max-empty-cycles', '1000000']
    command += ['--no-udp'] if protocol == 'tcp' else []
    command += ['--realtime'] if realtime else []
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                               text=True)
    line = process.stdout.readline()
    if 'listening on' not in line:
        process.kill()
        raise RuntimeError(f'fake_rc8 did not start: {line!r}')
    return process, int(line.rsplit(':', 1)[1])


def measure(pacing: str, seconds: float, cycle_s: float, protocol: str,
            realtime: bool = False) -> dict:
    """Stream `seconds` [s] to a fake paced by `pacing`; -> timing figures [s] and counts."""
    process, port = start_fake(pacing, cycle_s, protocol, realtime)
    try:
        config = SessionConfig(connection=f'{protocol}:127.0.0.1:{port}', cycle_s=cycle_s,
                               cycle_timeout_s=0.5)
        with DensoSession(config) as session:
            traj = out_and_back(START, START + TURN_OFFSET, seconds)
            wall = time.monotonic()
            result = run_trajectory(session, traj, MotionLimits())
            wall = time.monotonic() - wall
    finally:
        process.terminate()
        process.wait(timeout=5)
    if result.poses_sent < 2:
        raise RuntimeError(f'{pacing}: {result.reason}')
    periods = result.periods()
    turnarounds = result.turnarounds()
    # The fake's timestamps count real cycles: a gap of n between two poses = n - 1 missed.
    ticks = np.round(np.diff(result.controller_times) / cycle_s).astype(int)
    # Phase: how far each reply lies from its point on the controller's ideal 8 ms grid.
    phase = np.asarray(result.reply_times) - np.asarray(result.controller_times)
    phase = np.abs(phase - np.median(phase))
    return {
        'pacing': pacing, 'success': result.success, 'reason': result.reason,
        'poses': result.poses_sent, 'wall_s': wall,
        'p1': np.percentile(periods, 1), 'p50': np.percentile(periods, 50),
        'p99': np.percentile(periods, 99),
        'max': periods.max(), 'jitter_p99': np.percentile(np.abs(periods - cycle_s), 99),
        'phase_p99': np.percentile(phase, 99),
        'turn_p99': np.percentile(turnarounds, 99), 'turn_max': turnarounds.max(),
        'late': int(np.sum(periods > 1.5 * cycle_s)),
        'missed': int(np.sum(np.maximum(ticks - 1, 0))),
        'missed_at': [(int(k) + 1, int(ticks[k] - 1)) for k in np.flatnonzero(ticks > 1)],
    }


def report(row: dict, cycle_s: float) -> str:
    """One line of the benchmark table [ms]."""
    return (f"{row['pacing']:>9}  poses {row['poses']:5d} in {row['wall_s']:6.2f} s  "
            f"period p1 {row['p1'] * 1e3:6.3f}  p50 {row['p50'] * 1e3:6.3f}  "
            f"p99 {row['p99'] * 1e3:6.3f}  "
            f"max {row['max'] * 1e3:7.3f} ms  |period-{cycle_s * 1e3:g}| p99 "
            f"{row['jitter_p99'] * 1e3:6.3f} ms  phase p99 {row['phase_p99'] * 1e3:6.3f} ms  "
            f"late (>1.5 cycles) {row['late']:4d}  "
            f"missed cycles {row['missed']:4d}  bridge turnaround p99 "
            f"{row['turn_p99'] * 1e3:6.3f} max {row['turn_max'] * 1e3:6.3f} ms  {row['reason']}")


def run_bench(args) -> int:
    """Run the project's pacing and the naive baseline back to back; print both and ratios."""
    cycle_s = args.cycle
    realtime = args.realtime and make_realtime()
    if args.realtime and not realtime:
        print('SCHED_FIFO not permitted: measuring with normal priority')
    try:
        rows = [measure('deadline', args.seconds, cycle_s, args.transport, realtime),
                measure('sleep', args.baseline_seconds, cycle_s, args.transport, realtime)]
    except RuntimeError as exc:
        print(f'bench driver failed: {exc}')
        return 1
    print(f'bench driver: synchronous slave mode over {args.transport} loopback, '
          f'{cycle_s * 1e3:g} ms cycle, fake_rc8 in its own process'
          f'{", both SCHED_FIFO" if realtime else ", normal priority"}; '
          f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs')
    for row in rows:
        print(report(row, cycle_s))
        events = ', '.join(f'{n} before pose {k}' for k, n in row['missed_at'][:12])
        more = len(row['missed_at']) - 12
        print(f"           missed cycles: {events or 'none'}"
              + (f' and {more} more events' if more > 0 else ''))
    ours, naive = rows
    drift = (naive['p50'] - cycle_s) / max(abs(ours['p50'] - cycle_s), 1e-6)
    print(f"baseline / deadline: |period-{cycle_s * 1e3:g}| p99 "
          f"x{naive['jitter_p99'] / ours['jitter_p99']:.1f}, phase p99 "
          f"x{naive['phase_p99'] / ours['phase_p99']:.1f}, median period error x{drift:.1f}, "
          f"missed cycles {naive['missed']} vs {ours['missed']}")
    over = ours['p99'] - cycle_s

    def verdict(ok):
        return 'met' if ok else 'not met'
    print(f"target p99 jitter <= 1 ms: period p99 - {cycle_s * 1e3:g} ms = {over * 1e3:.3f} ms "
          f"({verdict(over <= 1e-3)}), |period-{cycle_s * 1e3:g}| p99 = "
          f"{ours['jitter_p99'] * 1e3:.3f} ms ({verdict(ours['jitter_p99'] <= 1e-3)}); "
          f"no missed cycle: {verdict(ours['missed'] == 0)}")
    return 0 if ours['success'] and naive['success'] else 1
