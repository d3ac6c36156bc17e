"""A toy fabric for tests and benchmarks: a rigid plate swinging under the endpoint.

Not the digital twin: a damped pendulum plate hinged at the attach point, driven by the
endpoint's acceleration and by quadratic air drag on its face, sampled at the camera rate
along the paper's transport trajectories (p_c drawn in ABCD). It gives sequences with the right
shapes, units and a learnable dependence on the future endpoint motion, in milliseconds.
"""

import numpy as np

from obb_fabric.cell_geometry import (
    AT_REST_THICKNESS,
    FABRIC_ATTACH_OFFSET,
    FABRIC_SIZES,
    GOAL,
    SEARCH_X,
    SEARCH_Z,
    START,
)
from obb_fabric.trajectory import TransportTrajectory
from obb_fabric_predictor.dataset import FabricDataset, assign_splits
from obb_fabric_predictor.rollout import CAMERA_PERIOD

#: Fabric A's width and height [m] (paper V-A).
FABRIC_A_WIDTH, FABRIC_A_HEIGHT = FABRIC_SIZES['M']

GRAVITY = 9.81
#: Drag gain of the toy plate [1/m] (tilt ~35 deg at 0.8 m/s, like fabric A) and damping [1/s].
DRAG_GAIN = 8.0
DAMPING = 2.0
#: Frames at rest before the motion starts and after it ends.
REST_FRAMES = 6


def plate_state(endpoint, tilt, height=FABRIC_A_HEIGHT) -> np.ndarray:
    """Box S (..., 7) of the plate hanging from `endpoint` (..., 3) with `tilt` [rad].

    A positive tilt swings the lower edge towards +x (trailing a motion along -x): theta = pi/2
    + tilt.
    """
    endpoint, tilt = np.asarray(endpoint, float), np.asarray(tilt, float)
    top = endpoint + FABRIC_ATTACH_OFFSET
    center = top + 0.5 * height * np.stack([np.sin(tilt), 0 * tilt, -np.cos(tilt)], -1)
    size = np.broadcast_to([height, FABRIC_A_WIDTH, AT_REST_THICKNESS], tilt.shape + (3,))
    return np.concatenate([center, size, (np.pi / 2 + tilt)[..., None]], -1)


def simulate(positions, velocities, accelerations, dt, height=FABRIC_A_HEIGHT) -> np.ndarray:
    """Tilt (T,) [rad] of the plate along an endpoint trajectory sampled every dt [s]."""
    length = 0.5 * height
    tilt, rate = 0.0, 0.0
    out = np.empty(len(positions))
    for k in range(len(positions)):
        air = -velocities[k, 0]  # air velocity relative to the plate, along +x for a -x motion
        torque = (-GRAVITY * np.sin(tilt) - accelerations[k, 0] * np.cos(tilt)
                  + DRAG_GAIN * length * air * abs(air) * np.cos(tilt) ** 2) / length
        rate += dt * (torque - DAMPING * rate)
        tilt += dt * rate
        out[k] = tilt
    return out


def plate_points(state, n_points: int, rng) -> np.ndarray:
    """n_points (n_points, 3) spread over the plate of box `state` (7,) [m]."""
    ex = np.array([np.cos(state[6]), 0.0, np.sin(state[6])])
    u = rng.uniform(-0.5, 0.5, (n_points, 2))
    return (state[:3] + u[:, :1] * state[3] * ex
            + u[:, 1:] * state[4] * np.array([0.0, 1.0, 0.0])).astype(np.float32)


def synthetic_dataset(n_trajectories: int, seed: int = 0, val_fraction: float = 0.15,
                      test_fraction: float = 0.15, noise: float = 0.001,
                      n_points: int = 64) -> FabricDataset:
    """Return a FabricDataset of toy trajectories (camera rate; box noise `noise` [m, rad])."""
    rng = np.random.default_rng(seed)
    controls = np.stack([rng.uniform(*SEARCH_X, n_trajectories),
                         np.full(n_trajectories, START[1]),
                         rng.uniform(*SEARCH_Z, n_trajectories)], -1)
    rows = []
    dt = 0.002
    substeps = int(round(CAMERA_PERIOD / dt))
    for k, control in enumerate(controls):
        trajectory = TransportTrajectory(START, control, GOAL)
        times = np.arange(-REST_FRAMES * CAMERA_PERIOD,
                          trajectory.duration + REST_FRAMES * CAMERA_PERIOD, dt / 1.0)
        times = times[: len(times) // substeps * substeps]
        p, v, a = trajectory.sample(times)
        tilt = simulate(p, v, a, dt)[::substeps]
        p, v = p[::substeps], v[::substeps]
        state = plate_state(p, tilt) + rng.normal(0, noise, (len(p), 7))
        for i in range(len(p)):
            rows.append((k, i * CAMERA_PERIOD, state[i], np.concatenate([p[i], v[i]]),
                         plate_points(state[i], n_points, rng)))
    traj, time, state, pv, points = (np.array([r[i] for r in rows]) for i in range(5))
    return FabricDataset(state, pv, time, traj, points,
                         [f'synthetic_{seed}_{k:03d}' for k in range(n_trajectories)],
                         assign_splits(n_trajectories, val_fraction, test_fraction, seed),
                         ['toy'] * n_trajectories, {'synthetic_seed': seed})
