"""Candidate-set evaluation: how well a predictor's d_min ranks the planner's candidates.

Open-loop figures (Table II) did not pick the model that collides least in closed loop (twice,
docs/results.md). What the planner needs from a predictor is the predicted clearance d_min of
its candidates near the obstacle, where the decision between safe and unsafe is made. This
measures exactly that, on held-out scenes:

- `build`: for each scene (an obstacle drawn with the scene's seed, the paper's grid of 25
  control points), the twin observes the fabric at rest through the perception code
  (obb_fabric_app.trials.observe_at_rest: the boxes and the detected obstacle a plan gets), then
  executes every candidate once with that seed's hard-to-estimate factors, and records the
  true mesh's smallest clearance (the observed d_min of the closed-loop trials).
- `evaluate`: the predictor's d_min of every candidate, by the planner's own code
  (plan_transport without pruning), against the observed one, over the candidates *next to
  the obstacle* (observed d_min below NEAR [m], contacts included). Both are clipped at 0 (a
  predicted sweep into the obstacle and a mesh pressed into it are both a touch; their depths
  are not comparable). Reported: the RMS and mean error (predicted - observed; positive =
  optimistic, the dangerous sign), and the number of candidates that touched while their
  prediction cleared the margin d*_min (a plan could pick them).

Units: m in the arrays, mm in the summary; base_link.
"""

import concurrent.futures
import json
import pathlib

import numpy as np

from obb_fabric.cell_geometry import CLEARANCE_THRESHOLD, GOAL, START
from obb_fabric.clearance import BoxObstacle
from obb_fabric.trajectory import TransportTrajectory
from obb_fabric_app.trials import observe_at_rest
from obb_fabric_planner.candidates import grid_candidates
from obb_fabric_planner.planner import PlannerSettings, plan_transport
from obb_fabric_sim.cell import run_trial
from obb_fabric_sim.cloth import physics_by_name
from obb_fabric_sim.scene import parse_obstacle

#: Candidates count as next to the obstacle when their observed d_min is below this [m].
NEAR = 0.060
#: Obstacles of the held-out scenes: x_min, width and top height ranges [m] (around the
#: paper's cases: obstacles the fabric must be lifted over, tops 40-70 mm above the fabric's
#: lowest point at rest).
SCENE_X_MIN = (0.13, 0.22)
SCENE_WIDTH = (0.08, 0.22)
SCENE_Z_MAX = (-1.37, -1.34)
#: Scene ranges (x_min, width, z_max), each (low, high) [m]: 'paper', the ranges above; 'v2',
#: taller and narrower obstacles that stay clear of the start, for twin 'v2', whose fabric
#: swings back and up while it moves and clears the 'paper' scenes' mid-cell obstacles by
#: 100-180 mm with every grid candidate (scenes 2101, 2102), so that none is near them;
#: 'v2_goal', low boxes just before the goal, where the fabric swings forward as the endpoint
#: stops (on 'v2' the shipped Transformer's straight path was ~100 mm optimistic there in
#: issue 14's calibration scenes).
SCENE_RANGES = {'paper': (SCENE_X_MIN, SCENE_WIDTH, SCENE_Z_MAX),
                'v2': ((0.08, 0.18), (0.06, 0.12), (-1.26, -1.22)),
                'v2_goal': ((-0.18, -0.08), (0.06, 0.14), (-1.37, -1.33))}


def draw_scene(seed: int, ranges: str = 'paper') -> str:
    """Return the obstacle 'XMIN,XMAX,ZMAX' [m] of held-out scene `seed` (SCENE_RANGES[ranges])."""
    if ranges not in SCENE_RANGES:
        raise ValueError(f'scene ranges {ranges!r}: one of {", ".join(SCENE_RANGES)}')
    x_range, width, z_max = SCENE_RANGES[ranges]
    rng = np.random.default_rng(seed)
    x_min = rng.uniform(*x_range)
    return f'{x_min:.4f},{x_min + rng.uniform(*width):.4f},{rng.uniform(*z_max):.4f}'


def _execute(job):
    start, control, goal, obstacle, seed, fabric, physics = job
    trajectory = TransportTrajectory(start, np.atleast_2d(control), goal)[0]
    result = run_trial(trajectory, parse_obstacle(obstacle), seed=seed, fabric=fabric,
                       render=False, camera=None, physics=physics)
    return float(result.min_distance), bool(result.contact)


def build(seeds, fabric: str = 'A', workers: int = 1, progress=print, physics=None,
          ranges: str = 'paper') -> dict:
    """Observe and execute every grid candidate of each scene seed; returns the arrays.

    physics: the twin's cloth model (None: cloth.DEFAULT_PHYSICS); ranges: the scenes'
    SCENE_RANGES; both names are kept in the arrays ('physics', 'ranges').
    """
    physics = physics_by_name(physics).name
    controls = grid_candidates()
    out = {k: [] for k in SCENE_ARRAYS}
    for seed in seeds:
        obstacle = draw_scene(seed, ranges)
        observed_s, observed_pv, detected = observe_at_rest(parse_obstacle(obstacle), fabric,
                                                            seed, physics)
        jobs = [(START, c, GOAL, obstacle, seed, fabric, physics) for c in controls]
        with concurrent.futures.ProcessPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(_execute, jobs))
        out['seed'].append(seed)
        out['obstacle'].append([float(v) for v in obstacle.split(',')])
        out['detected'].append([detected[0].x_min, detected[0].x_max, detected[0].z_max])
        out['observed_s'].append(observed_s)
        out['observed_pv'].append(observed_pv)
        out['d_min'].append([r[0] for r in results])
        out['contact'].append([r[1] for r in results])
        if progress:
            near = np.sum(np.array(out['d_min'][-1]) < NEAR)
            progress(f'scene {seed} ({obstacle}): {near} of {len(controls)} candidates near, '
                     f'{sum(out["contact"][-1])} contacts')
    data = {k: np.asarray(v) for k, v in out.items()}
    data['controls'] = controls
    data['fabric'] = np.asarray(fabric)
    data['physics'] = np.asarray(physics)
    data['ranges'] = np.asarray(ranges)
    return data


def save(path, data: dict) -> pathlib.Path:
    """Write a candidate set (npz)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'wb') as f:
        np.savez_compressed(f, **data)
    return path


#: Arrays of a candidate set with one row per scene (the rest describe the whole set).
SCENE_ARRAYS = ('seed', 'obstacle', 'detected', 'observed_s', 'observed_pv', 'd_min', 'contact')


def load(*paths) -> dict:
    """Read one candidate set written by `save`, or several built alike as one (their scenes).

    Sets of other candidates, fabrics, twin physics or scene ranges, or a scene seed twice,
    raise ValueError. A set without 'ranges' (written before they were kept) is 'paper'.
    """
    sets = []
    for path in map(pathlib.Path, paths):
        if not path.is_file():
            raise FileNotFoundError(f'candidate set not found: {path}')
        with np.load(path, allow_pickle=False) as z:
            sets.append({'ranges': np.asarray('paper'), **{k: z[k] for k in z.files}})
    if not sets:
        raise ValueError('no candidate set given')
    first = sets[0]
    for path, data in zip(paths[1:], sets[1:], strict=True):
        for key in set(first) - set(SCENE_ARRAYS) | set(data) - set(SCENE_ARRAYS):
            if key not in first or key not in data or not np.array_equal(first[key], data[key]):
                raise ValueError(f"candidate set {path}: its {key!r} differs from {paths[0]}'s")
    merged = {**first, **{k: np.concatenate([d[k] for d in sets]) for k in SCENE_ARRAYS}}
    if len(np.unique(merged['seed'])) < len(merged['seed']):
        raise ValueError('candidate sets: a scene seed appears twice')
    return merged


def predicted_d_min(predictor, data: dict, threshold: float) -> np.ndarray:
    """Return the planner's predicted d_min (scenes, candidates) [m] of every candidate."""
    settings = PlannerSettings(clearance_threshold=threshold, prune=False)
    out = []
    for k in range(len(data['seed'])):
        x_min, x_max, z_max = data['detected'][k]
        plan = plan_transport(predictor, START, GOAL, data['controls'],
                              [BoxObstacle(x_min, x_max, z_max)],
                              (data['observed_s'][k], data['observed_pv'][k]), settings)
        out.append(plan.clearance.d_min)
    return np.array(out)


def score(predicted, observed, contact, threshold: float, near: float = NEAR) -> dict:
    """Candidate-set figures of predicted vs observed d_min (same shapes) [m] -> mm.

    Over the candidates whose observed d_min < near: RMS and mean of (max(predicted, 0) -
    max(observed, 0)), and how many touched (contact) although predicted d_min > threshold.
    """
    predicted, observed = np.asarray(predicted, float), np.asarray(observed, float)
    contact = np.asarray(contact, bool)
    mask = observed < near
    if not mask.any():
        raise ValueError(f'no candidate with an observed d_min below {near * 1000:.0f} mm')
    error = np.maximum(predicted[mask], 0.0) - np.maximum(observed[mask], 0.0)
    return {'rms_mm': float(1000 * np.sqrt(np.mean(error**2))),
            'bias_mm': float(1000 * np.mean(error)),
            'near': int(mask.sum()), 'contacts': int(contact[mask].sum()),
            'unsafe_cleared': int(np.sum(contact & (predicted > threshold))),
            'threshold_mm': 1000 * threshold}


def evaluate(predictor, data: dict, threshold: float | None = None) -> dict:
    """Candidate-set figures of `predictor` on a built set (module docstring)."""
    threshold = CLEARANCE_THRESHOLD if threshold is None else threshold
    predicted = predicted_d_min(predictor, data, threshold)
    return {**score(predicted, data['d_min'], data['contact'], threshold),
            'scenes': int(len(data['seed'])), 'predicted_d_min': predicted.tolist()}


def summary_json(name: str, result: dict) -> str:
    """One JSON line of a model's candidate-set figures (without the per-candidate values)."""
    return json.dumps({'model': name, **{k: v for k, v in result.items()
                                         if k != 'predicted_d_min'}})
