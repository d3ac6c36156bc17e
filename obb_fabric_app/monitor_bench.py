"""`obb-fabric bench monitor`: a decision's latency, camera frame to a tail at the bridge.

The twin executes a planned transport (Table III case 3, fabric B, heavier than planned: the
monitor has something to correct) and renders every camera frame. For each frame during the
motion, timed on the wall clock from the frame being available (its stamp) until the bridge has
taken the tail into its running stream:
1. perception: the fabric box of the frame (`fabric_obb`, the obstacle cut out);
2. the decision on the last L boxes (`Monitor.decide`: the rest of the plan, the replanned
   tails and the stops, one batched rollout);
3. the bridge: the tail that the decision chose, or else its best alternative (so that every
   frame pays for one), sampled at the 8 ms cycle, validated and spliced into a running
   stream (`splice.StreamSplicer`, polled every 8 ms by a thread as the streaming loop does).
   The loop is a cell's bridge (`BridgeParams()`, buffered): its next pose to send is ahead
   of the arm by the queued poses, the arm runs on the wall clock from the frame's stamp,
   and a splice point nearer than `splice_margin` to the arm when the request leaves is moved
   there, as the motion_monitor node does; a refusal is printed.
The baseline, in the same run on the same frames: step 2 replaced by a full replan, the scene
search of the planner (`search.plan`, 25+ candidates in coarse-to-fine levels) from the same
last L boxes. torch runs on `threads` threads, the model's layers in `precision`; the load
average is printed beside the times.
"""

import threading
import time

import numpy as np

from obb_fabric.cell_geometry import GOAL, START
from obb_fabric_app.monitored_trial import _corners
from obb_fabric_app.trials import observe_at_rest
from obb_fabric_driver.bridge_params import BridgeParams
from obb_fabric_driver.splice import StreamSplicer
from obb_fabric_driver.trajectory_check import make_trajectory, plan_stream
from obb_fabric_perception.fabric_obb import fabric_obb
from obb_fabric_planner.monitor import CONTINUE, Monitor, MonitorSettings, tail_samples
from obb_fabric_planner.planner import PlannerSettings
from obb_fabric_planner.risk import resolve_margin
from obb_fabric_planner.search import plan
from obb_fabric_predictor.registry import load_model
from obb_fabric_sim.cell import SimCell
from obb_fabric_sim.scene import parse_obstacle

#: The target: one camera period at 13 Hz [s] (issue 15).
TARGET = 0.077


def _frames(trajectory, case, fabric: str, seed: int):
    """Render the twin along `trajectory`: [(time from the motion's start [s], cloud, p, v)]."""
    cell = SimCell(fabric, [case], seed, endpoint=START)
    period, rest = 1.0 / cell.camera.model.rate, 0.5
    out = []
    for k in range(1, int((rest + trajectory.duration) / period) + 1):
        t = k * period
        p, v, _ = (np.asarray(x).reshape(-1, 3)[0]
                   for x in trajectory.sample(np.array([t - rest])))
        cell.step_to(t, p)
        out.append((t - rest, cell.render_cloud(), p, v))
    return out


class _Loop:
    """A stand-in for the bridge's streaming loop: polls a StreamSplicer every 8 ms.

    arm(): where the arm is on the stream's clock [s]; the next pose to send is `queued`
    cycles ahead of it (a buffered bridge's queue and the pose in flight).
    """

    def __init__(self, splicer, stream, arm, queued: int):
        self.splicer, self.stream, self.arm, self.queued = splicer, stream, arm, queued
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.wait(self.splicer.cycle_s):
            k = int(np.ceil(self.arm() / self.splicer.cycle_s)) + self.queued
            self.splicer.poll(k, self.stream)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self.thread.join()


def run(model: str = '', threads: int = 1, seed: int = 7, precision: str = 'bfloat16',
        say=print) -> int:
    """Run the benchmark and print the table; returns 0 when the target is met."""
    import torch
    torch.set_num_threads(threads)
    from obb_fabric_perception.offline import default_camera_pose

    predictor, name = load_model(model, precision=precision)
    margin, _ = resolve_margin(name, 'calibrated', 0.0156)
    case = parse_obstacle('case3')
    observed_s, observed_pv, obstacles = observe_at_rest([case], 'A', seed)
    planned = plan(predictor, START, GOAL, obstacles, (observed_s, observed_pv),
                   PlannerSettings(clearance_threshold=margin))
    motion = planned.trajectory
    say(f'plan: {planned.kind}, path {planned.path_length * 1000:.1f} mm; rendering the '
        f'execution with fabric B (heavier than planned) ...')
    frames = _frames(motion, case, 'B', seed)
    pose = default_camera_pose()
    boxes = [_corners(o) for o in obstacles]
    monitor = Monitor(predictor, MonitorSettings(margin=margin))
    bridge = BridgeParams()
    limits, cycle = bridge.motion_limits(), bridge.cycle_period
    queued = bridge.poses_ahead()
    running = make_trajectory(*tail_samples(motion, 0.0, cycle))
    stream = plan_stream(running, START, limits, cycle)
    rows = {'monitor': [], 'full replan': []}
    stages = {'perception': [], 'decision': [], 'bridge': []}
    actions, moved, ahead = [], 0, []
    window_s, window_pv = [], []
    load = [float(x) for x in open('/proc/loadavg').read().split()[:3]]
    for t, cloud, p, v in frames:
        began = stamp = time.perf_counter()
        result = fabric_obb(cloud, pose, p, obstacles=boxes)
        perceived = time.perf_counter() - began
        if result.state is None:
            continue
        window_s.append(result.state)
        window_pv.append(np.concatenate([p, v]))
        if t < 0 or len(window_s) < monitor.predictor.window \
                or t + monitor.settings.lead_time >= motion.duration - 0.1:
            continue   # frames with a tail still to splice (not the last 0.1 s)
        obs_s, obs_pv = np.array(window_s[-5:]), np.array(window_pv[-5:])
        began = time.perf_counter()
        decision = monitor.decide(motion, t, obs_s, obs_pv, obstacles)
        tail = decision.motion if decision.action != CONTINUE else _best_alternative(
            monitor, motion, t, decision)
        decided = time.perf_counter() - began
        splicer = StreamSplicer(limits, cycle, bridge.settle_cycles, bridge.splice_lead_cycles)
        splicer.begin(running, stream)

        def arm(t=t, stamp=stamp):   # where the arm is: it ran on since the frame
            return t + time.perf_counter() - stamp
        with _Loop(splicer, stream, arm, queued):
            began = time.perf_counter()
            splice_time = decision.splice_time if decision.action != CONTINUE else \
                t + monitor.settings.lead_time
            earliest = arm() + bridge.splice_margin()   # as motion_monitor._send
            if splice_time < earliest:
                splice_time, tail, moved = earliest, tail.moved(earliest), moved + 1
            answer = splicer.request_tail(splice_time, make_trajectory(
                *tail_samples(tail, splice_time, cycle)))
            bridged = time.perf_counter() - began
        ahead.append(splice_time - t)
        if not answer.accepted:
            say(f'  frame {t:.3f} s: the bridge refused the tail: {answer.message}')
        rows['monitor'].append(perceived + decided + bridged)
        for key, value in zip(stages, (perceived, decided, bridged), strict=True):
            stages[key].append(value)
        actions.append(decision.action)
        began = time.perf_counter()
        plan(predictor, START, GOAL, obstacles, (obs_s, obs_pv),
             PlannerSettings(clearance_threshold=margin))
        rows['full replan'].append(perceived + time.perf_counter() - began + bridged)
    after = [float(x) for x in open('/proc/loadavg').read().split()[:3]]
    say(f'{len(rows["monitor"])} frames during the motion, torch threads {threads}, '
        f'{precision}, load '
        f'average {load[0]:.2f} before, {after[0]:.2f} after ({name})')
    say(f'decisions: {", ".join(f"{a} {actions.count(a)}" for a in sorted(set(actions)))}')
    say(f'bridge {bridge.stream_mode}, {queued} poses ahead of the arm: the splice point '
        f'{np.median(ahead) * 1000:.0f} ms (median) after the frame, moved later (splice_margin '
        f'{bridge.splice_margin() * 1000:.0f} ms) in {moved} of {len(ahead)} frames')
    say(f"{'frame -> tail at the bridge':32s} {'median':>8s} {'p90':>8s} {'max':>8s} [ms]")
    for label, values in rows.items():
        v = np.asarray(values) * 1000
        say(f'{label:32s} {np.median(v):8.1f} {np.percentile(v, 90):8.1f} {v.max():8.1f}')
    say('monitor stages, median [ms]: ' + ', '.join(
        f'{key} {np.median(v) * 1000:.1f}' for key, v in stages.items()))
    median = float(np.median(rows['monitor']))
    ratio = float(np.median(rows['full replan'])) / median
    met = median <= TARGET
    say(f'monitor median {median * 1000:.1f} ms, {ratio:.1f} x faster than the full replan; '
        f'target <= {TARGET * 1000:.0f} ms: {"met" if met else "NOT met"}')
    return 0 if met else 1


def _best_alternative(monitor, motion, t, decision):
    """Return the alternative the decision weighed best (a tail is always spliced)."""
    alternatives = monitor.alternatives(motion, t + monitor.settings.lead_time)
    best = int(np.argmax([d for _, d in decision.alternatives[1:]]))
    return alternatives[best]
