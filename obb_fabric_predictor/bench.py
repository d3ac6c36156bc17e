"""Rollout latency of a predictor: B candidates in one batch versus one candidate at a time.

Candidates are the paper's transport trajectories with p_c drawn uniformly in ABCD, sampled at
the camera rate from t = 1/13 s to t_g; every rollout starts from the fabric at rest at p_s.
"""

import time

import numpy as np

from obb_fabric.cell_geometry import GOAL, SEARCH_X, SEARCH_Z, START
from obb_fabric.trajectory import TransportTrajectory
from obb_fabric_predictor.baselines import at_rest_observation
from obb_fabric_predictor.rollout import CAMERA_PERIOD


def candidate_futures(n: int, seed: int = 0) -> np.ndarray:
    """Future endpoint states (n, T, 6) of n random transport candidates [m, m/s]."""
    rng = np.random.default_rng(seed)
    controls = np.stack([rng.uniform(*SEARCH_X, n), np.full(n, START[1]),
                         rng.uniform(*SEARCH_Z, n)], -1)
    trajectory = TransportTrajectory(START, controls, GOAL)
    times = np.arange(1, int(np.ceil(trajectory.duration / CAMERA_PERIOD)) + 1) * CAMERA_PERIOD
    positions, velocities, _ = trajectory.sample(times)
    return np.concatenate([positions, velocities], -1)


def _median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return float(np.median(times))


def bench_rollout(predictor, sizes=(25, 1000), repeats: int = 5, max_single: int = 100) -> list:
    """Time batched and per-candidate rollouts; returns one dict per size.

    The per-candidate loop runs over min(B, max_single) candidates and is scaled to B (the
    dict's `single_measured` says how many ran), so 1,000 candidates cost no minutes.
    """
    observed_s, observed_pv = at_rest_observation(START)
    predictor.rollout(observed_s, observed_pv, candidate_futures(2))  # warm-up
    rows = []
    for size in sizes:
        futures = candidate_futures(size)
        batched = _median_seconds(lambda f=futures: predictor.rollout(observed_s, observed_pv, f),
                                  repeats)
        n_single = min(size, max_single)
        started = time.perf_counter()
        for k in range(n_single):
            predictor.rollout(observed_s, observed_pv, futures[k:k + 1])
        single = (time.perf_counter() - started) / n_single * size
        rows.append({'candidates': size, 'steps': futures.shape[1],
                     'batched_ms': 1000 * batched, 'one_at_a_time_ms': 1000 * single,
                     'speedup': single / batched, 'single_measured': n_single})
    return rows
