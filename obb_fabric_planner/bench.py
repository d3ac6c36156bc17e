"""`obb-fabric bench planner`: latency of a whole plan; paper grid versus scene search.

Part 1 (`bench_search`): the paper's 25-candidate grid and the scene-derived coarse-to-fine
search (search.plan, each with its naive path predicted) side by side on `BENCH_SCENES`:
candidates predicted, boxes predicted, median wall time, the trajectory chosen; the ratio of
the two times in the same run, against `TARGET_RATIO`, and each whole plan against
`TARGET_25`. Part 2 (`bench_planner`), below:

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
    """Return the median wall time [s] of `repeats` calls after a warm-up, and the last result."""
    result = function()
    samples = []
    for _ in range(repeats):
        begin = time.perf_counter()
        result = function()
        samples.append(time.perf_counter() - begin)
    return statistics.median(samples), result


def bench_search(predictor, repeats: int = 5, report=None, clearance_threshold=0.0179) -> list:
    """Return one dict per scene and search: candidates, boxes predicted, median [s], choice.

    report(row): called as soon as a row is measured. d*_min: the cell's margin.
    """
    from obb_fabric_planner.search import plan
    rows = []
    for name, boxes in BENCH_SCENES:
        obstacles = [BoxObstacle(*box) for box in boxes]
        for search in ('paper', 'scene'):
            settings = PlannerSettings(clearance_threshold=clearance_threshold, search=search)
            wall, result = _median_time(lambda s=settings, o=obstacles: plan(
                predictor, START, GOAL, o, settings=s), repeats)
            predicted = result.search.predicted[:, 1:, 0]
            rows.append({'scene': name, 'search': search, 'wall_s': wall,
                         'candidates': len(result.search.candidates),
                         'boxes': int(np.isfinite(predicted).sum()), 'kind': result.kind,
                         'success': result.success, 'path_length': result.path_length,
                         'naive_path_length': result.naive.path_length,
                         'd_min': result.d_min})
            if report is not None:
                report(rows[-1])
    return rows


def print_search_header() -> None:
    """Print part 1's header."""
    print(f'{"scene":10s} {"search":6s} {"cands":>5s} {"boxes":>6s} {"wall ms":>8s} '
          f'{"chosen":>9s} {"path mm":>8s} {"naive mm":>8s} {"d_min mm":>8s}', flush=True)


def print_search_row(row) -> None:
    """Print one scene's row of part 1."""
    print(f'{row["scene"]:10s} {row["search"]:6s} {row["candidates"]:5d} {row["boxes"]:6d} '
          f'{row["wall_s"] * 1e3:8.1f} {row["kind"]:>9s} {row["path_length"] * 1e3:8.1f} '
          f'{row["naive_path_length"] * 1e3:8.1f} {row["d_min"] * 1e3:8.1f}', flush=True)


def print_search_verdict(rows) -> None:
    """Print the scene search's cost against the paper grid's and both against TARGET_25."""
    paper = [r['wall_s'] for r in rows if r['search'] == 'paper']
    scene = [r['wall_s'] for r in rows if r['search'] == 'scene']
    ratios = [b / a for a, b in zip(paper, scene, strict=True)]
    ratio = statistics.median(ratios)
    shorter = sum(b['path_length'] < a['path_length'] - 1e-6
                  for a, b in zip(rows[::2], rows[1::2], strict=True))
    print(f'scene / paper wall time: median {ratio:.2f} (per scene '
          f'{", ".join(f"{r:.2f}" for r in ratios)}), '
          f'{"meets" if ratio <= TARGET_RATIO else "MISSES"} the {TARGET_RATIO}x target; '
          f'shorter path in {shorter} of {len(ratios)} scenes')
    for name, times in (('paper grid', paper), ('scene search', scene)):
        median = statistics.median(times)
        print(f'whole plan, {name}: median {median * 1e3:.1f} ms over the scenes, '
              f'{"meets" if median <= TARGET_25 else "MISSES"} the '
              f'{TARGET_25 * 1e3:.0f} ms target', flush=True)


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
        batched, plan = _median_time(lambda run=run: run(0), times)
        sample = controls[np.linspace(0, len(controls) - 1, min(LOOP_SAMPLE, len(controls)))
                          .round().astype(int)]
        loop, _ = _median_time(lambda run=run, sample=sample: run(1, sample), times)
        loop *= len(controls) / len(sample)
        unpruned, _ = _median_time(lambda run=run: run(0, prune=False), times)
        lazy, lazy_plan = _median_time(lambda run=run: run(0, early_stop=True), times)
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

