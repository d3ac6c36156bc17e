"""A plain mass-spring-damper sheet as a fabric-motion predictor (the paper's Fig. 8c model).

The paper's third model is Blender's cloth, a simulator other than the real cell, tuned to it
by hand. This is its counterpart here: an independent, deliberately plain model that shares
no code with the twin's cloth (obb_fabric_sim), fitted to the twin's *training* bags by a
seeded search (`fit_msd`).

The sheet: an nx x ny grid of point masses (width along y_b, hanging down -z_b from the
attach point, obb_fabric.cell_geometry.FABRIC_ATTACH_OFFSET below the endpoint's clamp), its
top row moving with the endpoint. Springs: structural (grid neighbours), shear (diagonals) and
bend (two apart, along both grid axes), each a linear spring k (L - L0) with a linear dashpot
c (relative velocity along the spring). External forces: gravity and linear drag -b A v per
node (A its share of the sheet's area; still air). Node mass = mass_scale x the paper's areal
density of fabric A (Table I: 0.05 kg/m^2) x its area. Integration: semi-implicit Euler with a
step below the stiffest mode's stability limit. No aerodynamics beyond the linear drag, no
collisions, no bending model beyond the bend springs.

As a predictor (`MsdPredictor`, `load_predictor('msd')`): the sheet settles at rest under the
last observed endpoint position, follows each candidate (cubic Hermite between the 13 Hz
samples), and at every camera frame its nodes give a box through perception's own eqs 1-6
(obb_fabric.obb.obb_from_points), shifted, like the twin-physics baseline,
by the difference between the last observed box and the simulated one at the start. SI units,
base_link.
"""

import json
import pathlib
from dataclasses import asdict, dataclass, fields

import numpy as np

from obb_fabric.cell_geometry import FABRIC_ATTACH_OFFSET, FABRIC_SIZES
from obb_fabric.obb import STATE_DIM
from obb_fabric.parameters import param
from obb_fabric.paths import models_dir
from obb_fabric_predictor.baselines import cloud_boxes, hermite_path
from obb_fabric_predictor.rollout import CAMERA_PERIOD, check_rollout_inputs

GRAVITY = np.array([0.0, 0.0, -9.81])
#: Fabric A's areal density [kg/m^2] (paper Table I).
AREA_DENSITY_A = 0.05
#: Width and free height (below the clamp's lip) of fabric A [m]: 280 x 415 mm with about
#: 25 mm clamped (the camera sees 390 mm at rest, baselines.AT_REST).
SHEET_SIZE = (FABRIC_SIZES['M'][0], 0.390)
#: Settling before a rollout [s], with the velocities damped at SETTLE_RATE [1/s] on top of
#: the model's own damping (the grid starts unstretched, so only its sag has to settle).
SETTLE_TIME = 0.6
SETTLE_RATE = 20.0
#: Step size as a share of the stability limit 2 / omega_max of semi-implicit Euler.
STABILITY_SHARE = 0.5
#: Most integration steps per camera period (a guard against a runaway stiffness).
MAX_SUBSTEPS = 400


@dataclass(frozen=True)
class MsdParams:
    """The sheet's parameters; each may be a float or an array (B,), one per batch row.

    Settings fields (obb_fabric.parameters) for their units and descriptions; MsdSheet checks
    the values, since a batch of sheets holds arrays.
    """

    k_structural: float = param(2.0, 'stiffness of each structural spring', 'N/m', 0.0)
    k_shear: float = param(0.5, 'stiffness of each shear (diagonal) spring', 'N/m', 0.0)
    k_bend: float = param(0.05, 'stiffness of each bend spring (two nodes apart)', 'N/m', 0.0)
    damping: float = param(1e-4, 'dashpot of each spring, on the relative velocity along it',
                           'N s/m', 0.0)
    drag: float = param(0.05, 'linear drag per square metre of sheet (force -drag area v)',
                        'N s/m^3', 0.0)
    mass_scale: float = param(1.0, "node masses relative to fabric A's areal density (> 0)")

    def to_dict(self) -> dict:
        """Return the parameters as floats (for JSON)."""
        return {k: float(v) for k, v in asdict(self).items()}


PARAM_NAMES = tuple(f.name for f in fields(MsdParams))


def _grid_springs(nx: int, ny: int):
    """Spring end indices (S,), (S,) and kinds (S,) 0 structural, 1 shear, 2 bend."""
    index = np.arange(ny * nx).reshape(ny, nx)
    pairs = []

    def add(a, b, kind):
        pairs.extend((i, j, kind) for i, j in zip(a.ravel(), b.ravel(), strict=True))

    add(index[:, :-1], index[:, 1:], 0)
    add(index[:-1], index[1:], 0)
    add(index[:-1, :-1], index[1:, 1:], 1)
    add(index[:-1, 1:], index[1:, :-1], 1)
    add(index[:, :-2], index[:, 2:], 2)
    add(index[:-2], index[2:], 2)
    i, j, kind = (np.array(v) for v in zip(*pairs, strict=True))
    return i, j, kind


class MsdSheet:
    """A batch of B mass-spring-damper sheets; x, v (B, N, 3) [m, m/s], row 0 clamped.

    Node n = row * nx + column; row 0 is the clamped top edge, rows go down -z_b and columns
    along +y_b, centred on the attach point.
    """

    def __init__(self, params: MsdParams, attach, nx: int = 7, ny: int = 10,
                 size=SHEET_SIZE):
        attach = np.atleast_2d(np.asarray(attach, dtype=np.float64))
        self.batch = len(attach)
        self.nx, self.ny = nx, ny
        width, height = size
        ys = (np.arange(nx) / (nx - 1) - 0.5) * width
        zs = -np.arange(ny) / (ny - 1) * height
        self.rest = np.stack(np.broadcast_arrays(0.0 * zs[:, None], ys[None, :], zs[:, None]),
                             axis=-1).reshape(-1, 3)                        # (N, 3) from attach
        self.i, self.j, self.kind = _grid_springs(nx, ny)
        self.rest_length = np.linalg.norm(self.rest[self.j] - self.rest[self.i], axis=1)
        self.clamped = np.arange(nx)
        n = nx * ny
        # Incidence: node force = sum over springs of +f at end i, -f at end j.
        self.incidence = np.zeros((n, len(self.i)))
        self.incidence[self.i, np.arange(len(self.i))] = 1.0
        self.incidence[self.j, np.arange(len(self.i))] = -1.0
        self.node_area = width * height / n
        p = {name: np.broadcast_to(np.asarray(getattr(params, name), dtype=np.float64),
                                   (self.batch,)) for name in PARAM_NAMES}
        for name, v in p.items():
            if np.any(v < 0) or not np.all(np.isfinite(v)) or (
                    name == 'mass_scale' and np.any(v == 0)):
                raise ValueError(f'MSD parameter {name} must be finite and >= 0 (mass_scale '
                                 f'> 0), got {v}')
        self.mass = (p['mass_scale'] * AREA_DENSITY_A * self.node_area)[:, None, None]
        stiffness = np.stack([p['k_structural'], p['k_shear'], p['k_bend']], axis=1)
        self.k = stiffness[:, self.kind][..., None]                         # (B, S, 1)
        self.c = np.broadcast_to(p['damping'][:, None, None], self.k.shape)
        self.b = (p['drag'] * self.node_area)[:, None, None]
        self.x = attach[:, None, :] + self.rest[None]
        self.v = np.zeros_like(self.x)
        # A node holds at most 4 springs of each kind: omega_max^2 <= 2 * 4 * sum(k) / m.
        omega2 = 8.0 * stiffness.sum(axis=1) / self.mass[:, 0, 0]
        self.max_dt = float(STABILITY_SHARE * 2.0 / np.sqrt(omega2.max()))
        ratio = 8.0 * 3 * p['damping'] / self.mass[:, 0, 0] + self.b[:, 0, 0] / self.mass[:, 0, 0]
        if ratio.max() > 0:  # the damping's explicit limit dt < 2 m / c_total
            self.max_dt = min(self.max_dt, float(STABILITY_SHARE * 2.0 / ratio.max()))

    def spring_forces(self):
        """Return (B, S, 3) forces on each spring's end i [N] (towards j when stretched)."""
        d = self.x[:, self.j] - self.x[:, self.i]
        length = np.linalg.norm(d, axis=-1, keepdims=True)
        u = d / np.maximum(length, 1e-12)
        rate = np.sum((self.v[:, self.j] - self.v[:, self.i]) * u, axis=-1, keepdims=True)
        return (self.k * (length - self.rest_length[:, None]) + self.c * rate) * u

    def step(self, attach, dt: float, decay: float = 0.0) -> None:
        """Advance by dt [s] with the clamped row at attach (B, 3) [m] (semi-implicit Euler).

        decay [1/s]: extra velocity damping (settling only).
        """
        force = self.incidence @ self.spring_forces() + self.mass * GRAVITY - self.b * self.v
        self.v += dt * force / self.mass
        if decay:
            self.v *= np.exp(-decay * dt)
        clamp = np.asarray(attach, dtype=np.float64)[:, None, :] + self.rest[self.clamped]
        self.v[:, self.clamped] = (clamp - self.x[:, self.clamped]) / dt
        self.x += dt * self.v
        self.x[:, self.clamped] = clamp

    def energy(self) -> np.ndarray:
        """Kinetic + spring + gravitational energy (B,) [J] (gravity's zero at z = 0)."""
        kinetic = 0.5 * np.sum(self.mass[..., 0] * np.sum(self.v**2, axis=-1), axis=1)
        length = np.linalg.norm(self.x[:, self.j] - self.x[:, self.i], axis=-1)
        spring = 0.5 * np.sum(self.k[..., 0] * (length - self.rest_length) ** 2, axis=1)
        potential = -np.sum(self.mass[..., 0] * (self.x @ GRAVITY), axis=1)
        return kinetic + spring + potential

    def settle(self, attach) -> None:
        """Hang still under attach (B, 3) for SETTLE_TIME, velocities damped."""
        steps = int(np.ceil(SETTLE_TIME / self.max_dt))
        for _ in range(steps):
            self.step(attach, SETTLE_TIME / steps, SETTLE_RATE)
        self.v[:] = 0.0


def simulate(params: MsdParams, start_pv, future_pv, nx: int = 7, ny: int = 10) -> np.ndarray:
    """Raw sheet boxes (B, 1 + T, 7): at rest under start_pv (6,), then along future_pv (B, T, 6).

    Every batch row may have its own parameters (MsdParams fields of shape (B,)).
    """
    return cloud_boxes(simulate_nodes(params, start_pv, future_pv, nx, ny))


def simulate_nodes(params: MsdParams, start_pv, future_pv, nx: int = 7, ny: int = 10):
    """Node positions (B, 1 + T, N, 3) [m] of the sheet at each camera frame (see simulate)."""
    future_pv = np.asarray(future_pv, dtype=np.float64)
    start = np.asarray(start_pv, dtype=np.float64)
    n_batch, horizon = future_pv.shape[:2]
    attach0 = np.broadcast_to(start[:3] + FABRIC_ATTACH_OFFSET, (n_batch, 3))
    sheet = MsdSheet(params, attach0, nx, ny)
    sheet.settle(attach0)
    substeps = int(np.ceil(CAMERA_PERIOD / sheet.max_dt))
    if substeps > MAX_SUBSTEPS:
        raise ValueError(f'MSD parameters too stiff: {substeps} steps per camera period '
                         f'(at most {MAX_SUBSTEPS})')
    _, path = hermite_path(start, future_pv, substeps)
    path = path + FABRIC_ATTACH_OFFSET                                     # (B, 1 + T s, 3)
    dt = CAMERA_PERIOD / substeps
    frames = [sheet.x.copy()]
    for k in range(horizon):
        for s in range(1, substeps + 1):
            sheet.step(path[:, k * substeps + s], dt)
        frames.append(sheet.x.copy())
    return np.stack(frames, axis=1)


class MsdPredictor:
    """The fitted mass-spring-damper sheet as a Predictor (module docstring).

    Started from rest under the last observed endpoint position, as every transport here
    starts; the observed boxes only give the offset the camera's view adds to the mesh's box.
    """

    window = 1

    def __init__(self, params: MsdParams = MsdParams(), meta: dict | None = None):
        self.params = params
        self.meta = dict(meta or {})

    def rollout(self, observed_s, observed_pv, future_pv, stop=None) -> np.ndarray:
        """Predict (B, T, 7) OBBs; see obb_fabric_predictor.rollout (stop: not used)."""
        observed_s, observed_pv, future_pv = check_rollout_inputs(
            observed_s, observed_pv, future_pv, self.window)
        boxes = simulate(self.params, observed_pv[-1], future_pv)
        return boxes[:, 1:] + (observed_s[-1] - boxes[:, :1])

    def predict_points(self, observed_s, observed_pv, future_pv, observed_points=None):
        """Return the sheet's nodes (B, T, N, 3) [m], moved like its boxes' centers (figures)."""
        observed_s, observed_pv, future_pv = check_rollout_inputs(
            observed_s, observed_pv, future_pv, self.window)
        nodes = simulate_nodes(self.params, observed_pv[-1], future_pv)
        shift = observed_s[-1, :3] - cloud_boxes(nodes[:, 0])[:, :3]
        return nodes[:, 1:] + shift[:, None, None]


# --- the fit -----------------------------------------------------------------------------

#: Search ranges of each parameter (log-uniform) [units of MsdParams]. Set on twin 'v1' with
#: drag <= 1 N s/m^3, mass scale >= 0.5 and dashpot >= 1e-6 N s/m; the 'v2' fit ended at the
#: first two edges ('v2''s air adds inertia without weight, which a linear-drag sheet can only
#: approach by damping more per unit mass), so they were widened 30x, 2.5x and 10x. Only the
#: ratios of stiffness, dashpot and drag to the mass enter the motion (gravity scales with
#: the mass too), so the mass scale's edge widens the others' reach. The widest corner still
#: runs under MAX_SUBSTEPS (about 350 steps per camera period).
SEARCH_RANGES = {'k_structural': (0.3, 20.0), 'k_shear': (0.01, 5.0), 'k_bend': (1e-4, 1.0),
                 'damping': (1e-7, 1e-3), 'drag': (1e-3, 30.0), 'mass_scale': (0.2, 3.0)}


#: Shrink factor of the search step per generation.
SIGMA_DECAY = 0.7


def _rollout_cases(dataset, split: str, count: int, seed: int, window: int = 5):
    """Return start pv (C, 6), last observed box (C, 7), future pv (C, T, 6), target (C, T, 7).

    `count` segments of `split` drawn with `seed`; shorter ones are padded at rest (target NaN).
    """
    segments = [s for s in dataset.segments(split) if len(s) > window]
    pick = np.random.default_rng(seed).permutation(len(segments))[:count]
    segments = [segments[k] for k in sorted(pick)]
    horizon = max(len(s) - window for s in segments)
    future = np.zeros((len(segments), horizon, 6))
    target = np.full((len(segments), horizon, STATE_DIM), np.nan)
    for c, seg in enumerate(segments):
        rows = seg[window:]
        future[c, :len(rows)] = dataset.pv[rows]
        future[c, len(rows):] = dataset.pv[rows[-1]] * np.r_[1, 1, 1, 0, 0, 0]  # at rest
        target[c, :len(rows)] = dataset.state[rows]
    start = dataset.pv[[s[window - 1] for s in segments]]
    last = dataset.state[[s[window - 1] for s in segments]]
    return start, last, future, target


def _score(params_list, cases) -> np.ndarray:
    """Objective of each parameter set: rollout ADE + FDE of the centers [mm] over the cases."""
    start, last, future, target = cases
    n_cases = len(start)
    stacked = MsdParams(**{name: np.repeat([getattr(p, name) for p in params_list], n_cases)
                           for name in PARAM_NAMES})
    scores = []
    boxes = _simulate_cases(stacked, start, future, len(params_list))   # rows: (set, case)
    boxes = boxes.reshape(len(params_list), n_cases, *boxes.shape[1:])
    for b in boxes:
        predicted = b[:, 1:] + (last - b[:, 0])[:, None]
        error = np.linalg.norm(predicted[..., :3] - target[..., :3], axis=-1)
        valid = np.isfinite(error)
        final = np.array([e[v][-1] for e, v in zip(error, valid, strict=True)])
        scores.append(1000 * (np.mean(error[valid]) + np.mean(final)))
    return np.array(scores)


def _simulate_cases(params: MsdParams, start, future, repeats: int) -> np.ndarray:
    """simulate() with a per-row start: the sheets are built at the origin and shifted."""
    # Positions enter the springs only through differences, so each case runs in its own
    # frame (its start position subtracted) and one batch holds every case.
    shift = np.tile(start[:, :3], (repeats, 1))                           # (B, 3)
    local = np.tile(future, (repeats, 1, 1)).copy()
    local[..., :3] -= shift[:, None]
    boxes = simulate(params, np.zeros(6), local)
    boxes[..., :3] += shift[:, None]
    return boxes


def fit_msd(dataset, trajectories: int = 16, population: int = 16, generations: int = 8,
            seed: int = 0, progress=print, init: MsdParams | None = None
            ) -> tuple[MsdParams, list]:
    """Fit MsdParams on `trajectories` training rollouts by a seeded evolution strategy.

    Generation 0 draws `population` sets log-uniformly from SEARCH_RANGES (plus the defaults,
    and `init`, e.g. an earlier fit, clipped to the ranges, in place of one draw);
    each later one keeps the best quarter and draws around their mean in log space with a
    step that starts at a quarter of each range and shrinks by SIGMA_DECAY per generation (a
    (mu, lambda) strategy, CMA-like without the covariance), the best set so far carried
    along. Objective: rollout ADE + FDE [mm] from rest along each trajectory
    (`_score`). Returns the best set and the history [(generation, score, params dict)].
    """
    rng = np.random.default_rng(seed)
    cases = _rollout_cases(dataset, 'train', trajectories, seed)
    low = np.log([SEARCH_RANGES[n][0] for n in PARAM_NAMES])
    high = np.log([SEARCH_RANGES[n][1] for n in PARAM_NAMES])
    default = np.log([getattr(MsdParams(), n) for n in PARAM_NAMES])
    draws = np.vstack([default, rng.uniform(low, high, (population - 1, len(low)))])
    if init is not None:
        draws[1] = np.clip(np.log([getattr(init, n) for n in PARAM_NAMES]), low, high)
    history, best = [], (np.inf, None)
    sigma = 0.25 * (high - low)
    for generation in range(generations):
        sets = [MsdParams(**dict(zip(PARAM_NAMES, np.exp(d), strict=True))) for d in draws]
        scores = _score(sets, cases)
        for d, s, p in zip(draws, scores, sets, strict=True):
            history.append((generation, float(s), p.to_dict()))
            if s < best[0]:
                best = (float(s), p, d)
        if progress:
            progress(f'generation {generation}: best {scores.min():.2f} mm, '
                     f'overall {best[0]:.2f} mm')
        elite = draws[np.argsort(scores)[:max(2, population // 4)]]
        centre = elite.mean(axis=0)
        draws = np.clip(centre + sigma * rng.standard_normal((population - 1, len(low))),
                        low, high)
        draws = np.vstack([best[2], draws])
        sigma = SIGMA_DECAY * sigma
    return best[1], history


def save_params(path, params: MsdParams, meta: dict) -> pathlib.Path:
    """Write the fitted parameters and how they were fitted as JSON."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({'format': 'obb_fabric_msd/1', 'params': params.to_dict(),
                                **meta}, indent=1) + '\n')
    return path


def shipped_params() -> pathlib.Path:
    """Return the path of the shipped fit, models/msd.json."""
    return models_dir() / 'msd.json'


def load_msd(path) -> MsdPredictor:
    """Return the MsdPredictor of a parameter file written by `save_params`."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f'MSD parameter file not found: {path}')
    data = json.loads(path.read_text())
    if data.get('format') != 'obb_fabric_msd/1':
        raise ValueError(f'{path} is not an obb_fabric_msd/1 parameter file')
    unknown = set(data['params']) - set(PARAM_NAMES)
    if unknown:
        raise ValueError(f'{path}: unknown MSD parameters {sorted(unknown)}')
    return MsdPredictor(MsdParams(**data['params']), data)
