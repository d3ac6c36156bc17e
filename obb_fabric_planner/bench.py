"""`obb-fabric bench planner`: latency of a whole plan; paper grid versus scene search.

Part 1 (`bench_search`): the paper's 25-candidate grid and the scene-derived coarse-to-fine
search (search.plan, each with its naive path predicted) side by side on `BENCH_SCENES`, each
way of evaluating them (`SEARCH_VARIANTS`: every candidate, shortest first with early stop,
the naive path riding the first call or in its own; `--variants` picks some), at d*_min
(`--clearance`, default the model's calibrated margin): candidates, candidates evaluated,
boxes predicted, median wall and CPU time (the process's, which other jobs inflate less than
the wall time), the trajectory chosen, and the 10x finer grid's shortest safe
path (`fine_reference`); the ratios of the times in the same run against `TARGET_RATIO`,
and each whole plan against `TARGET_25`. Part 2 (`bench_planner`), below:

A whole plan = sampling the candidates, predicting the fabric along all of them, the Shapely
clearance and the selection (planner.plan_transport), for the paper's 25 candidates and for a
grid ten times finer per axis (41 x 41 = 1681), against Fig. 10's obstacle, with the planner's
defaults (pruning on: planner.PlannerSettings.prune); the unpruned column is the same batched
plan predicting every candidate to the end. Times are wall-clock
medians [s] in this process (whatever cores it is given). The per-candidate loop over the fine
grid is timed on an evenly spaced sample of `LOOP_SAMPLE` candidates and scaled to all of them
(each candidate costs the same), so that a learned model's loop does not take minutes. The
early-stop column is the batched plan evaluated shortest first in chunks
(planner.PlannerSettings.early_stop), with the number of candidates it evaluated.
"""

import os
import statistics
import sys
import time

import numpy as np

from obb_fabric.cell_geometry import GOAL, PAPER_CASES, SEARCH_DX, SEARCH_DZ, START
from obb_fabric.clearance import BoxObstacle
from obb_fabric_planner.candidates import grid_candidates
from obb_fabric_planner.planner import PlannerSettings, plan_transport
from obb_fabric_planner.search import COARSE_POINTS, peak_acceleration, plan, scene_box
from obb_fabric_predictor.baselines import at_rest_observation

#: Target latency of a whole plan on 2 cores [s] (issues 6 and 13).
TARGET_25 = 0.050
#: The scene search may cost at most this many times the paper grid's plan (issue 13).
TARGET_RATIO = 1.5
#: Scenes of part 1 [m]: (name, [(x_min, x_max, z_max), ...]).
BENCH_SCENES = (
    ('fig10', [(0.1755, 0.3727, -1.3481)]),
    ('mid-path', [(-0.05, 0.10, -1.35)]),
    ('near goal', [(-0.13, -0.05, -1.345)]),
    ('two', [(0.18, 0.30, -1.345), (-0.10, 0.0, -1.335)]),
    ('case1+20', [(0.1746, 0.3821, -1.3283)]),
)
#: Candidates the per-candidate loop is timed on when a grid is larger [count].
LOOP_SAMPLE = 50


def _median_time(function, repeats: int) -> tuple:
    """Return the median wall and CPU times [s] of `repeats` calls, and the last result.

    One warm-up call first. CPU: this process's (all its threads), which other jobs inflate
    less than the wall time.
    """
    result = function()
    walls, cpus = [], []
    for _ in range(repeats):
        begin, begin_cpu = time.perf_counter(), time.process_time()
        result = function()
        walls.append(time.perf_counter() - begin)
        cpus.append(time.process_time() - begin_cpu)
    return statistics.median(walls), statistics.median(cpus), result


class _OwnCalls:
    """A predictor behind a plain object, so that the naive path gets its own call.

    As before planner.Rider, which rides only a WindowedPredictor.
    """

    def __init__(self, predictor):
        self.predictor, self.window = predictor, predictor.window

    def rollout(self, observed_s, observed_pv, future_pv, stop=None):
        """Return the wrapped predictor's rollout."""
        return self.predictor.rollout(observed_s, observed_pv, future_pv, stop=stop)


#: Part 1's ways of planning, side by side: (label, PlannerSettings fields, naive path in its
#: own call). 'sf' = shortest first with early stop (planner.PlannerSettings.early_stop: 1
#: candidate, then doubling chunks; 'sf5': chunks of 5); 'scene-sf' is the
#: transport_planner's default; 'own': the naive path predicted alone and in full.
SEARCH_VARIANTS = (
    ('paper', {'search': 'paper'}, False),
    ('paper-sf', {'search': 'paper', 'early_stop': True}, False),
    ('scene', {'search': 'scene'}, False),
    ('scene-sf', {'search': 'scene', 'early_stop': True}, False),
    ('scene-sf5', {'search': 'scene', 'early_stop': True, 'batch_size': 5}, False),
    ('scene-sf-own', {'search': 'scene', 'early_stop': True}, True),
)
#: The reference of part 1: the scene box's grid this many times finer per axis [count].
FINE_FACTOR = 10
#: Candidates per predictor call of that reference (shortest first, early stop) [count].
FINE_CHUNK = 25


def fine_reference(predictor, obstacles, clearance_threshold: float):
    """Return the shortest predicted-safe path [m] of the scene box's 10x finer grid (NaN: none).

    Evaluated shortest first in chunks (the same shortest safe path as predicting all 1681).
    """
    settings = PlannerSettings(clearance_threshold=clearance_threshold, early_stop=True,
                               batch_size=FINE_CHUNK, exact_closest=False)
    observed = at_rest_observation(START, window=max(predictor.window, 1))
    box = scene_box(START, GOAL, obstacles, observed[0][-1], clearance_threshold)
    points = FINE_FACTOR * (COARSE_POINTS - 1) + 1
    fine = box.grid(points, points)
    fine = fine[peak_acceleration(START, fine, GOAL, settings.control_velocity_x)
                <= settings.max_acceleration]
    reference = plan_transport(predictor, START, GOAL, fine, obstacles, observed, settings)
    return float(reference.path_lengths[reference.chosen]) if reference.success else np.nan


def bench_search(predictor, repeats: int = 5, report=None, clearance_threshold=0.0179,
                 variants=None) -> list:
    """Return one dict per scene and variant: candidates, evaluated, boxes, medians [s], choice.

    variants: labels of SEARCH_VARIANTS (None: all). report(row): called as soon as a row is
    measured. clearance_threshold: d*_min [m]. Each scene's last row also holds
    `fine_path_length` (fine_reference).
    """
    chosen = [v for v in SEARCH_VARIANTS if variants is None or v[0] in variants]
    unknown = set(variants or ()) - {label for label, *_ in SEARCH_VARIANTS}
    if unknown or not chosen:
        raise ValueError(f'unknown variants {sorted(unknown) or variants}: choose from '
                         f'{[label for label, *_ in SEARCH_VARIANTS]}')
    rows = []
    for name, boxes in BENCH_SCENES:
        obstacles = [BoxObstacle(*box) for box in boxes]
        for label, fields, own_call in chosen:
            settings = PlannerSettings(clearance_threshold=clearance_threshold, **fields)
            runner = _OwnCalls(predictor) if own_call else predictor
            wall, cpu, result = _median_time(lambda s=settings, o=obstacles, r=runner: plan(
                r, START, GOAL, o, settings=s), repeats)
            predicted = result.search.predicted[:, 1:, 0]
            rows.append({'scene': name, 'search': label, 'wall_s': wall, 'cpu_s': cpu,
                         'candidates': len(result.search.candidates),
                         'evaluated': int(np.isfinite(result.search.clearance.d_min).sum()),
                         'boxes': int(np.isfinite(predicted).sum()), 'kind': result.kind,
                         'success': result.success, 'path_length': result.path_length,
                         'naive_path_length': result.naive.path_length,
                         'd_min': result.d_min, 'fine_path_length': None})
            if label == chosen[-1][0]:
                rows[-1]['fine_path_length'] = fine_reference(predictor, obstacles,
                                                              clearance_threshold)
            if report is not None:
                report(rows[-1])
    return rows


def print_search_header() -> None:
    """Print part 1's header."""
    print(f'{"scene":10s} {"search":12s} {"cands":>5s} {"eval":>4s} {"boxes":>6s} '
          f'{"wall ms":>8s} {"cpu ms":>8s} {"chosen":>9s} {"path mm":>8s} {"naive mm":>8s} '
          f'{"d_min mm":>8s} {"fine mm":>8s}', flush=True)


def print_search_row(row) -> None:
    """Print one scene's row of part 1 (the 10x finer grid's shortest safe path on its last)."""
    fine = row['fine_path_length']
    fine = '' if fine is None else f'{fine * 1e3:8.1f}'
    print(f'{row["scene"]:10s} {row["search"]:12s} {row["candidates"]:5d} '
          f'{row["evaluated"]:4d} {row["boxes"]:6d} {row["wall_s"] * 1e3:8.1f} '
          f'{row["cpu_s"] * 1e3:8.1f} {row["kind"]:>9s} {row["path_length"] * 1e3:8.1f} '
          f'{row["naive_path_length"] * 1e3:8.1f} {row["d_min"] * 1e3:8.1f} {fine}', flush=True)


def print_search_verdict(rows) -> None:
    """Print each variant's whole plan against TARGET_25, and scene against paper grid."""
    by = {}
    for row in rows:
        by.setdefault(row['search'], []).append(row)
    for label in by:
        median = statistics.median(r['wall_s'] for r in by[label])
        cpu = statistics.median(r['cpu_s'] for r in by[label])
        print(f'whole plan, {label}: median {median * 1e3:.1f} ms over the scenes (CPU '
              f'{cpu * 1e3:.1f} ms), {"meets" if median <= TARGET_25 else "MISSES"} the '
              f'{TARGET_25 * 1e3:.0f} ms target', flush=True)
    for scene, paper in (('scene', 'paper'), ('scene-sf', 'paper-sf'), ('scene-sf', 'paper')):
        if scene not in by or paper not in by:
            continue
        ratios = [b['wall_s'] / a['wall_s'] for a, b in zip(by[paper], by[scene], strict=True)]
        ratio = statistics.median(ratios)
        shorter = sum(b['path_length'] < a['path_length'] - 1e-6
                      for a, b in zip(by[paper], by[scene], strict=True))
        print(f'{scene} / {paper} wall time: median {ratio:.2f} (per scene '
              f'{", ".join(f"{r:.2f}" for r in ratios)}), '
              f'{"meets" if ratio <= TARGET_RATIO else "MISSES"} the {TARGET_RATIO}x target; '
              f'shorter path in {shorter} of {len(ratios)} scenes')
    fine = {r['scene']: r['fine_path_length'] for r in rows if r['fine_path_length'] is not None}
    gaps = [(r['path_length'] - fine[r['scene']]) * 1e3 for r in by.get('scene-sf', ())
            if r['kind'] == 'candidate' and np.isfinite(fine[r['scene']])]
    if gaps:
        print(f"scene-sf path - the 10x finer grid's shortest safe path: "
              f'{", ".join(f"{g:+.1f}" for g in gaps)} mm, '
              f'{"within" if max(gaps) <= 2.0 else "NOT within"} 2 mm', flush=True)


def bench_planner(predictor, repeats: int = 5, report=None) -> list:
    """Return one dict per grid: candidates, batched and loop medians [s], their ratio.

    report(row): called as soon as a grid's row is measured.
    """
    case = next(c for c in PAPER_CASES if c.name == 'fig10')
    obstacles = [BoxObstacle(case.x_min, case.x_max, case.z_max, case.z_floor)]
    rows = []
    for name, refine in (('paper', 1), ('10x finer', 10)):
        controls = grid_candidates(dx=SEARCH_DX / refine, dz=SEARCH_DZ / refine)

        def run(batch_size, controls=controls, early_stop=False, prune=True):
            return plan_transport(predictor, START, GOAL, controls, obstacles,
                                  settings=PlannerSettings(batch_size=batch_size, prune=prune,
                                                           early_stop=early_stop))

        # The fine grid is timed once: with a learned model one plan takes seconds.
        times = repeats if refine == 1 else 1
        batched, _, plan = _median_time(lambda run=run: run(0), times)
        sample = controls[np.linspace(0, len(controls) - 1, min(LOOP_SAMPLE, len(controls)))
                          .round().astype(int)]
        loop, _, _ = _median_time(lambda run=run, sample=sample: run(1, sample), times)
        loop *= len(controls) / len(sample)
        unpruned, _, _ = _median_time(lambda run=run: run(0, prune=False), times)
        lazy, _, lazy_plan = _median_time(lambda run=run: run(0, early_stop=True), times)
        rows.append({'grid': name, 'candidates': len(controls), 'batched_s': batched,
                     'loop_s': loop, 'loop_sampled': len(sample) < len(controls),
                     'speedup': loop / batched, 'unpruned_s': unpruned,
                     'safe': int(plan.safe.sum()),
                     'success': plan.success, 'early_stop_s': lazy,
                     'early_stop_evaluated': int((~np.isnan(lazy_plan.clearance.d_min)).sum())})
        if report is not None:
            report(rows[-1])
    return rows


def print_header(model: str, precision: str = 'float32') -> None:
    """Print the benchmark's set-up."""
    print(f'planner latency, model {model} ({precision}), {os.cpu_count()} CPUs visible, '
          f'torch threads {_torch_threads()}, load average {os.getloadavg()[0]:.1f}')


def print_grid_header() -> None:
    """Print part 2's table header."""
    print(f'{"grid":10s} {"cands":>6s} {"batched ms":>11s} {"loop ms":>10s} {"loop/batched":>13s}'
          f' {"unpruned ms":>12s} {"safe":>5s} {"early-stop ms (evaluated)":>26s}', flush=True)


def print_row(row) -> None:
    """Print one grid's row (loop times marked ~ when scaled from a sample)."""
    mark = '~' if row['loop_sampled'] else ' '
    print(f'{row["grid"]:10s} {row["candidates"]:6d} {row["batched_s"] * 1e3:11.1f} '
          f'{mark}{row["loop_s"] * 1e3:9.1f} {row["speedup"]:13.1f} '
          f'{row["unpruned_s"] * 1e3:12.1f} {row["safe"]:5d} '
          f'{row["early_stop_s"] * 1e3:18.1f} ({row["early_stop_evaluated"]:4d})', flush=True)


def print_verdict(rows) -> None:
    """Print the 25-candidate latency against its target."""
    first, unpruned = rows[0]['batched_s'], rows[0]['unpruned_s']
    verdict = 'meets' if first <= TARGET_25 else 'MISSES'
    print(f'25 candidates batched: {first * 1e3:.1f} ms ({unpruned / first:.2f}x faster than '
          f'unpruned), {verdict} the {TARGET_25 * 1e3:.0f} ms target')


def _torch_threads():
    """Return torch's intra-op thread count, or '-' when torch is not loaded."""
    torch = sys.modules.get('torch')
    return torch.get_num_threads() if torch is not None else '-'

