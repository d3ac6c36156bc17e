"""Executions in the digital twin with the motion monitor in the loop (issue 15), no rclpy.

`run_monitored` executes a planned motion in the twin as `obb_fabric_sim.cell.run_trial` does
(rest, motion, settle; the endpoint at 125 Hz), optionally under a `Disturbance` (a gust, a
fabric other than the planned one, an obstacle seen late). With a `Monitor` it closes the loop
as the graph does: every camera frame is rendered and turned into a fabric box by the
perception code (`fabric_obb`, the obstacles cut out), and during the motion the monitor
decides on the last L boxes and endpoint states; a tail or stop it chooses replaces the rest of
the motion from its splice point (continuous in p, v, a, so the twin's endpoint follows one
continuous command, as the bridge's splice gives the RC8). The decision itself takes no twin
time: its latency is the bench's (`obb-fabric bench monitor`), and the splice point lies
`MonitorSettings.lead_time` after the frame. Without a monitor nothing is rendered, and the
physics is the same draw (the camera has its own random stream), so one seed run with and
without the monitor is the same trial until the first intervention.
"""

import dataclasses

import numpy as np

from obb_fabric.clearance import BoxObstacle
from obb_fabric_perception.fabric_obb import fabric_obb
from obb_fabric_planner.monitor import CONTINUE, STOP, Monitor, path_length
from obb_fabric_predictor.registry import load_predictor
from obb_fabric_sim.cell import DEFAULT_CAMERA, SimCell
from obb_fabric_sim.scene import obstacle_box

#: Observed boxes the monitor needs (the predictor's window L).
WINDOW = 5
#: A 2D obstacle's y extent when its box is handed to perception as corners [m].
_Y_FAR = 10.0


@dataclasses.dataclass(frozen=True)
class Disturbance:
    """What differs from the plan during an execution.

    gust: an obb_fabric_sim.disturbances.Gust (times: seconds since the motion's start) or
    None; fabric: the fabric executed ('' = the planned one); late_obstacles: ObstacleCases in
    the cell that the plan did not know; late_time [s since the motion's start]: when the
    monitor learns them (the obstacle detector sees them).
    """

    gust: object = None
    fabric: str = ''
    late_obstacles: tuple = ()
    late_time: float = 0.0

    @property
    def active(self) -> bool:
        """Whether anything differs from the plan."""
        return self.gust is not None or bool(self.fabric) or bool(self.late_obstacles)


@dataclasses.dataclass
class MonitoredResult:
    """One execution in the twin, with or without the monitor.

    contact and min_distance [m]: the physics' ground truth; reached_goal: not stopped;
    time_to_goal [s] from the motion's start (nan when stopped); path_length [m] of the
    endpoint path executed; decisions: every action other than going on, as dicts;
    decision_times [s]: wall time of each decision; predicted: (frame time [s], predicted
    d_min [m] of the running motion) of every decision. `decisions` also holds the frames that
    went on with a predicted d_min below the margin (nothing predicted better).
    """

    seed: int
    monitored: bool
    contact: bool
    min_distance: float
    reached_goal: bool
    time_to_goal: float
    path_length: float
    decisions: list
    decision_times: list
    frames_decided: int
    predicted: list

    def row(self) -> dict:
        """Return the JSON-ready summary of the execution."""
        out = dataclasses.asdict(self)
        out['actions'] = [d['action'] for d in self.decisions]
        return out


def _corners(obstacle) -> tuple:
    """Return (min_corner, max_corner) of a BoxObstacle, 2D y limits made finite [m]."""
    y0, y1 = max(obstacle.y_min, -_Y_FAR), min(obstacle.y_max, _Y_FAR)
    return (np.array([obstacle.x_min, y0, obstacle.bottom]),
            np.array([obstacle.x_max, y1, obstacle.z_max]))


def run_monitored(motion, cases, seed: int, fabric: str, known_obstacles, *, monitor=None,
                  disturbance: Disturbance = Disturbance(), rest: float = 0.5,
                  settle: float = 0.5, endpoint_rate: float = 125.0,
                  physics=None) -> MonitoredResult:
    """Execute `motion` (from rest at START) in the twin, with `monitor` in the loop if given.

    cases: the ObstacleCases in the cell (the disturbance's late ones are added);
    known_obstacles: the BoxObstacles the plan was made with (the monitor's, and cut out of
    the fabric's region by perception); fabric: the planned fabric.
    """
    from obb_fabric_perception.offline import default_camera_pose

    late = [obstacle_box(c) for c in disturbance.late_obstacles]
    late_known = [BoxObstacle.from_corners(b.min_corner, b.max_corner) for b in late]
    cell = SimCell(disturbance.fabric or fabric, list(cases) + list(disturbance.late_obstacles),
                   seed, camera=DEFAULT_CAMERA if monitor is not None else None,
                   endpoint=motion.sample(np.zeros(1))[0][0], physics=physics)
    if disturbance.gust is not None:
        gust = disturbance.gust
        cell.gust = lambda t: gust(t - rest)
    pose = default_camera_pose()
    period = 1.0 / DEFAULT_CAMERA.rate
    states, pvs, decisions, decision_times, predicted = [], [], [], [], []
    stopped = False
    k_endpoint, k_frame = 1, 0
    while True:
        end = rest + motion.duration + settle
        t_endpoint, t_frame = k_endpoint / endpoint_rate, k_frame * period
        t = min(t_endpoint, t_frame)
        if t > end + 1e-9:
            break
        p, v, _ = (np.asarray(x).reshape(-1, 3)[0] for x in motion.sample(np.array([t - rest])))
        cell.step_to(t, p)
        if t_endpoint <= t_frame:
            k_endpoint += 1
            continue
        k_frame += 1
        if monitor is None:
            continue
        known = list(known_obstacles) + (late_known if t - rest >= disturbance.late_time
                                         else [])
        result = fabric_obb(cell.render_cloud(), pose, p,
                            obstacles=[_corners(o) for o in known])
        if result.state is None:  # the frame gives no box: the window starts again
            states, pvs = [], []
            continue
        states.append(result.state)
        pvs.append(np.concatenate([p, v]))
        running = 0.0 <= t - rest < motion.duration
        if not running or len(states) < WINDOW or stopped:
            continue
        decision = monitor.decide(motion, t - rest, np.array(states[-WINDOW:]),
                                  np.array(pvs[-WINDOW:]), known)
        decision_times.append(decision.compute_time)
        predicted.append((decision.time, decision.d_min))
        if decision.action != CONTINUE or decision.d_min < monitor.settings.margin:
            decisions.append({'time': decision.time, 'action': decision.action,
                              'd_min': decision.d_min, 'chosen_d_min': decision.chosen_d_min,
                              'reason': decision.reason})
        if decision.action != CONTINUE:
            motion = decision.motion
            stopped = decision.action == STOP
    reached = not stopped
    return MonitoredResult(
        seed=int(seed), monitored=monitor is not None, contact=bool(cell.contact_seen),
        min_distance=float(cell.min_distance_seen), reached_goal=reached,
        time_to_goal=float(motion.duration) if reached else float('nan'),
        path_length=path_length(motion), decisions=decisions, decision_times=decision_times,
        frames_decided=len(predicted), predicted=predicted)


_PREDICTORS = {}


def execute_pair(args) -> list:
    """Execute one seed open loop and, with `monitored`, with the monitor (a pool job).

    args: (motion, cases, seed, fabric, known_obstacles, disturbance, predictor spec,
    precision, MonitorSettings, monitored). Returns the MonitoredResult rows, open loop
    first. The predictor is loaded once per worker process, with one torch thread. A monitored
    execution that never changed the motion is the open-loop one (the same physics draw, the
    camera's own random stream), so the open-loop row is then its copy, not executed again
    (test_trials_monitor checks they agree).
    """
    (motion, cases, seed, fabric, known, disturbance, spec, precision, settings,
     monitored) = args
    if not monitored:
        return [run_monitored(motion, cases, seed, fabric, known, disturbance=disturbance).row()]
    if (spec, precision) not in _PREDICTORS:
        import torch
        torch.set_num_threads(1)
        _PREDICTORS[spec, precision] = load_predictor(spec, precision=precision)
    monitor = Monitor(_PREDICTORS[spec, precision], settings)
    watched = run_monitored(motion, cases, seed, fabric, known, monitor=monitor,
                            disturbance=disturbance)
    if any(d['action'] != CONTINUE for d in watched.decisions):
        blind = run_monitored(motion, cases, seed, fabric, known, disturbance=disturbance)
    else:
        blind = dataclasses.replace(watched, monitored=False, decisions=[], decision_times=[],
                                    frames_decided=0, predicted=[])
    return [blind.row(), watched.row()]


def monitor_summary(rows) -> list:
    """Per arm (open loop, monitored): executions, collisions, interventions, paths, times.

    rows: MonitoredResult rows (with 'case'). A false stop is a stop in an execution whose
    open-loop twin (same case and seed) had no contact; `changed` counts monitored
    executions whose path differs from the open-loop one by more than 1 mm.
    """
    open_loop = {(r['case'], r['seed']): r for r in rows if not r['monitored']}
    out = []
    for monitored in (False, True):
        mine = [r for r in rows if r['monitored'] == monitored]
        if not mine:
            continue
        acted = [r for r in mine if 'replan' in r['actions'] or 'stop' in r['actions']]
        stops = [r for r in mine if 'stop' in r['actions']]
        times = [t for r in mine for t in r['decision_times']]
        reached = [r['time_to_goal'] for r in mine if r['reached_goal']]
        twin = [open_loop.get((r['case'], r['seed'])) for r in mine]
        out.append({
            'monitor': monitored, 'executions': len(mine),
            'collisions': sum(r['contact'] for r in mine),
            'interventions': len(acted), 'replans': sum(r['actions'].count('replan')
                                                        for r in mine),
            'stops': len(stops),
            'false_stops': sum(1 for r, o in zip(mine, twin, strict=True)
                               if 'stop' in r['actions'] and o is not None and not o['contact']),
            'changed_paths': sum(1 for r, o in zip(mine, twin, strict=True) if o is not None
                                 and abs(r['path_length'] - o['path_length']) > 1e-3),
            'mean_path_length': float(np.mean([r['path_length'] for r in mine])),
            'reached_goal': len(reached),
            'mean_time_to_goal': float(np.mean(reached)) if reached else float('nan'),
            'min_observed_d_min': float(min(r['min_distance'] for r in mine)),
            'median_decision_s': float(np.median(times)) if times else float('nan')})
    return out
