"""`obb-fabric bench planner`: latency of a whole plan, batched versus a per-candidate loop.

A whole plan = sampling the candidates, predicting the fabric along all of them, the Shapely
clearance and the selection (planner.plan_transport), for the paper's 25 candidates and for a
grid ten times finer per axis (41 x 41 = 1681), against Fig. 10's obstacle. Times are wall-clock
medians [s] in this process (whatever cores it is given).
"""

import os
import statistics
import sys
import time

from obb_fabric.cell_geometry import GOAL, PAPER_CASES, SEARCH_DX, SEARCH_DZ, START
from obb_fabric_planner.candidates import grid_candidates
from obb_fabric_planner.clearance import BoxObstacle
from obb_fabric_planner.planner import PlannerSettings, plan_transport

#: Target latency of a 25-candidate plan on 2 cores [s] (issue 6).
TARGET_25 = 0.050


def _median_time(function, repeats: int) -> float:
    """Return the median wall time [s] of `repeats` calls after one warm-up call."""
    function()
    samples = []
    for _ in range(repeats):
        begin = time.perf_counter()
        function()
        samples.append(time.perf_counter() - begin)
    return statistics.median(samples)


def bench_planner(predictor, repeats: int = 5) -> list:
    """Return one dict per grid: candidates, batched and loop medians [s], their ratio."""
    case = next(c for c in PAPER_CASES if c.name == 'fig10')
    obstacles = [BoxObstacle(case.x_min, case.x_max, case.z_max, case.z_floor)]
    rows = []
    for name, refine in (('paper', 1), ('10x finer', 10)):
        controls = grid_candidates(dx=SEARCH_DX / refine, dz=SEARCH_DZ / refine)

        def run(batch_size, controls=controls):
            return plan_transport(predictor, START, GOAL, controls, obstacles,
                                  settings=PlannerSettings(batch_size=batch_size))

        batched = _median_time(lambda: run(0), repeats)
        loop = _median_time(lambda: run(1), repeats if refine == 1 else 1)
        plan = run(0)
        rows.append({'grid': name, 'candidates': len(controls), 'batched_s': batched,
                     'loop_s': loop, 'speedup': loop / batched,
                     'safe': int(plan.safe.sum()), 'success': plan.success})
    return rows


def print_bench(rows, model: str) -> None:
    """Print the benchmark table and the 25-candidate target."""
    print(f'planner latency, model {model}, {os.cpu_count()} CPUs visible, '
          f'torch threads {_torch_threads()}')
    print(f'{"grid":10s} {"cands":>6s} {"batched ms":>11s} {"loop ms":>10s} {"loop/batched":>13s}'
          f' {"safe":>5s}')
    for row in rows:
        print(f'{row["grid"]:10s} {row["candidates"]:6d} {row["batched_s"] * 1e3:11.1f} '
              f'{row["loop_s"] * 1e3:10.1f} {row["speedup"]:13.1f} {row["safe"]:5d}')
    first = rows[0]['batched_s']
    verdict = 'meets' if first <= TARGET_25 else 'MISSES'
    print(f'25 candidates batched: {first * 1e3:.1f} ms, {verdict} the {TARGET_25 * 1e3:.0f} ms '
          f'target')


def _torch_threads():
    """Return torch's intra-op thread count, or '-' when torch is not loaded."""
    torch = sys.modules.get('torch')
    return torch.get_num_threads() if torch is not None else '-'

