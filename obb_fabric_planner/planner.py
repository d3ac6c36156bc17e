"""The transport planner (paper IV-B) and the naive lift-move-lower baseline (V-C3).

The planner predicts the fabric along every candidate, keeps the safe ones, picks the shortest.

Each candidate trajectory is sampled at the camera period (the predictor's step) from one period
after the start until `settle_time` after the goal (the fabric keeps swinging after the stop);
the predicted boxes, preceded by the last observed box, are checked against the obstacles by
`clearance.clearance`. A candidate is safe when its predicted d_min > d*_min; the plan is the
safe candidate with the shortest path (ties: the lower one). With no safe candidate the result
says so and names the candidate with the largest d_min.

The predictor is any object with `window` (L) and `rollout(observed_S (L, 7), observed_pv (L, 6),
future_pv (B, T, 6)) -> (B, T, 7)` (obb_fabric_predictor.rollout). Units: SI, base_link.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from obb_fabric.cell_geometry import CLEARANCE_THRESHOLD, CONTROL_VELOCITY_X, SETTLE_TIME
from obb_fabric.clearance import Clearance, RunningClearance
from obb_fabric.obb import obb_corners_3d
from obb_fabric.trajectory import LiftMoveLower, TransportTrajectory
from obb_fabric_predictor.baselines import at_rest_observation
from obb_fabric_predictor.rollout import CAMERA_PERIOD, WindowedPredictor

#: Candidates in the first predictor call with early_stop and no batch_size, doubling after
#: [count].
EARLY_STOP_FIRST = 1
#: Scene search: refinements after the first level, and the lattice's refinement each time.
REFINE_LEVELS = 3
REFINE_FACTOR = 2
#: Largest peak endpoint acceleration of a candidate [m/s^2] (the driver bridge's max_accel).
MAX_ACCELERATION = 15.0


@dataclass(frozen=True)
class PlannerSettings:
    """Planner parameters: v_c^x [m/s], d*_min [m], prediction period and settle time [s].

    batch_size: candidates per predictor call (0: all at once, or with early_stop
    EARLY_STOP_FIRST then doubling; 1: a per-candidate loop). prune: stop predicting a
    candidate once its d_min is at or below d*_min (the same plan, fewer predictions; an
    unsafe candidate's d_min is then an upper bound, its later boxes NaN; when no candidate
    is safe they are all
    predicted again in full, so the closest one is exact). early_stop: evaluate the
    candidates shortest first and stop after the first chunk with a safe one (the same plan,
    fewer predictions; the others' d_min stay NaN). planar: enforce eq. 9 in full (2D); False
    for the 3D scenario. The rest belong to search.plan: search 'scene' or 'paper',
    on_no_safe_candidate 'naive' or 'fail', the scene search's refinement levels and factor,
    and the candidates' largest peak endpoint acceleration [m/s^2]. exact_closest: with no
    safe candidate, predict the pruned ones again in full so that the closest is exact
    (search.plan turns it off unless the closest candidate is its result).
    """

    control_velocity_x: float = CONTROL_VELOCITY_X
    clearance_threshold: float = CLEARANCE_THRESHOLD
    prediction_period: float = CAMERA_PERIOD
    settle_time: float = SETTLE_TIME
    batch_size: int = 0
    prune: bool = True
    early_stop: bool = False
    planar: bool = True
    search: str = 'scene'
    on_no_safe_candidate: str = 'naive'
    refine_levels: int = REFINE_LEVELS
    refine_factor: int = REFINE_FACTOR
    max_acceleration: float = MAX_ACCELERATION
    exact_closest: bool = True


@dataclass
class Plan:
    """The outcome of one planning run over B candidates.

    success: a candidate is safe; chosen: index of the plan (or, when none is safe, of the
    closest candidate); predicted (B, K + 1, 7): the last observed box then the predicted boxes
    at `prediction_times` (K + 1,) [s from the start].
    """

    success: bool
    message: str
    candidates: TransportTrajectory
    path_lengths: np.ndarray
    max_heights: np.ndarray
    clearance: Clearance
    safe: np.ndarray
    chosen: int
    predicted: np.ndarray
    prediction_times: np.ndarray
    settings: PlannerSettings = field(default_factory=PlannerSettings)

    @property
    def trajectory(self) -> TransportTrajectory:
        """The chosen (or closest) trajectory."""
        return self.candidates[self.chosen]

    @property
    def d_min(self) -> float:
        """Predicted d_min of the chosen (or closest) candidate [m]."""
        return float(self.clearance.d_min[self.chosen])

    def table(self) -> list:
        """Return one dict per candidate: p_c [m], path length [m], height [m], d_min [m], safe.

        d_min is None for a candidate that early_stop left unevaluated; d_min_complete is False
        where pruning stopped the candidate's prediction (its d_min is then an upper bound).
        """
        d_min = self.clearance.d_min
        return [{'index': i, 'control': self.candidates.control[i].tolist(),
                 'path_length': float(self.path_lengths[i]),
                 'max_height': float(self.max_heights[i]),
                 'd_min': None if np.isnan(d_min[i]) else float(d_min[i]),
                 'd_min_complete': bool(self.clearance.complete[i]),
                 'safe': bool(self.safe[i])}
                for i in range(len(self.candidates))]


def prediction_times(duration: float, period: float, settle_time: float) -> np.ndarray:
    """Return the predicted steps' times k * period, k = 1 .. K, up to duration + settle [s]."""
    count = int(np.ceil((duration + settle_time) / period - 1e-9))
    return period * np.arange(1, count + 1)


def future_endpoint(candidates: TransportTrajectory, times) -> np.ndarray:
    """Return the endpoint states (B, T, 6) = (p [m], v [m/s]) of the candidates at `times`."""
    positions, velocities, _ = candidates.sample(times)
    return np.concatenate([positions, velocities], axis=-1)


@dataclass
class Rider:
    """One more trajectory, predicted in the first predictor call of a plan.

    future_pv (T, 6): its endpoint states (p [m], v [m/s]) at k * period, k = 1 .. T, from the
    same observation as the candidates; path_length [m]: its path's; boxes (T, 7): its
    predicted boxes, None until predicted, NaN after a stop.
    Why: a learned model's window reads all its weights whatever the batch, so a trajectory
    predicted alone costs nearly as much per window as several candidates (the naive path's 49
    steps are 10 windows); riding along, it shares the candidates' windows. It goes on alone
    past their horizon only while its prediction can still matter: it stops with them when one
    of them is predicted safe and shorter than it (it cannot be chosen then; its d_min is that
    of the steps predicted, an upper bound). In a call that is not a plan's last (early_stop's
    chunks), it also stops when every candidate of the call is unsafe, and rides the next call
    instead: going on alone there would cost windows of batch 1 that a later call's safe,
    shorter candidate makes useless. Only a WindowedPredictor takes riders (it stops each row at
    its own horizon); others leave `boxes` None and the caller predicts it alone.
    """

    future_pv: np.ndarray
    path_length: float
    boxes: np.ndarray | None = None


def _rollout(predictor, observed, future_pv, stop, rider, lengths, last=True):
    """Return predictor.rollout of future_pv (B, T, 6), predicting `rider` in the same call.

    The rows are padded to the longer horizon (at rest at their last state); each stops at its
    own: `stop` sees only the candidates' steps up to T. lengths (B,): the candidates' path
    lengths [m] (Rider: when the rider stops with them). last: no predictor call follows in
    this plan; else a rider whose call's candidates are all unsafe is left for the next
    (its boxes stay None).
    """
    if rider is None or rider.boxes is not None or not isinstance(predictor, WindowedPredictor):
        return predictor.rollout(*observed, future_pv, stop=stop)
    count, steps = future_pv.shape[:2]
    extra = np.asarray(rider.future_pv, dtype=float)
    horizon = max(steps, len(extra))

    def padded(future):
        rest = np.repeat(future[..., -1:, :], horizon - future.shape[-2], axis=-2)
        return np.concatenate([future, rest], axis=-2)

    ends = np.append(np.full(count, steps), len(extra))
    predicted = [0]  # steps predicted so far (the rollout calls joint_stop once a window)
    deferred = [False]  # the rider stopped to ride the next call

    def joint_stop(alive, boxes):
        begin = predicted[0]
        predicted[0] += boxes.shape[1]
        flags = ends[alive] <= predicted[0]
        candidates = alive < count
        if stop is None or not candidates.any() or begin >= steps:
            return flags
        unsafe = np.asarray(stop(alive[candidates], boxes[candidates, :steps - begin]), bool)
        flags[candidates] |= unsafe
        none_safe = unsafe.all()
        if predicted[0] >= steps:  # the candidates' last window: those not unsafe are safe
            safe = alive[candidates][~unsafe]
            if len(safe) and lengths[safe].min() < rider.path_length:
                flags[~candidates] = True
        if none_safe and not last:
            flags[~candidates] = deferred[0] = True
        return flags

    boxes = predictor.rollout(*observed, np.concatenate([padded(future_pv), padded(extra)[None]]),
                              stop=joint_stop)
    rider.boxes = None if deferred[0] else boxes[-1, :len(extra)]
    return boxes[:count, :steps]


def _chunks(total: int, settings) -> list:
    """Return the predictor calls' sizes [count].

    batch_size each; with early_stop and batch_size 0, EARLY_STOP_FIRST then doubling (a safe
    shortest candidate costs one small call, a run of unsafe ones few calls); else all at once.
    """
    if settings.batch_size > 0:
        return [settings.batch_size] * -(-total // settings.batch_size)
    if not settings.early_stop:
        return [total]
    sizes, size = [], EARLY_STOP_FIRST
    while sum(sizes) < total:
        sizes.append(size)
        size *= 2
    return sizes


def _evaluate(predictor, observed, future_pv, order, obstacles, settings, progress,
              rider=None, lengths=None):
    """Predict and check the candidates in `order`, in chunks; returns (predicted, Clearance).

    With settings.prune a candidate is predicted no further once it is unsafe (its later boxes
    stay NaN, its d_min is that of the steps before: clearance.RunningClearance). With
    settings.early_stop the loop ends after the first chunk holding a safe candidate; the
    candidates left out keep NaN boxes and d_min (and closest_step -1). `rider` (a Rider) is
    predicted in the first call (or a later one: Rider); lengths (B,): the candidates' path
    lengths [m].
    """
    observed_s, observed_pv = observed
    total, steps = future_pv.shape[:2]
    predicted = np.full((total, steps + 1, 7), np.nan)
    d_min = np.full(total, np.nan)
    collides, complete = np.zeros(total, bool), np.zeros(total, bool)
    closest_step = np.full(total, -1)
    closest_obstacle = np.full(total, -1)
    lengths = np.zeros(total) if lengths is None else np.asarray(lengths)
    begin = 0
    for size in _chunks(total, settings):
        chunk = order[begin:begin + size]
        begin += size
        running = RunningClearance(observed_s[-1], len(chunk), obstacles,
                                   settings.clearance_threshold)
        boxes = _rollout(predictor, observed, future_pv[chunk],
                         running.update if settings.prune else None, rider, lengths[chunk],
                         last=begin >= total)
        predicted[chunk, 0] = observed_s[-1]
        predicted[chunk, 1:] = boxes
        part = running.result(boxes)
        d_min[chunk], collides[chunk], complete[chunk] = part.d_min, part.collides, part.complete
        closest_step[chunk], closest_obstacle[chunk] = part.closest_step, part.closest_obstacle
        if progress is not None:
            progress(min(begin, total), total)
        if settings.early_stop and np.any(part.d_min > settings.clearance_threshold):
            break
    return predicted, Clearance(d_min, collides, closest_step, closest_obstacle, complete)


def plan_transport(predictor, start, goal, controls, obstacles, observed=None,
                   settings: PlannerSettings = PlannerSettings(), progress=None,
                   rider: Rider | None = None) -> Plan:
    """Plan the transport from `start` to `goal` over the control points `controls` (B, 3) [m].

    obstacles: clearance.BoxObstacle sequence; observed: (observed_S (L, 7), observed_pv (L, 6))
    with the robot at `start`, or None for the fabric at rest under `start`
    (obb_fabric_predictor.baselines.at_rest_observation); progress(evaluated, total): called
    after each predictor call; rider: a Rider predicted in the first predictor call (its
    boxes are set then). Raises TrajectoryConstraintError for a candidate that violates eq. 9.
    """
    candidates = TransportTrajectory(start, np.atleast_2d(controls), goal,
                                     settings.control_velocity_x, settings.planar)
    if observed is None:
        observed = at_rest_observation(candidates.start, window=max(predictor.window, 1))
    observed = tuple(np.asarray(a, dtype=float) for a in observed)
    times = prediction_times(candidates.duration, settings.prediction_period,
                             settings.settle_time)
    lengths = candidates.path_length()
    heights = candidates.max_height()
    # Shortest (then lowest) first: with early_stop, every candidate left out is no better.
    order = np.lexsort((heights, lengths)) if settings.early_stop else np.arange(len(lengths))
    future_pv = future_endpoint(candidates, times)
    predicted, result = _evaluate(predictor, observed, future_pv, order, obstacles, settings,
                                  progress, rider, lengths)
    evaluated = ~np.isnan(result.d_min)
    safe = evaluated & (np.nan_to_num(result.d_min, nan=-np.inf) > settings.clearance_threshold)
    if settings.exact_closest and not safe.any() and not result.complete.all():
        # name the closest by its full d_min
        predicted, result = _evaluate(predictor, observed, future_pv, order, obstacles,
                                      replace(settings, prune=False), progress)
    threshold_mm = settings.clearance_threshold * 1000
    count = f'{int(evaluated.sum())} evaluated' if settings.early_stop else f'{len(safe)}'
    if safe.any():
        order = np.lexsort((heights, np.where(safe, lengths, np.inf)))
        chosen = int(order[0])
        message = (f'{int(safe.sum())} of {count} candidates clear d*_min = '
                   f'{threshold_mm:.1f} mm; the shortest path is {lengths[chosen] * 1000:.1f} mm')
    else:
        chosen = int(np.nanargmax(result.d_min))
        message = (f'no candidate clears d*_min = {threshold_mm:.1f} mm: the closest, p_c = '
                   f'{_mm(candidates.control[chosen])} mm, has d_min = '
                   f'{result.d_min[chosen] * 1000:.1f} mm')
    return Plan(bool(safe.any()), message, candidates, lengths, heights, result, safe, chosen,
                predicted, np.concatenate([[0.0], times]), settings)


def _mm(point) -> str:
    """Format a point [m] as '(x, y, z)' in mm."""
    return '(' + ', '.join(f'{v * 1000:.1f}' for v in point) + ')'


#: The naive path's clearance above the obstacle tops [m]: the paper's configured d*_min, fixed,
#: not the planner's prediction margin (which bounds a model's error and may be calibrated to
#: 100 mm): the naive path's argument is geometric. In the twin ('v2', fabric A, 18 executions,
#: issue 14) the fabric never hung more than 0.1 mm lower during the lift, move and hold than at
#: rest, so the clearance covers the observed rest box's error only.
NAIVE_CLEARANCE = CLEARANCE_THRESHOLD
#: How far the fabric swings beyond its box at rest at the goal, along x, once lowered there by
#: the naive path [m]. The move's stop leaves a slow swing (period about 2.9 s on twin 'v2',
#: losing about a third of its amplitude a period) that the hold above the goal damps only
#: partly; after the 3 s hold (trajectory.NAIVE_DWELL) it swung 79-149 mm past its place at
#: rest within 3 s of the lowering (fabrics A-D, 12 executions, issue 14; a 2.5-4 s lowering:
#: 105-114 mm). An obstacle closer than this, its top above the fabric's bottom there, is hit
#: (the naive path touched boxes 86-96 mm from it in session 4): the naive path is then no
#: fallback.
NAIVE_SWING_REACH = 0.160


@dataclass(frozen=True)
class NaiveTransport:
    """The naive transport: lift to `height`, move across, lower (paper V-C3) [m, base_link].

    swing_clear: no obstacle stands within NAIVE_SWING_REACH of the fabric at rest at the goal
    (False: its swing after the lowering would reach one, so it is no safe fallback).
    """

    height: float
    path_length: float
    waypoints: np.ndarray
    swing_clear: bool = True

    def trajectory(self) -> LiftMoveLower:
        """Return the naive transport as a timed trajectory (trajectory.LiftMoveLower)."""
        return LiftMoveLower(self.waypoints)


def naive_transport(start, goal, obstacles, rest_box,
                    clearance: float = NAIVE_CLEARANCE) -> NaiveTransport:
    """Return the lowest naive transport whose still-hanging fabric clears every obstacle top.

    rest_box: the fabric's box (7,) hanging at rest under `start`; the fabric is assumed to hang
    like that all the way (the naive method ignores its swing), so its lowest corner must pass
    `clearance` [m] above the highest obstacle top (NAIVE_CLEARANCE, not the prediction margin).
    Its swing after the lowering is checked against the obstacles near the goal (swing_clear).
    """
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    corners = obb_corners_3d(np.asarray(rest_box, dtype=float))
    hang = start[2] - corners[:, 2].min()
    tops = [o.z_max for o in obstacles]
    height = max([start[2], goal[2]] + [top + clearance + hang for top in tops])
    waypoints = np.array([start, [start[0], start[1], height], [goal[0], goal[1], height], goal])
    length = float(np.linalg.norm(np.diff(waypoints, axis=0), axis=1).sum())
    at_goal = corners + (goal - start)  # the fabric at rest at the goal
    x_low, x_high, bottom = at_goal[:, 0].min(), at_goal[:, 0].max(), at_goal[:, 2].min()
    swing_clear = all(o.z_max <= bottom or max(o.x_min - x_high, x_low - o.x_max)
                      >= NAIVE_SWING_REACH for o in obstacles)
    return NaiveTransport(float(height), length, waypoints, bool(swing_clear))
