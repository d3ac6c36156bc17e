"""Benchmark: the cropped fabric pipeline vs the paper's whole-frame order, same frames, same run.

Frames are full-resolution organized clouds (1120 x 800) with the fabric, clamp tool, an
obstacle of Table III, the floor and a back wall in view: synthetic (RaycastingScene, sheets of
varied swing and bow at varied endpoint positions) or the clouds of a recorded bag.
"""

import os
import time

import numpy as np

from obb_fabric.cell_geometry import GOAL, PAPER_CASES, START
from obb_fabric_perception.fabric_obb import FabricObbParams, fabric_obb, fabric_obb_naive
from obb_fabric_perception.synthetic_scene import SheetPose, SyntheticCamera, obstacle_box


def synthetic_frames(count: int, seed: int = 0) -> list:
    """Return [(cloud, camera_pose, endpoint, obstacle boxes)] of `count` synthetic frames."""
    rng = np.random.default_rng(seed)
    camera = SyntheticCamera()
    box = obstacle_box(PAPER_CASES[0])
    frames = []
    for i in range(count):
        # Endpoints along the path, above the obstacle's top with the fabric swung clear.
        endpoint = START + (i / max(count - 1, 1)) * (GOAL - START) + [0.0, 0.0, 0.06]
        sheet = SheetPose(endpoint=tuple(endpoint), tilt=rng.uniform(0.0, 0.6),
                          bow=rng.uniform(-0.02, 0.02))
        frames.append((camera.render(sheet, box, seed=i), np.asarray(camera.pose), endpoint,
                       [box]))
    return frames


def recorded_frames(path, count: int) -> list:
    """Return `count` usable frames spread over a recorded bag, as synthetic_frames does."""
    from obb_fabric_perception.offline import bag_frames, bag_obstacles
    boxes = [(o.min_corner(), o.max_corner()) for o in bag_obstacles(path)]
    usable = [(frame.points, frame.pose, frame.endpoint, boxes) for frame in bag_frames(path)
              if frame.error is None and frame.endpoint is not None]
    picks = np.unique(np.linspace(0, len(usable) - 1, count).round().astype(int))
    return [usable[i] for i in picks] if usable else []


def _time(function, frames, repeats: int):
    """Return wall and process CPU times [s] per call, and the first pass's results."""
    times, cpu, results = [], [], []
    for _ in range(repeats):
        for cloud, pose, endpoint, boxes in frames:
            start, start_cpu = time.perf_counter(), time.process_time()
            results.append(function(cloud, pose, endpoint, FabricObbParams(), boxes))
            times.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
    return np.array(times), np.array(cpu), results[:len(frames)]


def run_benchmark(frames: list, naive_frames: int, repeats: int = 5) -> dict:
    """Time both pipelines on `frames` (the naive one on the first `naive_frames`) [ms, mm]."""
    fabric_obb(*frames[0][:3], FabricObbParams(), frames[0][3])      # warm the imports
    fast_times, fast_cpu, fast = _time(fabric_obb, frames, repeats)
    naive_times, naive_cpu, naive = _time(fabric_obb_naive, frames[:naive_frames], 1)
    center, size, theta = [], [], []
    for a, b in zip(fast, naive, strict=False):
        if a.state is None or b.state is None:
            continue
        center.append(1e3 * np.linalg.norm(a.state[:3] - b.state[:3]))
        size.append(1e3 * np.abs(a.state[3:6] - b.state[3:6]).max())
        theta.append(np.degrees(abs(a.state[6] - b.state[6])))
    summary = {
        'frames': len(frames), 'fast_runs': len(fast_times), 'naive_runs': len(naive_times),
        'fast_median_ms': 1e3 * float(np.median(fast_times)),
        'fast_p95_ms': 1e3 * float(np.percentile(fast_times, 95)),
        'naive_median_ms': 1e3 * float(np.median(naive_times)),
        'naive_p95_ms': 1e3 * float(np.percentile(naive_times, 95)),
        # Process CPU time (all threads): what a machine shared with other work inflates less.
        'fast_cpu_median_ms': 1e3 * float(np.median(fast_cpu)),
        'naive_cpu_median_ms': 1e3 * float(np.median(naive_cpu)),
        'load_average': os.getloadavg()[0],
        'cpus': os.cpu_count(),
        'compared': len(center),
        'max_center_diff_mm': float(max(center, default=np.nan)),
        'max_size_diff_mm': float(max(size, default=np.nan)),
        'max_theta_diff_deg': float(max(theta, default=np.nan)),
        'fast_obb_frames': sum(r.state is not None for r in fast),
        'point_counts': [r.point_count for r in fast],
    }
    summary['ratio'] = summary['naive_median_ms'] / summary['fast_median_ms']
    return summary
