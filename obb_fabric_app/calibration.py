"""Calibration pairs for the risk margin (obb_fabric_planner.risk), from the twin; no rclpy.

`obb-fabric calibrate collect` draws random scenes (`draw_scene`): fabric A-D, one or two box
obstacles anywhere along the path (x over the whole transport, tops 25-70 mm above the fabric
at rest) or a placement of the coverage work (config/scenarios/placements.yaml), and plans each
with the planner's own search (search.plan, the scene search, every candidate predicted in
full) at every margin of MARGINS, so the candidates refine around each boundary. Executed
once each in the twin with its own seed (the hard-to-estimate factors drawn afresh): first
the candidate the planner chooses at each margin (what a transport runs: on twin 'v2' mostly
the straight path, which the model can mispredict by 100 mm), then, up to `per_scene`, the
other candidates spread evenly over their sorted predicted d_min >= 0 (the decision
boundary and the clearances above it: the planner sends any candidate predicted above the
margin), and the naive path of every margin that sends it (the fallback is sent whatever its
prediction, so what a transport risks includes it: a 'v2' verification scene touched with
it). Until session 4 only candidates predicted in 0..45 mm were executed, which never showed
the straight path's error (issue 14).
A pair is (predicted d_min, observed true-mesh d_min, contact), as the candidate-set
evaluation (obb_fabric_app.candidate_set) records it: the scene observed at rest through
the perception code (trials.observe_at_rest), the execution by trials' own execute_seeds.

Output: JSON lines, one per scene (its pairs, or why it gave none, the twin's physics and the
SHA-256 of the checkpoint that predicted), appended as each scene ends: an interrupted run
rerun with the same file skips the scenes already there; a file of another physics or
checkpoint is refused. Scenes run in a process pool (`workers`). Units: m.

Cost: a pair is one twin execution (its factors drawn afresh, so each settles its own sheet);
a scene's executions run as one vectorized batch (trials.execute_seeds, each member the same
as its single execution); a scene adds one survey at rest (two settled sheets) and one scene
search per margin; the executions dominate (v2: about 12,000 substeps each).
"""

import concurrent.futures
import json
import pathlib

import numpy as np
from tqdm import tqdm

from obb_fabric.cell_geometry import GOAL, START
from obb_fabric.paths import config_dir
from obb_fabric_app.trials import Scenario, case_obstacles, execute_seeds, observe_at_rest
from obb_fabric_planner.planner import PlannerSettings
from obb_fabric_planner.risk import (
    CALIBRATION_VERSION,
    CalibrationError,
    checkpoint_digest,
    decision_margin,
    fit,
    score_losses,
    scores,
)
from obb_fabric_planner.scene_check import SceneError, check_obstacles
from obb_fabric_planner.search import plan
from obb_fabric_predictor.registry import load_predictor
from obb_fabric_sim.cloth import physics_by_name

#: Margins d*_min every scene is planned with [m]: 0, the configured one, and a finer grid where
#: the truth-trained Transformer (sha256 3620558a) separates touching plans (predicted 22-42 mm)
#: from clear ones (61 mm and up) (issue 14, session 5; session 4 went up to 150 mm); the
#: candidate chosen at each is executed.
MARGINS = (0.0, 0.0156, 0.03, 0.04, 0.05, 0.06, 0.075, 0.10)
#: Predicted d_min of the other candidates executed [m]: any a plan could send.
WINDOW = (0.0, np.inf)
#: Obstacle x range (x_min of the box) over the whole path, widths and tops [m].
SCENE_X_MIN = (-0.16, 0.28)
SCENE_WIDTH = (0.06, 0.22)
SCENE_Z_MAX = (-1.375, -1.34)
FABRICS = ('A', 'B', 'C', 'D')
#: Smallest gap between two obstacles of a scene [m].
GAP = 0.06
#: Share of scenes that take a placement of the coverage work instead of a random box.
PLACEMENT_SHARE = 0.25
#: Execution seeds: scene seed * SEED_STRIDE + k (k < SEED_STRIDE).
SEED_STRIDE = 100


def _placements() -> list:
    return list(Scenario.load(config_dir() / 'scenarios' / 'placements.yaml').cases)


def draw_scene(seed: int, fabrics=FABRICS) -> dict:
    """Return scene `seed`: {'seed', 'fabric', 'case' (as trials take it)}.

    fabrics: those drawn from (uniformly); the obstacles do not depend on it.
    """
    rng = np.random.default_rng([14, seed])
    fabric = str(rng.choice(FABRICS))
    fabric = fabric if fabric in fabrics else str(fabrics[seed % len(fabrics)])
    rng.integers(0, 3)  # the margin drawn until session 4 (3 of them): the scenes stay the same
    if rng.uniform() < PLACEMENT_SHARE:
        placements = _placements()
        case = placements[int(rng.integers(len(placements)))]
        case = case if isinstance(case, str) else list(case)
    else:
        boxes, spans = [], []
        for _ in range(int(rng.integers(1, 3))):
            x_min = rng.uniform(*SCENE_X_MIN)
            x_max = x_min + rng.uniform(*SCENE_WIDTH)
            # two boxes closer than the survey's SAME_OBSTACLE would be seen as one
            if any(x_min < b + GAP and x_max > a - GAP for a, b in spans):
                continue
            spans.append((x_min, x_max))
            boxes.append(f'{x_min:.4f},{x_max:.4f},{rng.uniform(*SCENE_Z_MAX):.4f}')
        case = boxes[0] if len(boxes) == 1 else boxes
    return {'seed': int(seed), 'fabric': fabric, 'case': case}


def pick_candidates(predicted, chosen, count: int, window=WINDOW) -> list:
    """Return up to `count` indices: the `chosen` ones first, then spread over `window`.

    chosen: indices always taken (the plans of the margins; any predicted d_min), in order,
    duplicates dropped; the rest are spread evenly over the sorted predicted d_min inside
    `window` [m] (NaN never inside).
    """
    predicted = np.asarray(predicted, float)
    picked = list(dict.fromkeys(int(i) for i in chosen))[:max(count, 0)]
    inside = np.flatnonzero((predicted >= window[0]) & (predicted <= window[1]))
    inside = np.array([i for i in inside[np.argsort(predicted[inside], kind='stable')]
                       if i not in picked], int)
    room = count - len(picked)
    if room > 0 and len(inside):
        spread = np.unique(np.linspace(0, len(inside) - 1, min(room, len(inside))).round())
        picked += [int(i) for i in inside[spread.astype(int)]]
    return picked


_PREDICTOR = {}


def _predictor(spec: str, precision: str):
    if (spec, precision) not in _PREDICTOR:
        import torch
        torch.set_num_threads(1)
        _PREDICTOR[(spec, precision)] = load_predictor(spec, precision=precision)
    return _PREDICTOR[(spec, precision)]


def collect_scene(seed: int, predictor_spec: str, per_scene: int = 8,
                  precision: str = 'float32', fabrics=FABRICS, physics=None) -> dict:
    """Draw, observe, plan and execute one scene; returns its JSON record (module docstring).

    physics: the twin's cloth model (None: obb_fabric_sim.cloth.DEFAULT_PHYSICS). A pair's
    `chosen_at` lists the margins [m] whose plan it is, `straight` says whether its path is the
    straight line (p_c^z at p_s^z) and `t_min` is when its predicted d_min is reached [s].
    """
    physics = physics_by_name(physics).name
    scene = draw_scene(seed, fabrics)
    record = {**scene, 'physics': physics, 'margins': list(MARGINS), 'pairs': []}
    cases = case_obstacles(scene['case'])
    try:
        observed_s, observed_pv, obstacles = observe_at_rest(cases, scene['fabric'], seed,
                                                             physics)
        obstacles = check_obstacles(obstacles, START, GOAL, observed_s[-1])
    except (RuntimeError, SceneError) as error:
        return {**record, 'skipped': str(error)}
    # every margin's search, its candidates pooled by control point (the same point predicts
    # the same d_min in every search: same observation, same predictor)
    pool, chosen_at, naive = {}, {}, {}
    for margin in MARGINS:
        settings = PlannerSettings(clearance_threshold=margin, prune=False)
        search = plan(_predictor(predictor_spec, precision), START, GOAL, obstacles,
                      (observed_s, observed_pv), settings)
        found = search.search
        for index, control in enumerate(found.candidates.control):
            key = tuple(np.round(control, 6))
            if key not in pool:
                # sweep step k joins boxes k and k + 1 (box 0: the last observed one)
                step = int(found.clearance.closest_step[index]) + 1
                pool[key] = (found.candidates[index], float(found.clearance.d_min[index]),
                             float(found.path_lengths[index]),
                             float(found.prediction_times[min(step, len(
                                 found.prediction_times) - 1)]))
            if search.kind == 'candidate' and index == found.chosen:
                chosen_at.setdefault(key, []).append(margin)
        if search.kind == 'none':    # nothing sent (the naive path's swing reaches a box)
            record.setdefault('refused_at', []).append(margin)
        if search.kind == 'naive':   # sent whatever its prediction: its risk is counted too
            height = round(float(search.naive.height), 6)
            naive.setdefault(height, [search.trajectory, float(search.d_min), []])[2].append(
                margin)
    keys = list(pool)
    predicted = np.array([pool[k][1] for k in keys])
    chosen = [keys.index(k) for k in chosen_at]
    # every margin's plan is executed (decision_scores needs them all), whatever per_scene
    picked = [keys[i] for i in pick_candidates(predicted, chosen, max(per_scene, len(chosen)))]
    seeds = [seed * SEED_STRIDE + k for k in range(len(picked))]
    seeds += [seed * SEED_STRIDE + SEED_STRIDE // 2 + j for j in range(len(naive))]
    # the candidates as one batch, each with its own seed (trials.execute_seeds), and the naive
    # path apart: it lasts longer (its hold), and a batch runs every member to the longest end
    outcomes = []
    for trajectories, batch in (([pool[key][0] for key in picked], seeds[:len(picked)]),
                                ([v[0] for v in naive.values()], seeds[len(picked):])):
        if trajectories:
            outcomes += execute_seeds(trajectories, cases, batch, scene['fabric'], physics)
    for key, exec_seed, (d_min, contact) in zip(picked, seeds, outcomes, strict=False):
        _, d_pred, length, t_min = pool[key]
        record['pairs'].append({
            'control': [round(float(v), 5) for v in key], 'path_length': length,
            'chosen': bool(chosen_at.get(key)), 'chosen_at': chosen_at.get(key, []),
            'straight': bool(abs(key[2] - START[2]) < 1e-3), 't_min': t_min,
            'predicted': d_pred, 'observed': float(d_min), 'contact': bool(contact),
            'exec_seed': exec_seed})
    record['naive'] = []
    for (height, (trajectory, d_pred, margins)), exec_seed, (d_min, contact) in zip(
            naive.items(), seeds[len(picked):], outcomes[len(picked):], strict=True):
        record['naive'].append({'height': height, 'path_length': float(trajectory.path_length()),
                                'chosen_at': margins, 'predicted': d_pred,
                                'observed': float(d_min), 'contact': bool(contact),
                                'exec_seed': exec_seed})
    return record


def _run(job):
    return collect_scene(*job)


def _records(path) -> list:
    """Return the records of a collection file (a line cut by an interrupt is ignored)."""
    path = pathlib.Path(path)
    records = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                record = json.loads(line)
                int(record['seed'])
            except (ValueError, KeyError, TypeError):
                continue
            records.append(record)
    return records


def done_seeds(path) -> set:
    """Return the scene seeds already in the output file (a truncated last line is ignored)."""
    return {int(r['seed']) for r in _records(path)}


def _model_digest(predictor_spec: str):
    """Return the SHA-256 of a checkpoint file, None for a named predictor ('rigid', ...)."""
    return checkpoint_digest(predictor_spec) if pathlib.Path(predictor_spec).is_file() else None


def collect(path, seeds, predictor_spec: str, per_scene: int = 8, workers: int = 1,
            precision: str = 'float32', progress: bool = True, fabrics=FABRICS,
            physics=None) -> int:
    """Collect the scenes `seeds` not yet in `path` (JSON lines); returns the pairs added.

    physics: the twin's cloth model (None: its default). Raises ValueError when `path` holds
    scenes of another physics or another checkpoint (pairs of two twins or two models are not
    one calibration).
    """
    physics = physics_by_name(physics).name
    digest = _model_digest(predictor_spec)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    records = _records(path)
    for key, value in (('physics', physics), ('model_sha256', digest)):
        other = {r.get(key) for r in records} - {value}
        if other:
            raise ValueError(f'{path} holds scenes with {key} {sorted(map(str, other))}, not '
                             f'{value}: collect into another file')
    done = {int(r['seed']) for r in records}
    todo = [s for s in seeds if s not in done]
    # a line cut short by an interrupt gets its newline, so the next record starts clean
    if path.is_file() and path.stat().st_size and not path.read_bytes().endswith(b'\n'):
        with open(path, 'a') as f:
            f.write('\n')
    added = 0
    bar = tqdm(total=len(todo), unit='scene', disable=not progress)
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers) as pool, \
            open(path, 'a') as out:
        futures = [pool.submit(_run, (s, predictor_spec, per_scene, precision, fabrics,
                                      physics)) for s in todo]
        try:
            for future in concurrent.futures.as_completed(futures):
                record = {**future.result(), 'model_sha256': digest}
                out.write(json.dumps(record) + '\n')
                out.flush()
                added += len(record['pairs'])
                bar.update(1)
                bar.set_postfix(pairs=added)
        except KeyboardInterrupt:
            for future in futures:
                future.cancel()
            raise
    bar.close()
    return added


def load_pairs(paths) -> dict:
    """Return the pairs of collection files as arrays: predicted, observed [m], contact, ..."""
    rows = []
    for path in paths:
        for line in pathlib.Path(path).read_text().splitlines():
            try:
                record = json.loads(line)
            except ValueError:
                continue
            for pair in record.get('pairs', []):
                rows.append((record['seed'], record['fabric'], pair,
                             record.get('physics') or '', record.get('model_sha256') or ''))
    return {'seed': np.array([r[0] for r in rows], int),
            'fabric': np.array([r[1] for r in rows], str),
            'straight': np.array([bool(r[2].get('straight', False)) for r in rows], bool),
            'predicted': np.array([r[2]['predicted'] for r in rows], float),
            'observed': np.array([r[2]['observed'] for r in rows], float),
            'contact': np.array([r[2]['contact'] for r in rows], bool),
            'chosen': np.array([r[2]['chosen'] for r in rows], bool),
            'physics': np.array([r[3] for r in rows], str),
            'model_sha256': np.array([r[4] for r in rows], str)}


#: Predicted-d_min bins of the fit's diagnostic table [m].
BINS = (-np.inf, 0.0, 0.010, 0.020, 0.030, np.inf)


def fit_pairs(pairs: dict, alpha: float, card: dict, fabric: str | None = None,
              model_sha256: str | None = None) -> dict:
    """Return the calibration (risk.fit) of collected pairs, its card filled in.

    Only pairs with predicted d_min >= 0 count: a candidate predicted to touch is never chosen
    at a margin >= 0, and its error says nothing about the ones that are. The card gets the
    data's counts, the Beta(n + 1 - rank, rank) 95% bound on the margin's true exceedance rate
    (the training-conditional guarantee of split conformal), and per fabric and per predicted
    d_min bin the share of pairs above the margin (the conditioning check). fabric: fit only
    that fabric's pairs (conditioning on it); the groups still show every fabric. model_sha256:
    the checkpoint the pairs' predictions came from (risk.checkpoint_digest), which binds the file.
    Raises ValueError for pairs of two twin physics, or pairs predicted by another checkpoint
    than model_sha256 (files from before these were recorded carry neither and pass).
    """
    from scipy.stats import beta

    physics = sorted(set(pairs['physics']) - {''})
    if len(physics) > 1:
        raise ValueError(f'pairs of several twin physics {physics}: fit one of them')
    others = set(pairs['model_sha256']) - {'', model_sha256}
    if model_sha256 and others:
        raise ValueError(f'pairs predicted by another checkpoint (sha256 '
                         f'{", ".join(sorted(o[:12] for o in others))}, the model is '
                         f'{model_sha256[:12]}): collect with this model')
    usable = pairs['predicted'] >= 0.0
    keep = usable & (pairs['fabric'] == fabric) if fabric else usable
    if not keep.any():
        raise ValueError(f'no pair with a predicted d_min >= 0 (fabric {fabric or "any"})')
    sub = {k: v[keep] for k, v in pairs.items()}
    data = fit(sub['predicted'], sub['observed'], alpha, card, model_sha256)
    every = {k: v[usable] for k, v in pairs.items()}
    s_every = scores(every['predicted'], every['observed'])
    s = scores(sub['predicted'], sub['observed'])
    n, rank = data['n'], data['rank']
    groups = {}
    for name in sorted(set(every['fabric'])):
        groups[f'fabric {name}'] = _group(s_every[every['fabric'] == name], data['quantile'])
    for name, mask in (('straight path', sub['straight']), ('lifted path', ~sub['straight'])):
        if mask.any():
            groups[name] = _group(s[mask], data['quantile'])
    for lo, hi in zip(BINS[:-1], BINS[1:], strict=True):
        m = (sub['predicted'] >= lo) & (sub['predicted'] < hi)
        if m.any():
            groups[f'predicted {lo * 1000:.0f}..{hi * 1000:.0f} mm'] = _group(s[m],
                                                                             data['quantile'])
    data['card'] = {**card, 'pairs': n, 'pairs_collected': int(len(keep)),
                    'fabric': fabric or 'all', 'physics': physics[0] if physics else 'unknown',
                    'scenes': int(len(set(sub['seed']))),
                    'fabrics': sorted(set(sub['fabric'])),
                    'contacts': int(sub['contact'].sum()),
                    'confidence': {'marginal': f'P(contact) <= alpha = {alpha:g} in expectation '
                                   'over calibration sets (exchangeable scenes)',
                                   'exceedance_upper_95': float(beta.ppf(0.95, n + 1 - rank,
                                                                         rank))},
                    'groups': groups}
    return data


def decision_scores(paths, model_sha256: str | None = None) -> tuple:
    """Return ({margin [m]: scores (n,)}, {margin: contacts (n,)}, seeds (n,)) per scene.

    For risk.decision_margin: per collected scene (skipped ones left out) and per margin of
    MARGINS that every scene was planned with, the score predicted - max(observed, 0) [m] of
    the candidate chosen with that margin (NaN where the scene sent the naive path) and
    whether what was sent touched (the naive path's own execution; False for a file from
    before naive paths were executed). Raises
    ValueError for files of several physics or checkpoints, of another checkpoint than
    `model_sha256` (when given), or without any planned scene.
    """
    records = [r for path in paths for r in _records(path) if 'skipped' not in r]
    records = [r for r in records if 'margins' in r]
    if not records:
        raise ValueError('no scene planned at the margins (collect with this version)')
    for key in ('physics', 'model_sha256'):
        values = {str(r.get(key)) for r in records}
        if len(values) > 1:
            raise ValueError(f'scenes of several {key} {sorted(values)}: fit one of them')
    recorded = records[0].get('model_sha256')
    if model_sha256 and recorded and recorded != model_sha256:
        raise ValueError(f'scenes predicted by another checkpoint (sha256 {recorded[:12]}, the '
                         f'model is {model_sha256[:12]}): collect with this model')
    margins = sorted(set.intersection(*(set(r['margins']) for r in records)))
    out, touched = {}, {}
    for margin in margins:
        row, hit = [], []
        for record in records:
            plan = [p for p in record['pairs'] if margin in p.get('chosen_at', [])]
            row.append(float(scores([plan[0]['predicted']], [plan[0]['observed']])[0])
                       if plan else float('nan'))
            plan = plan or [p for p in record.get('naive', []) if margin in p['chosen_at']]
            hit.append(bool(plan and plan[0]['contact']))
        out[margin], touched[margin] = np.array(row), np.array(hit, bool)
    return out, touched, np.array([int(r['seed']) for r in records])


def fit_decision(paths, alpha: float, card: dict, delta: float = 0.05,
                 model_sha256: str | None = None, loss: str = 'contact') -> dict:
    """Return the calibration file's content for the planner's decision rule (Learn then Test).

    risk.decision_margin over decision_scores(paths), the loss of a scene being the contact
    of the candidate sent (`loss` 'contact') or its score above the margin ('score');
    raises CalibrationError (naming the scenes it would need) when no margin is certified.
    """
    if loss not in ('contact', 'score'):
        raise ValueError(f"loss must be 'contact' or 'score', got {loss!r}")
    chosen, touched, seeds = decision_scores(paths, model_sha256)
    margin, rows = decision_margin(
        touched if loss == 'contact' else score_losses(chosen, touched), alpha, delta)
    n = len(seeds)
    if margin is None:
        needed = int(np.ceil(np.log(delta) / np.log(1.0 - alpha)))
        top = rows[0]
        raise CalibrationError(
            f'no margin certified at alpha {alpha:g}, delta {delta:g} over {n} scenes: the '
            f'largest, {top["margin"] * 1000:.1f} mm, has {top["losses"]} losses (p = '
            f'{top["p_value"]:.3g}); alpha {alpha:g} needs no loss in at least {needed} scenes')
    sent = {m: int(np.isfinite(v).sum()) for m, v in chosen.items()}
    event = 'touches' if loss == 'contact' else 'scores above the margin'
    data = {'version': CALIBRATION_VERSION, 'rule': 'learn-then-test', 'loss': loss,
            'margin': margin, 'alpha': alpha, 'delta': delta, 'n': n, 'rank': None,
            'model_sha256': model_sha256, 'table': rows,
            'card': {**card, 'scenes': n, 'seeds': [int(seeds.min()), int(seeds.max())],
                     'candidates_sent': {f'{m * 1000:.1f} mm': k for m, k in sent.items()},
                     'confidence': f'with probability >= {1 - delta:g} over calibration '
                     f'scenes, P(the candidate sent {event}) <= {alpha:g} per transport '
                     '(exchangeable scenes)'}}
    return data


def _group(s, q) -> dict:
    return {'n': int(len(s)), 'above_margin': int(np.sum(s > q)),
            'mean_mm': float(1000 * np.mean(s)), 'max_mm': float(1000 * np.max(s))}
