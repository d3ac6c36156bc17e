"""One PlanTransport request, as plain Python: the planning policy the transport_planner applies.

`plan_request` turns a goal (start, goal in base_link, obstacles, an optional margin) and what
the node has observed into a plan, deciding

- start and goal: both all zero means the paper's p_s and p_g;
- both inside the bridge's workspace, else refused;
- 2D (start and goal in one x-z plane: the paper's planning) or 3D (the grid over a box
  between them, obstacles as 3D boxes);
- no obstacle known: refused (`require_obstacles`) or the straight path planned;
- the margin d*_min: the goal's own when it gives one (> 0), else the node's default
  (calibrated or configured, `risk.resolve_margin`);
- the observed fabric: the last L boxes, shifted by start - latest endpoint position (the
  plan starts from rest at the start), unless there are fewer than L or the newest is older
  than `observation_max_age`: then the fabric at rest;
- the control points: the paper's grid (2D `search: paper`), the scene search's own (2D
  `search: scene`) or the 3D box;
- the fallback when no candidate is safe (`on_no_safe_candidate`, search.plan).

The node (transport_planner_node) only wires messages, TF, the action and the driver to it.
No rclpy; every unit SI, frame base_link.
"""

from dataclasses import dataclass

import numpy as np

from obb_fabric.cell_geometry import GOAL, START, Box3
from obb_fabric_planner.candidates import box_candidates, grid_candidates
from obb_fabric_planner.planner import PlannerSettings
from obb_fabric_planner.scene_check import SceneError, check_obstacles
from obb_fabric_planner.search import TransportPlan
from obb_fabric_planner.search import plan as plan_scene
from obb_fabric_predictor.baselines import at_rest_observation


@dataclass
class Observed:
    """What the node has observed.

    boxes: [(time [s], S (7,))], oldest first; endpoint: the newest endpoint position (3,) [m]
    or None; now: the node clock [s].
    """

    boxes: list
    endpoint: np.ndarray | None
    now: float


@dataclass
class RequestOutcome:
    """The result of one request.

    plan: the search's TransportPlan, or None when the request was refused or planning failed
    (message says why); start, goal: the endpoints used [m]; threshold: d*_min [m] and
    clearance_source where it came from; obstacles: those planned with (checked).
    """

    plan: TransportPlan | None
    message: str
    start: np.ndarray
    goal: np.ndarray
    threshold: float = 0.0
    clearance_source: str = ''
    obstacles: tuple = ()


def endpoints(start, goal) -> tuple:
    """Return (start, goal) [m]: both all zero means the paper's p_s and p_g."""
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    if not start.any() and not goal.any():
        return START.copy(), GOAL.copy()
    return start, goal


def is_planar(start, goal) -> bool:
    """Tell whether start and goal lie in one x-z plane: the paper's 2D planning."""
    return bool(np.allclose(np.asarray(start)[1:], np.asarray(goal)[1:], atol=1e-6))


def outside_workspace(what: str, point, low, high) -> str | None:
    """Return why `point` (3,) [m] lies outside the box [low, high], or None."""
    point, low, high = (np.asarray(v, dtype=float) for v in (point, low, high))
    if np.any(point < low) or np.any(point > high):
        return (f"{what} {np.round(point, 4).tolist()} m is outside the bridge's workspace "
                f'{low.tolist()}..{high.tolist()} m')
    return None


def margin(goal_threshold: float, default: float, default_source: str) -> tuple:
    """Return (d*_min [m], source): the goal's when it gives one (> 0), else the default."""
    if goal_threshold > 0:
        return goal_threshold, 'explicit (goal)'
    return default, default_source


def observation(observed: Observed, start, window: int, max_age: float) -> tuple:
    """Return ((observed_S, observed_pv), source) for a plan from rest at `start`.

    The last `window` boxes, shifted by start - the newest endpoint position; the fabric at
    rest when there are fewer, or the newest is older than max_age [s] (0: any age).
    """
    start = np.asarray(start, dtype=float)
    boxes = list(observed.boxes)[-window:]
    fresh = boxes and (max_age <= 0 or observed.now - boxes[-1][0] <= max_age)
    if len(boxes) < window or not fresh:
        return at_rest_observation(start, window), 'the fabric at rest'
    states = np.array([b[1] for b in boxes])
    if observed.endpoint is not None:
        states[:, :3] += start - np.asarray(observed.endpoint, dtype=float)
    pv = np.tile(np.concatenate([start, np.zeros(3)]), (len(states), 1))
    return (states, pv), f'the last {len(states)} observed boxes'


def control_points(params, start, goal, planar: bool) -> np.ndarray:
    """Return the fixed control-point grid [m]: ABCD (eq. 10) in 2D, a box in 3D.

    params: TransportPlannerParams (search_x_min .. search_dz). With `search: scene` a 2D
    plan searches its own box instead (search.scene_search).
    """
    p = params
    if planar:
        return grid_candidates(start, goal, (p.search_x_min, p.search_x_max),
                               start[2] + p.search_lift, p.search_dx, p.search_dz)
    low_z = max(start[2], goal[2])
    box = Box3((p.search_x_min, min(start[1], goal[1]), low_z),
               (p.search_x_max, max(start[1], goal[1]), low_z + p.search_lift))
    return box_candidates(start, goal, box, (p.search_dx, p.search_dy, p.search_dz))


def settings(params, threshold: float, planar: bool) -> PlannerSettings:
    """Return the PlannerSettings of the node's parameters for one request."""
    p = params
    return PlannerSettings(p.control_velocity_x, threshold, settle_time=p.settle_time,
                           batch_size=p.batch_size, prune=p.prune, early_stop=p.early_stop,
                           planar=planar, search=p.search if planar else 'paper',
                           on_no_safe_candidate=p.on_no_safe_candidate,
                           max_acceleration=p.max_acceleration)


def plan_request(predictor, params, start, goal, obstacles, observed: Observed,
                 default_margin: tuple, goal_threshold: float = 0.0, workspace=None,
                 report=None) -> RequestOutcome:
    """Plan one request (module docstring); never raises for a refused or failed plan.

    predictor: any rollout predictor; params: TransportPlannerParams; start, goal [m,
    base_link] (both zero: the paper's); obstacles: BoxObstacles (empty: none known);
    default_margin: (d*_min [m], source) of goals that give none; goal_threshold: the goal's
    margin [m] (0: none); workspace: (low, high) corners [m] start and goal must lie in (None:
    unchecked); report(stage, done, total): progress, called before the prediction and per
    predictor call (an exception it raises, e.g. a cancel, goes through).
    """
    start, goal = endpoints(start, goal)
    report = report or (lambda stage, done=0, total=0: None)
    if workspace is not None:
        for what, point in (('start', start), ('goal', goal)):
            why = outside_workspace(what, point, *workspace)
            if why:
                return RequestOutcome(None, f'refused: {why}', start, goal)
    planar = is_planar(start, goal)
    obstacles = list(obstacles)
    if not obstacles and params.require_obstacles:
        return RequestOutcome(None, 'no obstacles in the goal and none received on '
                              f'{params.obstacles_topic}', start, goal)
    threshold, source = margin(goal_threshold, *default_margin)
    window = max(int(predictor.window), 1)
    observed_sv, what = observation(observed, start, window, params.observation_max_age)
    outcome = RequestOutcome(None, '', start, goal, threshold, source)
    try:
        outcome.obstacles = tuple(check_obstacles(obstacles, start, goal, observed_sv[0][-1]))
        controls = control_points(params, start, goal, planar)
        report(f'predicting from {what}', 0, len(controls))
        outcome.plan = plan_scene(predictor, start, goal, list(outcome.obstacles), observed_sv,
                                  settings(params, threshold, planar), controls,
                                  progress=lambda done, total: report('predicting', done, total))
    except (ValueError, RuntimeError, TimeoutError) as exc:
        kind = 'refused' if isinstance(exc, SceneError) else 'planning failed'
        outcome.message = f'{kind}: {exc}'
        return outcome
    outcome.message = outcome.plan.message
    return outcome
