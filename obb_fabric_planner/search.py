"""Where the planner looks for the control point, and a whole planning run (`plan`).

Two searches (`SEARCH_MODES`):

- 'paper': the paper's fixed grid over ABCD (eq. 10: x -150..250 mm, at most 80 mm of lift,
  25 candidates), as in Table III;
- 'scene' (the default): a box derived from the scene, searched coarse to fine. x spans the
  whole path, `X_EDGE` inside the start and the goal; z runs from p_s^z up to
  `LIFT_ABOVE_NAIVE` above the naive path's height, which comes from the fabric's observed box
  at rest and the obstacles' tops (planner.naive_transport), and at least the paper's lift. The
  first level is the paper's 5 x 5 layout over that box; each further level puts a lattice
  `REFINE_FACTOR` times finer around the shortest safe candidate so far (one coarse step
  either side on both axes: the boundary between safe and unsafe lies there) and predicts
  only the points shorter than it. Candidates the robot cannot follow (peak
  acceleration above `max_acceleration`) are left out.

Never worse than naive: the naive lift-move-lower path (planner.naive_transport, timed as a
trajectory.LiftMoveLower) is predicted and checked like a candidate, and its predicted d_min
reported. The result is the shortest predicted-safe candidate, or the naive path when it is
predicted safe and shorter, so a chosen path is never longer than the naive one. When no
candidate is safe, `on_no_safe_candidate` decides (`FALLBACKS`): 'naive' (the default) sends the
naive path, whose still-hanging fabric clears every top by planner.NAIVE_CLEARANCE by
construction (unless its swing after the lowering reaches an obstacle near the goal:
planner.NAIVE_SWING_REACH; then nothing is sent), and says
when its prediction disagrees (the shipped Transformer never saw a stop-and-lower motion and
mispredicts the fabric's settle after it: docs/planner.md); 'naive_checked' sends it only when
it is also predicted safe; 'fail' sends nothing. Units: SI, base_link.
"""

from dataclasses import dataclass, replace

import numpy as np

from obb_fabric.cell_geometry import SEARCH_DX, SEARCH_DZ, SEARCH_X, SEARCH_Z
from obb_fabric.clearance import clearance
from obb_fabric.trajectory import TransportTrajectory
from obb_fabric_planner.candidates import grid_candidates
from obb_fabric_planner.planner import (
    Plan,
    PlannerSettings,
    Rider,
    naive_transport,
    plan_transport,
    prediction_times,
)
from obb_fabric_planner.scene_check import WORKSPACE_MAX
from obb_fabric_predictor.baselines import at_rest_observation

SEARCH_MODES = ('scene', 'paper')
FALLBACKS = ('naive', 'naive_checked', 'fail')
#: Grid points per axis of the scene search's first level (the paper's 5 x 5) [count].
COARSE_POINTS = 5
#: Control points keep this far inside the start and the goal along x [m]: closer to an end the
#: speed profile is extreme (most lifts exceed the acceleration limit there) and the learned
#: predictors never saw it (their training draws p_c^x in ABCD, 100 mm inside the paper's p_s
#: and p_g: obb_fabric_sim.collect).
X_EDGE = 0.100
#: The lift range reaches this far above the naive path's height [m]: a candidate swings the
#: fabric, the naive path's estimate assumes it hangs still.
LIFT_ABOVE_NAIVE = 0.04
#: The paper's lift range above p_s^z [m]; the scene's box reaches at least as high.
PAPER_LIFT = SEARCH_Z[1] - SEARCH_Z[0]
#: Each level refines around this many of the shortest safe candidates so far [count]: the
#: safe region's edge can hold two near-equal dips apart (a mid-path box: 65 mm apart in x).
REFINE_SEEDS = 2
#: Samples per candidate for its peak acceleration [count].
_ACCELERATION_SAMPLES = 300


@dataclass(frozen=True)
class SearchBox:
    """Control points x in x[0]..x[1] and z in z[0]..z[1], at y [m, base_link]."""

    x: tuple
    z: tuple
    y: float

    def grid(self, nx: int, nz: int) -> np.ndarray:
        """Return the nx x nz grid over the box, both ends included (B, 3) [m], x-major."""
        x, z = np.meshgrid(np.linspace(*self.x, nx), np.linspace(*self.z, nz), indexing='ij')
        return np.stack([x.ravel(), np.full(x.size, self.y), z.ravel()], axis=1)

    def contains(self, controls) -> np.ndarray:
        """Return (B,) True where a control point lies in the box (1 nm tolerance)."""
        c = np.atleast_2d(controls)
        return ((c[:, 0] >= self.x[0] - 1e-9) & (c[:, 0] <= self.x[1] + 1e-9)
                & (c[:, 2] >= self.z[0] - 1e-9) & (c[:, 2] <= self.z[1] + 1e-9))


def scene_box(start, goal, obstacles, rest_box, clearance_threshold: float) -> SearchBox:
    """Return the scene search's box (module docstring) [m, base_link].

    Its top stays within the workspace (scene_check.WORKSPACE_MAX).
    """
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    # where the naive path would pass with the prediction margin as its clearance: a candidate
    # must clear the tops by d*_min as predicted
    naive = naive_transport(start, goal, obstacles, rest_box, clearance_threshold)
    top = min(max(start[2] + PAPER_LIFT, naive.height + LIFT_ABOVE_NAIVE), WORKSPACE_MAX[2])
    return SearchBox((goal[0] + X_EDGE, start[0] - X_EDGE), (start[2], top), float(start[1]))


def paper_controls(start, goal, x_range=SEARCH_X, lift=PAPER_LIFT, dx=SEARCH_DX,
                   dz=SEARCH_DZ) -> np.ndarray:
    """Return the paper's grid over ABCD (candidates.grid_candidates) for this start [m]."""
    start = np.asarray(start, dtype=float)
    return grid_candidates(start, goal, x_range, start[2] + lift, dx, dz)


def peak_acceleration(start, controls, goal, control_velocity_x: float) -> np.ndarray:
    """Return each candidate's largest endpoint acceleration (B,) [m/s^2]."""
    candidates = TransportTrajectory(start, np.atleast_2d(controls), goal, control_velocity_x)
    _, _, acceleration = candidates.sample(np.linspace(0, candidates.duration,
                                                       _ACCELERATION_SAMPLES))
    return np.linalg.norm(acceleration, axis=-1).max(axis=-1)


def refine_controls(box: SearchBox, best, spacing, factor: int, evaluated,
                    unsafe=()) -> np.ndarray:
    """Return the next level's lattice around the shortest safe control point `best` (3,) [m].

    A lattice `factor` times finer than `spacing` (dx, dz) [m] within one coarse step of best
    on both axes (higher points nearer the path's middle can be shorter), inside the box, less
    the points in `evaluated` (E, 3) and those at or below an `unsafe` (U, 3) point of the same
    column. The caller keeps those shorter than best.
    """
    fine = np.asarray(spacing, dtype=float) / factor
    xs = best[0] + fine[0] * np.arange(-factor, factor + 1)
    zs = best[2] + fine[1] * np.arange(-factor, factor + 1)
    x, z = np.meshgrid(xs, zs, indexing='ij')
    controls = np.stack([x.ravel(), np.full(x.size, best[1]), z.ravel()], axis=1)
    controls = controls[box.contains(controls)]
    if len(evaluated) and len(controls):
        seen = np.abs(controls[:, None, :] - np.asarray(evaluated)[None]).max(-1) < 1e-7
        controls = controls[~seen.any(axis=1)]
    if len(unsafe) and len(controls):
        # Lower in a column than an unsafe point: unsafe too (a lower p_c lowers the fabric).
        unsafe = np.asarray(unsafe)
        below = ((np.abs(controls[:, None, 0] - unsafe[None, :, 0]) < 1e-7)
                 & (controls[:, None, 2] <= unsafe[None, :, 2] + 1e-9))
        controls = controls[~below.any(axis=1)]
    return controls


def merge_plans(plans, settings: PlannerSettings) -> Plan:
    """Return one Plan over the candidates of several runs of one transport (same times)."""
    if len(plans) == 1:
        return plans[0]
    first = plans[0]
    candidates = TransportTrajectory(first.candidates.start,
                                     np.concatenate([p.candidates.control for p in plans]),
                                     first.candidates.goal, first.candidates.control_velocity_x,
                                     first.candidates.planar)
    fields = {name: np.concatenate([getattr(p.clearance, name) for p in plans])
              for name in ('d_min', 'collides', 'closest_step', 'closest_obstacle', 'complete')}
    lengths = np.concatenate([p.path_lengths for p in plans])
    heights = np.concatenate([p.max_heights for p in plans])
    safe = np.concatenate([p.safe for p in plans])
    if safe.any():
        chosen = int(np.lexsort((heights, np.where(safe, lengths, np.inf)))[0])
    else:
        chosen = int(np.nanargmax(fields['d_min']))
    return Plan(bool(safe.any()), '', candidates, lengths, heights,
                type(first.clearance)(**fields), safe, chosen,
                np.concatenate([p.predicted for p in plans]), first.prediction_times, settings)


def scene_search(predictor, start, goal, obstacles, observed, settings: PlannerSettings,
                 progress=None, rider: Rider | None = None) -> Plan:
    """Search the scene's box coarse to fine (module docstring); returns all candidates' Plan.

    rider: a planner.Rider predicted in the first predictor call.
    """
    box = scene_box(start, goal, obstacles, observed[0][-1], settings.clearance_threshold)
    spacing = np.array([box.x[1] - box.x[0], box.z[1] - box.z[0]]) / (COARSE_POINTS - 1)
    controls = box.grid(COARSE_POINTS, COARSE_POINTS)
    plans, best, best_length = [], None, np.inf
    for level in range(settings.refine_levels + 1):
        controls = controls[peak_acceleration(start, controls, goal,
                                              settings.control_velocity_x)
                            <= settings.max_acceleration]
        if level and len(controls):  # only a shorter candidate can be chosen
            lengths = TransportTrajectory(start, controls, goal,
                                          settings.control_velocity_x).path_length()
            controls = controls[lengths < best_length - 1e-9]
        if len(controls):
            plans.append(plan_transport(predictor, start, goal, controls, obstacles, observed,
                                        settings, progress, rider))
            merged = merge_plans(plans, settings)
            if merged.success:
                best = merged.candidates.control[merged.chosen]
                best_length = merged.path_lengths[merged.chosen]
        if best is None or level == settings.refine_levels:
            break
        evaluated = np.concatenate([p.candidates.control for p in plans])
        d_min = np.concatenate([p.clearance.d_min for p in plans])
        safe = np.concatenate([p.safe for p in plans])
        # early_stop leaves some unevaluated (NaN): neither safe nor unsafe
        unsafe = evaluated[~safe & ~np.isnan(d_min)]
        lengths = np.concatenate([p.path_lengths for p in plans])
        seeds = evaluated[np.flatnonzero(safe)[np.argsort(lengths[safe],
                                                          kind='stable')][:REFINE_SEEDS]]
        controls = np.concatenate([refine_controls(box, seed, spacing, settings.refine_factor,
                                                   evaluated, unsafe) for seed in seeds])
        controls = np.unique(controls.round(9), axis=0)
        spacing = spacing / settings.refine_factor
    if not plans:
        raise ValueError('no control point in the search box is within the acceleration '
                         f'limit of {settings.max_acceleration} m/s^2')
    return merge_plans(plans, settings)


@dataclass
class TransportPlan:
    """A whole planning run: the candidates searched and what is sent to the robot.

    kind: 'candidate' (the shortest predicted-safe candidate), 'naive' (the naive path) or
    'none' (no safe candidate and on_no_safe_candidate 'fail': `trajectory` is then the closest
    candidate, not to be executed). success: `trajectory` is to be sent: predicted safe
    (d_min > d*_min), or the naive fallback under on_no_safe_candidate 'naive'.
    search: the Plan over every candidate predicted; naive: the NaiveTransport, with its
    trajectory, predicted boxes and d_min [m]; naive_complete False: its prediction stopped
    once a shorter candidate was predicted safe (planner.Rider: the boxes after are NaN, its
    d_min is that of the steps before, an upper bound). predicted (K + 1, 7) at
    prediction_times [s].
    """

    success: bool
    kind: str
    message: str
    trajectory: object
    d_min: float
    predicted: np.ndarray
    prediction_times: np.ndarray
    search: Plan
    mode: str
    naive: object
    naive_trajectory: object
    naive_d_min: float
    naive_predicted: np.ndarray
    naive_prediction_times: np.ndarray
    naive_complete: bool = True

    @property
    def path_length(self) -> float:
        """Length of the trajectory's path [m]."""
        return float(self.trajectory.path_length())

    @property
    def max_height(self) -> float:
        """Highest endpoint z of the trajectory [m]."""
        return float(self.trajectory.max_height())


def naive_rider(naive, settings: PlannerSettings) -> tuple:
    """Return the naive path's LiftMoveLower, its prediction times (K,) [s] and its Rider."""
    trajectory = naive.trajectory()
    times = prediction_times(trajectory.duration, settings.prediction_period,
                             settings.settle_time)
    positions, velocities, _ = trajectory.sample(times)
    return trajectory, times, Rider(np.concatenate([positions, velocities], axis=-1),
                                    naive.path_length)


def predict_naive(predictor, naive, obstacles, observed, settings: PlannerSettings,
                  rider: Rider | None = None):
    """Predict the fabric along the naive path (`rider`'s boxes when it rode a search's call).

    Returns its LiftMoveLower, the boxes (K + 1, 7) (the last observed one first; NaN after
    the rider stopped), their times (K + 1,) [s], the predicted d_min [m] over the boxes
    predicted, and whether they are all (planner.Rider: else the d_min is an upper bound).
    """
    trajectory, times, own = naive_rider(naive, settings)
    rider = own if rider is None else rider
    boxes = rider.boxes
    if boxes is None:
        boxes = predictor.rollout(observed[0], observed[1], rider.future_pv[None])[0]
    states = np.concatenate([observed[0][-1:], boxes])
    known = int(np.isfinite(states[:, 0]).cumprod().sum())
    d_min = float(clearance(states[None, :known], obstacles).d_min[0])
    return trajectory, states, np.concatenate([[0.0], times]), d_min, known == len(states)


def plan(predictor, start, goal, obstacles, observed=None, settings: PlannerSettings = None,
         controls=None, progress=None) -> TransportPlan:
    """Plan a transport from `start` to `goal` past `obstacles` (module docstring).

    settings.search: 'scene' or 'paper' ('paper' uses `controls` when given, else the paper's
    grid from `start`); settings.on_no_safe_candidate: 'naive' or 'fail'. observed: as
    planner.plan_transport (None: the fabric at rest). Raises ValueError for a bad setting.
    """
    settings = PlannerSettings() if settings is None else settings
    if settings.search not in SEARCH_MODES:
        raise ValueError(f'search must be one of {SEARCH_MODES}, got {settings.search!r}')
    if settings.on_no_safe_candidate not in FALLBACKS:
        raise ValueError(f'on_no_safe_candidate must be one of {FALLBACKS}, '
                         f'got {settings.on_no_safe_candidate!r}')
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    if observed is None:
        observed = at_rest_observation(start, window=max(predictor.window, 1))
    observed = tuple(np.asarray(a, dtype=float) for a in observed)
    naive = naive_transport(start, goal, obstacles, observed[0][-1])
    # The closest unsafe candidate's exact d_min (and boxes) matter only when it is the result:
    # no fallback, or a naive path that is none (out of reach, or swinging into a box)
    settings = replace(settings, exact_closest=settings.on_no_safe_candidate == 'fail' or not (
        naive.swing_clear and naive.height <= WORKSPACE_MAX[2]))
    rider = naive_rider(naive, settings)[2]  # the naive path rides the search's first call
    if settings.search == 'scene' and settings.planar:
        search = scene_search(predictor, start, goal, obstacles, observed, settings, progress,
                              rider)
    else:
        if controls is None:
            controls = paper_controls(start, goal)
        search = plan_transport(predictor, start, goal, controls, obstacles, observed, settings,
                                progress, rider)
    naive_trajectory, naive_states, naive_times, naive_d_min, naive_complete = predict_naive(
        predictor, naive, obstacles, observed, settings, rider)
    naive_safe = naive_d_min > settings.clearance_threshold
    # Out of the robot's reach, or swinging into an obstacle near the goal after its
    # lowering (planner.NAIVE_SWING_REACH), the naive path is no fallback.
    reachable = naive.height <= WORKSPACE_MAX[2] and naive.swing_clear
    naive_safe = naive_safe and reachable
    threshold = f'd*_min = {settings.clearance_threshold * 1000:.1f} mm'
    evaluated = int(np.isfinite(search.clearance.d_min).sum())
    count = f'{int(search.safe.sum())} of {len(search.candidates)} candidates' + (
        f' ({evaluated} evaluated, shortest first)' if evaluated < len(search.candidates)
        else '')
    seconds = naive_times[np.isfinite(naive_states[:, 0])][-1]
    naive_text = (f'the naive path ({naive.path_length * 1000:.1f} mm, predicted d_min '
                  + (f'{naive_d_min * 1000:.1f} mm)' if naive_complete else
                     f'<= {naive_d_min * 1000:.1f} mm over its first {seconds:.1f} s)'))
    closest = search.trajectory
    shorter_naive = naive_safe and naive.path_length < search.path_lengths[search.chosen]
    if search.success and not shorter_naive:
        kind, success = 'candidate', True
        message = (f'{count} clear {threshold}; the shortest, p_c = {_mm(closest.control)} mm, '
                   f'path {closest.path_length() * 1000:.1f} mm, predicted d_min '
                   f'{search.d_min * 1000:.1f} mm; {naive_text}')
    elif search.success or (settings.on_no_safe_candidate != 'fail' and reachable):
        # 'naive': the naive path clears every top by construction (planner.naive_transport),
        # whatever its prediction says; 'naive_checked': only when also predicted safe.
        kind = 'naive'
        success = bool(naive_safe or settings.on_no_safe_candidate == 'naive')
        why = ('shorter than the shortest safe candidate' if search.success
               else f'no candidate clears {threshold} ({count})')
        verdict = ('predicted safe' if naive_safe else
                   'executed although NOT predicted safe (on_no_safe_candidate: naive)'
                   if success else 'NOT predicted safe either: not executed')
        message = f'{naive_text}, {verdict}: {why}'
    else:
        kind, success = 'none', False
        message = (f'no candidate clears {threshold} ({count}); the closest, p_c = '
                   f'{_mm(closest.control)} mm, has d_min {search.d_min * 1000:.1f} mm; '
                   f'{naive_text}' + ('; on_no_safe_candidate: fail' if reachable else
                                      f', above the workspace top z = {WORKSPACE_MAX[2]} m'
                                      if naive.swing_clear else
                                      ', whose swing after the lowering reaches an obstacle '
                                      'near the goal'))
    if kind == 'naive':
        trajectory, d_min, predicted, times = (naive_trajectory, naive_d_min, naive_states,
                                               naive_times)
    else:
        trajectory, d_min = closest, search.d_min
        predicted, times = search.predicted[search.chosen], search.prediction_times
    return TransportPlan(success, kind, message, trajectory, float(d_min), predicted, times,
                         search, settings.search, naive, naive_trajectory, naive_d_min,
                         naive_states, naive_times, naive_complete)


def _mm(point) -> str:
    """Format a point [m] as '(x, y, z)' in mm."""
    return '(' + ', '.join(f'{v * 1000:.1f}' for v in point) + ')'

