"""Closed-loop trials in the digital twin: the paper's protocol of section V-C3, no rclpy.

For each obstacle case (one obstacle or several): the twin's camera observes the cell at rest
(the fabric's last L OBBs and the obstacles, through the same perception code the nodes run);
the planner (obb_fabric_planner.search.plan, the scene search by default) picks the shortest
candidate whose predicted d_min exceeds d*_min, or the naive path when no candidate is safe
or it is shorter; that trajectory is executed N times in the twin with the hard-to-estimate
factors (airflow, fabric properties) drawn afresh; each trial's observed d_min is the true
mesh's smallest clearance, and contact is the physics' own contact test; the N executions
of a plan run as one batch of seeds per worker (execute_seeds). A margin is a number
[m], 'calibrated' (the default: the calibration file beside the model, obb_fabric_planner.risk;
the configured 15.6 mm with a warning when it has none) or 'auto': with `margins` = [0, 'auto'],
the first pass (d*_min = 0) gives the observed spread, and the second uses twice its largest
standard deviation, as the paper chose 15.6 mm. `collision_summary` gives, per margin, the
collision rate over all executions and its exact (Clopper-Pearson) 95% upper bound.
"""

import concurrent.futures
import dataclasses
import hashlib
import pathlib

import numpy as np
import yaml

from obb_fabric.cell_geometry import CLEARANCE_THRESHOLD, GOAL, START
from obb_fabric.clearance import BoxObstacle
from obb_fabric.paths import share_dir
from obb_fabric_app.monitored_trial import Disturbance, execute_pair, monitor_summary
from obb_fabric_perception.fabric_obb import fabric_obb
from obb_fabric_perception.obstacle import average_obstacles, detect_obstacles
from obb_fabric_planner.monitor import MonitorSettings
from obb_fabric_planner.planner import PlannerSettings
from obb_fabric_planner.risk import clopper_pearson_upper, resolve_margin
from obb_fabric_planner.scene_check import SceneError, check_obstacles
from obb_fabric_planner.search import plan
from obb_fabric_predictor.registry import is_named_predictor, load_predictor
from obb_fabric_sim.cell import SimCell, run_trial, run_trials
from obb_fabric_sim.cloth import physics_by_name
from obb_fabric_sim.disturbances import Gust
from obb_fabric_sim.scene import parse_obstacle

#: Camera frames observed at rest before planning (the model's window L).
OBSERVED_FRAMES = 5
#: Detections from the two survey positions closer than this are one obstacle [m].
SAME_OBSTACLE = 0.05


@dataclasses.dataclass(frozen=True)
class Scenario:
    """What `obb-fabric trials` runs; loaded from a YAML file (see config/scenarios/)."""

    #: Each case: a paper case name, 'XMIN,XMAX,ZMAX' [m], or a list of them (several
    #: obstacles in one scene).
    cases: tuple = ('case1', 'case2', 'case3', 'case4')
    fabric: str = 'A'
    predictor: str = 'models/obb_transformer.pt'
    #: Matrix products of a learned predictor: 'float32' or 'bfloat16'.
    precision: str = 'float32'
    trials: int = 20
    seed: int = 1000
    margins: tuple = ('calibrated',)
    #: The planner's search ('scene' or 'paper') and what it does with no safe candidate.
    search: str = 'scene'
    on_no_safe_candidate: str = 'naive'
    #: Issue 15: execute every seed also with the motion monitor (obb_fabric_planner.monitor)
    #: in the loop, beside the open-loop execution of the same seed.
    monitor: bool = False
    #: The monitor's margin [m], or 'plan': the margin the plan was made with.
    monitor_margin: object = 'plan'
    #: Disturbances the plan does not know (obb_fabric_app.monitored_trial.Disturbance):
    #: a gust {speed [m/s], time [s since the motion's start], rise [s], direction [x, y, z]};
    #: the fabric executed (A..D; '' = `fabric`, which the plan observed at rest); obstacles
    #: in the cell that the survey did not see (cases' syntax), which the monitor learns
    #: `late_obstacle_time` [s since the motion's start].
    gust: object = None
    executed_fabric: str = ''
    late_obstacles: tuple = ()
    late_obstacle_time: float = 0.0
    #: The twin's cloth model (obb_fabric_sim.cloth.PHYSICS; '' = its default).
    physics: str = ''

    @property
    def disturbance(self):
        """The scenario's monitored_trial.Disturbance."""
        gust = None
        if self.gust is not None:
            gust = Gust(**{k: tuple(v) if isinstance(v, list) else v
                           for k, v in dict(self.gust).items()})
        late = tuple(o for case in self.late_obstacles for o in case_obstacles(case))
        return Disturbance(gust, self.executed_fabric, late, float(self.late_obstacle_time))

    @classmethod
    def load(cls, path) -> 'Scenario':
        """Read a scenario YAML; unknown keys are an error naming them."""
        data = yaml.safe_load(pathlib.Path(path).read_text()) or {}
        unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f'{path}: unknown scenario keys {sorted(unknown)}')
        for key in ('cases', 'margins', 'late_obstacles'):
            if key in data:
                data[key] = tuple(tuple(v) if isinstance(v, list) else v for v in data[key])
        scenario = cls(**data)
        try:  # a malformed gust or late obstacle fails here
            scenario.disturbance.active  # noqa: B018
        except (TypeError, ValueError) as error:
            raise ValueError(f'{path}: gust or late_obstacles: {error}') from None
        return scenario


def case_obstacles(case) -> list:
    """Return the ObstacleCases of one scenario case: a name or 'XMIN,XMAX,ZMAX', or a list."""
    items = [case] if isinstance(case, str) else list(case)
    return [parse_obstacle(str(item)) for item in items]


def case_name(case) -> str:
    """Return the label of a case: its name, or the obstacles joined by ' + '."""
    return case if isinstance(case, str) else ' + '.join(map(str, case))


@dataclasses.dataclass
class CaseResult:
    """One obstacle case planned with one margin and executed `trials` times [m].

    kind: the trajectory executed, 'candidate' or 'naive' ('none', or 'refused' when the scene
    check refuses an obstacle or an obstacle is not detected: nothing).
    """

    case: str
    margin: float
    planned: bool
    message: str
    control: list
    path_length: float
    max_height: float
    predicted_d_min: float
    observed_d_min: list
    collisions: int
    naive_path_length: float
    naive_height: float
    detected_obstacle: list
    kind: str = 'candidate'
    naive_predicted_d_min: float = float('nan')
    candidates_predicted: int = 0
    #: With the monitor or a disturbance: every execution (monitored_trial rows, open loop
    #: and monitored); observed_d_min and collisions are then the open-loop ones.
    executions: list = dataclasses.field(default_factory=list)

    def summary(self) -> dict:
        """Return the row of the results table (observed statistics included)."""
        observed = np.asarray(self.observed_d_min, dtype=float)
        row = dataclasses.asdict(self)
        row.update(trials=len(observed),
                   observed_mean=float(observed.mean()) if len(observed) else float('nan'),
                   observed_std=float(observed.std()) if len(observed) else float('nan'),
                   observed_min=float(observed.min()) if len(observed) else float('nan'))
        return row


def observe_at_rest(case, fabric: str, seed: int, physics=None):
    """Observe the cell at rest with the twin's camera through the perception code.

    case: an ObstacleCase, a list of them, or None; physics: the twin's cloth model (None: its
    default). Returns (observed_S (L, 7), observed_pv (L, 6), obstacles [BoxObstacle]); raises
    RuntimeError when the fabric or an obstacle is not seen.
    """
    from obb_fabric_perception.offline import default_camera_pose

    # The obstacles are surveyed with the robot parked at the goal, as a cell is set up: from
    # the start, the hanging fabric hides a narrow obstacle's top (docs/perception.md); one
    # near the goal is hidden from there, so what the survey from the start sees is added.
    # A reset with the same seed repeats the physics and the camera noise exactly: the cell,
    # made at the goal, needs none before the first survey, and the survey from the start
    # renders the very frames the fabric is observed in, so they are kept for it.
    cases = [] if case is None else [case] if not isinstance(case, list | tuple) else list(case)
    cell = SimCell(fabric, cases or None, seed, endpoint=GOAL, physics=physics)
    pose = default_camera_pose()
    period = 1.0 / cell.camera.model.rate
    detected = []
    for where in (GOAL, START):
        if where is START:
            cell.reset(seed, endpoint=START)
        clouds, detections = [], []
        for k in range(OBSERVED_FRAMES):
            cell.step_to((k + 1) * period, where)
            clouds.append(cell.render_cloud())
            detections.append(detect_obstacles(clouds[-1], pose))
        detected += [o for o in average_obstacles(detections)
                     if all(np.linalg.norm(o.center() - d.center()) > SAME_OBSTACLE
                            for d in detected)]
    if len(detected) < len(cases):
        raise RuntimeError(f'{len(detected)} of {len(cases)} obstacles detected')
    # As the perception node does: the detected boxes are cut out of the fabric's region.
    boxes = [(o.min_corner(), o.max_corner()) for o in detected]
    states = []
    for cloud in clouds:
        result = fabric_obb(cloud, pose, START, obstacles=boxes)
        if result.state is None:
            raise RuntimeError(f'the fabric is not seen at rest: {result.reason}')
        states.append(result.state)
    obstacles = [BoxObstacle.from_corners(*box) for box in boxes]
    observed_pv = np.tile(np.concatenate([START, np.zeros(3)]), (OBSERVED_FRAMES, 1))
    return np.array(states), observed_pv, obstacles


def _execute(args):
    """Execute (trajectory, cases, seed, fabric[, physics]) once; (observed d_min [m], contact)."""
    trajectory, case, seed, fabric, *physics = args
    result = run_trial(trajectory, case, seed=seed, fabric=fabric, render=False, camera=None,
                       physics=physics[0] if physics and physics[0] else None)
    return result.min_distance, result.contact


def execute_seeds(trajectory, cases, seeds, fabric: str, physics=None) -> list:
    """Execute a trajectory once per seed as one batch; [(observed d_min [m], contact)].

    trajectory: one for all seeds, or a list of one per seed (e.g. a scene's candidates).
    The same outcomes as `_execute` seed by seed (obb_fabric_sim.cell.run_trials: one
    vectorized sheet for all seeds, a fraction of the cost); physics: the twin's cloth model
    (None or '': its default).
    """
    results = run_trials(trajectory, seeds, cases, fabric, physics=physics or None)
    return [(r.min_distance, r.contact) for r in results]


def _trajectory_key(trajectory) -> str:
    """Return a digest of what the twin executes: the endpoint path at 125 Hz, its duration."""
    times = np.arange(0.0, float(trajectory.duration) + 1e-9, 1.0 / 125.0)
    positions = np.ascontiguousarray(trajectory.sample(times)[0], dtype=float)
    return hashlib.sha256(positions.tobytes() + repr(float(trajectory.duration)).encode()
                          ).hexdigest()


def run_case(case, margin: float, scenario: Scenario, predictor,
             workers: int = 2, cache: dict | None = None) -> CaseResult:
    """Observe, plan and execute one case `scenario.trials` times.

    cache: outcomes shared between the margins of one scenario (run_scenario): each case's
    survey at rest (it does not depend on the margin) and each open-loop execution of a
    trajectory with a seed (the twin is deterministic in its seed, so two margins that choose
    the same trajectory get the same executions; they are run once).
    """
    cases = case_obstacles(case)
    nan = float('nan')
    cache = {} if cache is None else cache
    if ('survey', case_name(case)) not in cache:
        try:
            cache['survey', case_name(case)] = observe_at_rest(
                cases, scenario.fabric, scenario.seed, scenario.physics or None)
        except RuntimeError as error:  # the cell cannot be surveyed: nothing is planned
            cache['survey', case_name(case)] = error
    observation = cache['survey', case_name(case)]
    if isinstance(observation, RuntimeError):
        return CaseResult(case_name(case), float(margin), False, f'not observed: {observation}',
                          [], nan, nan, nan, [], 0, nan, nan, [], 'refused')
    observed_s, observed_pv, obstacles = observation
    detected = [[o.x_min, o.x_max, o.z_max] for o in obstacles]
    settings = PlannerSettings(clearance_threshold=margin, search=scenario.search,
                               on_no_safe_candidate=scenario.on_no_safe_candidate)
    try:
        obstacles = check_obstacles(obstacles, START, GOAL, observed_s[-1])
    except SceneError as error:
        return CaseResult(case_name(case), float(margin), False, f'refused: {error}', [], nan,
                          nan, nan, [], 0, nan, nan, detected, 'refused')
    result = plan(predictor, START, GOAL, obstacles, (observed_s, observed_pv), settings)
    observed, collisions, executions = [], 0, []
    disturbance = scenario.disturbance
    if result.success and (scenario.monitor or disturbance.active):
        monitor_margin = margin if scenario.monitor_margin == 'plan' else float(
            scenario.monitor_margin)
        jobs = [(result.trajectory, cases, scenario.seed + 1 + i, scenario.fabric, obstacles,
                 disturbance, str(_resolve(scenario.predictor)), scenario.precision,
                 MonitorSettings(margin=monitor_margin), scenario.monitor)
                for i in range(scenario.trials)]
        with concurrent.futures.ProcessPoolExecutor(max_workers=workers) as pool:
            for rows in pool.map(execute_pair, jobs):
                for row in rows:
                    row['case'] = case_name(case)
                executions += rows
                observed.append(rows[0]['min_distance'])
                collisions += int(rows[0]['contact'])
    elif result.success:
        path = _trajectory_key(result.trajectory)
        keys = [('run', case_name(case), path, scenario.seed + 1 + i)
                for i in range(scenario.trials)]
        seeds = [key[-1] for key in keys if key not in cache]
        # One batch of seeds per worker (execute_seeds).
        parts = max(1, min(workers, len(seeds)))
        batches = [[int(s) for s in b] for b in np.array_split(seeds, parts) if len(b)]
        if batches:
            with concurrent.futures.ProcessPoolExecutor(max_workers=len(batches)) as pool:
                runs = [pool.submit(execute_seeds, result.trajectory, cases, batch,
                                    scenario.fabric, scenario.physics) for batch in batches]
                for batch, run in zip(batches, runs, strict=True):
                    for seed, outcome in zip(batch, run.result(), strict=True):
                        cache['run', case_name(case), path, int(seed)] = outcome
        for key in keys:
            d_min, contact = cache[key]
            observed.append(float(d_min))
            collisions += int(contact)
    return CaseResult(case_name(case), float(margin), result.success, result.message,
                      result.trajectory.control.tolist(), result.path_length,
                      result.max_height, result.d_min, observed, collisions,
                      result.naive.path_length, result.naive.height, detected, result.kind,
                      result.naive_d_min, len(result.search.candidates), executions)


def run_scenario(scenario: Scenario, progress=print, workers: int = 2) -> dict:
    """Run every case for every margin; 'auto' = 2 x the largest observed std so far [m].

    Each case is surveyed once, and an execution another margin already ran (the same
    trajectory, the same seed) is reused (run_case's cache); `twin_executions` in the report
    counts those run.
    """
    physics = physics_by_name(scenario.physics or None).name
    if scenario.physics and (scenario.monitor or scenario.disturbance.active):
        raise ValueError('a scenario physics is not supported with the monitor or a '
                         'disturbance (monitored_trial runs the default twin)')
    spec = str(_resolve(scenario.predictor))
    predictor = load_predictor(spec, precision=scenario.precision)
    results, margins_used, sources, cache = [], [], [], {}
    for margin in scenario.margins:
        source = 'explicit'
        if margin == 'calibrated':
            margin, source = resolve_margin(spec, 'calibrated', CLEARANCE_THRESHOLD,
                                            lambda m: progress and progress(f'warning: {m}'))
        elif margin == 'auto':
            stds = [np.std(r.observed_d_min) for r in results if len(r.observed_d_min) > 1]
            if not stds:
                raise ValueError("margin 'auto' needs an earlier margin with executed trials")
            margin = 2.0 * float(max(stds))
            source = 'auto (2 x the largest observed std)'
        margins_used.append(float(margin))
        sources.append(source)
        for case in scenario.cases:
            result = run_case(case, float(margin), scenario, predictor, workers, cache)
            results.append(result)
            if progress:
                row = result.summary()
                mean, std = row['observed_mean'] * 1000, row['observed_std'] * 1000
                progress(f'{result.case} d*={margin * 1000:.1f} mm: {result.message}; '
                         f'{result.collisions}/{row["trials"]} collisions, observed d_min '
                         f'{mean:.1f} +- {std:.1f} mm')
    rows = [r.summary() for r in results]
    report = {'scenario': dataclasses.asdict(scenario), 'physics': physics,
              'twin_executions': sum(key[0] == 'run' for key in cache),
              'margins': margins_used,
              'margin_sources': sources, 'results': rows,
              'summary': collision_summary(rows, margins_used, sources)}
    executions = [e for r in results for e in r.executions]
    if executions:
        report['monitor'] = monitor_summary(executions)
    return report


def collision_summary(rows, margins, sources=None) -> list:
    """Per margin: executions, collisions, rate, its Clopper-Pearson 95% upper bound, paths.

    rows: CaseResult.summary() dicts. Executions count every trial of every planned case; the
    mean path length [m] is over the cases planned (a trajectory sent).
    """
    out = []
    for k, margin in enumerate(margins):
        mine = [r for r in rows if r['margin'] == margin]
        n = sum(r['trials'] for r in mine)
        collisions = sum(r['collisions'] for r in mine)
        lengths = [r['path_length'] for r in mine if r['planned']]
        out.append({'margin': margin, 'source': sources[k] if sources else '',
                    'scenes': len(mine), 'executions': n, 'collisions': collisions,
                    'rate': collisions / n if n else float('nan'),
                    'upper_95': clopper_pearson_upper(collisions, n) if n else 1.0,
                    'mean_path_length': float(np.mean(lengths)) if lengths else float('nan'),
                    'naive': sum(r['kind'] == 'naive' for r in mine)})
    return out


def _resolve(spec: str) -> str:
    """Return the predictor spec with a relative checkpoint path made absolute (share dir)."""
    if is_named_predictor(spec) or pathlib.Path(spec).is_absolute():
        return spec
    return str(share_dir() / spec)
