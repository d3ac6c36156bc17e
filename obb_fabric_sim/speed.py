"""Speed of the twin (`obb-fabric bench sim`): simulated seconds per wall second, one core."""

import os
import time

import numpy as np

from obb_fabric.cell_geometry import PAPER_CASES, SETTLE_TIME
from obb_fabric_sim.camera import CameraModel
from obb_fabric_sim.cell import PRESETTLE_TIME, SimCell, run_trial, run_trials
from obb_fabric_sim.cloth import physics_by_name
from obb_fabric_sim.collect import REST_TIME, make_trajectory


def measure_speed(width=280, height=200, repeats=2, models=('v1', 'v2')):
    """Time a Table III case 1 trial with and without the camera for each cloth model.

    Yields report lines, with the ratio of each model's wall time to the first's (same run).
    """
    case = PAPER_CASES[0]
    trajectory = make_trajectory(case.paper_control)
    simulated = REST_TIME + trajectory.duration + SETTLE_TIME
    camera = CameraModel(width=width, height=height)
    baseline = {}
    for model in models:
        cell = SimCell('A', case, 0, camera=camera, endpoint=trajectory.start, physics=model)
        for render in (False, True):
            walls = []
            for seed in range(repeats):
                begin = time.perf_counter()
                run_trial(trajectory, seed=seed, cell=cell, render=render)
                walls.append(time.perf_counter() - begin)
            wall = float(np.median(walls))
            baseline.setdefault(render, wall)
            what = f'physics + camera {width}x{height}' if render else 'physics only'
            yield (f'{model} {what}: a {simulated:.2f} s trial (+ {PRESETTLE_TIME:.1f} s '
                   f'settling) in {wall:.2f} s wall ({(simulated + PRESETTLE_TIME) / wall:.2f} '
                   f'simulated s per wall s; {wall / baseline[render]:.2f} x {models[0]})')
    begin = time.perf_counter()
    frames = 10
    for _ in range(frames):
        cell.render_cloud()
    yield f'camera {width}x{height}: {(time.perf_counter() - begin) / frames * 1e3:.1f} ms/frame'
    yield f'load average (1 min): {os.getloadavg()[0]:.2f}'


def measure_batch(batch=16, singles=3, physics=None):
    """Time case 1's trial as a batch of `batch` seeds (run_trials) against one by one.

    `singles` of the seeds are also executed one by one (run_trial, no camera) in the same
    run; yields report lines with the wall time per execution each way, their ratio, and the
    largest difference of the singles' min_distance from their batch members' [m].
    """
    case = PAPER_CASES[0]
    trajectory = make_trajectory(case.paper_control)
    seeds = list(range(batch))
    begin = time.perf_counter()
    batched = run_trials(trajectory, seeds, case, physics=physics)
    per_batched = (time.perf_counter() - begin) / batch
    begin = time.perf_counter()
    alone = [run_trial(trajectory, case, seed, camera=None, render=False, physics=physics)
             for seed in seeds[:singles]]
    per_single = (time.perf_counter() - begin) / len(alone)
    pairs = list(zip(alone, batched[:len(alone)], strict=True))
    worst = max(abs(a.min_distance - b.min_distance) for a, b in pairs)
    same = all(a.contact == b.contact for a, b in pairs)
    name = physics_by_name(physics).name
    yield (f'{name} batch of {batch} seeds (run_trials): {per_batched:.2f} s wall per execution '
           f'against {per_single:.2f} s one by one ({len(alone)} timed): '
           f'{per_single / per_batched:.2f} x; min_distance within {worst:.1e} m, '
           f'contact {"the same" if same else "DIFFERENT"}')
    yield f'load average (1 min): {os.getloadavg()[0]:.2f}'
