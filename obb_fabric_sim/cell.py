"""The simulated robot cell: endpoint, clamp tool, fabric, obstacle and depth camera.

`SimCell` is the step-by-step API (what the sim_cell node and the fake RC8 drive);
`run_trial` executes one endpoint trajectory from rest to rest and returns what a real trial
would observe plus the ground truth (contact, true clearance, true OBBs); `run_trials`
executes one trajectory for many seeds at once, as one vectorized batch of sheets (a SimCell
made with a sequence of seeds), with the same results as `run_trial` seed by seed. Times are
simulation seconds; positions are metres in base_link. The endpoint follows the commanded positions
exactly (the controller's tracking error is far below the fabric's), linearly interpolated
between commands over the physics substeps.
"""

from dataclasses import dataclass, field

import numpy as np

from obb_fabric.cell_geometry import (
    CLAMP_TOOL_OFFSET,
    CLAMP_TOOL_SIZE,
    FABRIC_ATTACH_OFFSET,
    START,
    ObstacleCase,
)
from obb_fabric.clearance import BoxObstacle, clearance
from obb_fabric.obb import obb_from_points
from obb_fabric_sim.camera import CameraModel, DepthCamera
from obb_fabric_sim.cloth import AeroParams, Box, ClothSheet, physics_by_name
from obb_fabric_sim.disturbances import TrialVariation
from obb_fabric_sim.fabrics import FabricSpec, fabric_by_name
from obb_fabric_sim.scene import box_triangles, floor_height, obstacle_box, parse_obstacle

#: Orientations of the fabric face: the clamped edge's direction in base_link.
WIDTH_AXES = {'across': (0.0, 1.0, 0.0), 'along': (1.0, 0.0, 0.0)}
#: Time the fabric settles from its flat rest shape before t = 0 [s].
PRESETTLE_TIME = 0.6
#: The robot flange and wrist: a box of this size [m] on top of the clamp tool, on the endpoint
#: axis.
FLANGE_SIZE = np.array([0.080, 0.080, 0.150])
#: The camera of the paper's cell at the twin's default resolution.
DEFAULT_CAMERA = CameraModel()
#: Node clearance below which the clearance is refined on the finer surface samples [m].
FINE_CHECK_DISTANCE = 0.03
#: Extent of the floor and of the back wall behind the goal [m, base_link].
_FLOOR_HALF = 2.0
_WALL_X = -1.2


def _quad(a, b, c, d):
    """Two triangles of the quad a-b-c-d: vertices (4, 3), triangles (2, 3)."""
    return np.array([a, b, c, d], dtype=np.float32), np.array([[0, 1, 2], [0, 2, 3]])


@dataclass
class Frame:
    """One camera frame of a trial: what was observed and the ground truth at its stamp."""

    #: Capture time since the trial's start [s].
    time: float
    endpoint: np.ndarray
    #: Ground-truth OBB S (7,) of the true mesh (eqs 1-6) [m, rad, base_link].
    obb: np.ndarray
    #: True when part of the fabric is outside the camera's view (or hidden behind the range).
    partial: bool
    #: Fabric in contact with an obstacle at any physics step since the previous frame.
    contact: bool
    #: True clearance between mesh and obstacles at the stamp [m] (+inf without obstacle).
    min_distance: float
    #: True mesh nodes (rows, columns, 3) of the visible fabric [m, base_link].
    mesh: np.ndarray
    #: Organized cloud (H, W, 3) float32 in the camera's optical frame, when rendered.
    cloud: np.ndarray | None = None


@dataclass
class TrialResult:
    """Outcome of `run_trial`: observation, ground truth and the trial's random draw."""

    seed: int
    fabric: str
    frames: list[Frame]
    #: Endpoint samples: times (T,) [s], positions and velocities (T, 3) [m, m/s].
    endpoint_times: np.ndarray
    endpoint_positions: np.ndarray
    endpoint_velocities: np.ndarray
    #: Smallest true clearance over the whole trial [m] and whether contact occurred.
    min_distance: float
    contact: bool
    variation: dict = field(default_factory=dict)
    #: d_min of the true OBBs at the camera frames against the obstacles, computed like the
    #: planner's predicted d_min (obb_fabric.clearance) [m] (+inf without obstacle).
    obb_min_distance: float = float('inf')


class SimCell:
    """The digital twin of the cell, stepped in simulation time.

    fabric: a FabricSpec or a name ('A'..'D', 'tshirt', with optional size 'B-L');
    obstacles: None, a name or 'XMIN,XMAX,ZMAX' (see scene.parse_obstacle), an ObstacleCase, a
    Box, or a list of those; variation: scale of the hard-to-estimate factors (1 = calibrated,
    0 = nominal fabric in still air); orientation: 'across' (face perpendicular to the travel,
    default) or 'along' (face in the x-z plane); camera: a CameraModel, or None for no camera;
    physics: the cloth model, a name of cloth.PHYSICS or a SheetPhysics (None:
    cloth.DEFAULT_PHYSICS); nx, ny, dt: its grid and substep [s] (None: the model's).
    A sequence of seeds makes a batch: one independent member per seed (its own factors, the
    same endpoint), stepped as one vectorized sheet, without camera; the ground truth
    (`min_distance_to_obstacles`, `true_obb`, `contact_steps`, ...) then has a leading member
    axis (K,), and `variation` holds the draws stacked (`variations`: one per member).
    """

    def __init__(self, fabric='A', obstacles=None, seed=0, variation=1.0, orientation='across',
                 camera: CameraModel | None = DEFAULT_CAMERA, nx=None, ny=None, dt=None,
                 endpoint=START, physics=None):
        self.variation_scale = float(variation)
        self.orientation = orientation
        self.physics = physics_by_name(physics)
        self.grid = (nx or self.physics.nx, ny or self.physics.ny)
        self.dt = dt or self.physics.dt
        self.camera = DepthCamera(camera) if camera is not None else None
        #: Extra air velocity on top of the drawn airflow, a function of the cell's time [s]
        #: -> (3,) [m/s, base_link] (a gust, disturbances.Gust), or None.
        self.gust = None
        self.reset(seed, fabric, obstacles, endpoint)

    # --- set-up -------------------------------------------------------------------------------

    def reset(self, seed=None, fabric=None, obstacles=None, endpoint=START) -> None:
        """Start a new trial: draw the factors from `seed`, hang the fabric at rest at `endpoint`.

        Arguments left None keep the previous choice (obstacles: pass 'none' to remove them).
        """
        if seed is not None:
            self.seed = int(seed) if np.ndim(seed) == 0 else tuple(int(s) for s in seed)
        #: Members of the batch, or None for a single cell.
        self.batch = None if isinstance(self.seed, int) else len(self.seed)
        if self.batch is not None and self.camera is not None:
            raise ValueError('a batch of seeds runs without camera (camera=None)')
        if self.batch == 0:
            raise ValueError('a batch needs at least one seed')
        if fabric is not None:
            self.fabric = fabric if isinstance(fabric, FabricSpec) else fabric_by_name(fabric)
        if obstacles is not None or not hasattr(self, 'obstacle_cases'):
            self._set_obstacles(obstacles)
        nx, ny = self.grid
        #: The draw of each member (one for a single cell).
        self.variations = []
        for seed in (self.seed,) if self.batch is None else self.seed:
            physics_rng, self._camera_rng = np.random.default_rng(seed).spawn(2)
            self.variations.append(TrialVariation.draw(
                physics_rng, (ny, nx), self.variation_scale * self.physics.factor_scale))
        self.variation = var = (self.variations[0] if self.batch is None
                                else TrialVariation.stack(self.variations))
        spec = self.fabric
        self.endpoint = np.asarray(endpoint, dtype=float).copy()
        self.sheet = ClothSheet(
            spec, self._attach(self.endpoint), WIDTH_AXES[self.orientation], nx, ny, self.dt,
            AeroParams(normal=self.physics.normal_coefficient), mass_factors=var.node_masses(),
            bending_factor=var.bending_factor, stiffness_factor=var.stiffness_factor,
            drag_factor=var.drag_factor, physics=self.physics)
        self.sheet.obstacles = self.boxes
        self.contact_distance = 0.5 * spec.thickness + 5e-4
        self.time = -PRESETTLE_TIME
        self.contact_steps, self.min_distance_seen = 0, float('inf')
        self.step_to(0.0, self.endpoint)
        self.reset_observations()

    def _set_obstacles(self, obstacles) -> None:
        """Normalize the obstacle argument into ObstacleCases (for messages) and Boxes."""
        items = obstacles if isinstance(obstacles, list | tuple) else [obstacles]
        self.obstacle_cases, self.boxes = [], []
        for item in items:
            if isinstance(item, str) or item is None:
                item = parse_obstacle(item)
            if item is None:
                continue
            if isinstance(item, ObstacleCase):
                self.obstacle_cases.append(item)
                item = obstacle_box(item)
            self.boxes.append(item)
        self.floor_z = floor_height(self.obstacle_cases[0] if self.obstacle_cases else None)

    def _attach(self, endpoint) -> np.ndarray:
        """Where this trial's clamp grips the fabric for an endpoint position [m] ((K, 3))."""
        return endpoint + FABRIC_ATTACH_OFFSET + self.variation.attach_offset

    def reset_observations(self) -> None:
        """Forget the contact and clearance seen so far (they accumulate over steps)."""
        touching = self.in_contact()
        self.contact_steps = int(touching) if self.batch is None else touching.astype(int)
        self.min_distance_seen = self.min_distance_to_obstacles()

    @property
    def contact_seen(self):
        """Whether the fabric touched an obstacle at any substep since the last reset."""
        return self.contact_steps > 0

    # --- stepping -----------------------------------------------------------------------------

    def step_to(self, t: float, endpoint_position) -> None:
        """Advance the physics to time t [s], the endpoint moving linearly to `endpoint_position`.

        Contact and the smallest clearance are tracked every `physics.contact_every`
        substeps and at t.
        """
        steps = int(np.ceil((t - self.time) / self.dt - 1e-6))
        target = np.asarray(endpoint_position, dtype=float)
        start = self.endpoint
        sheet, var = self.sheet, self.variation
        every = self.physics.contact_every
        for k in range(1, steps + 1):
            fraction = k / steps
            attach = self._attach(start + fraction * (target - start))
            now = self.time + fraction * (t - self.time)
            if self.physics.tool_collision:
                sheet.tool = self.tool_boxes(start + fraction * (target - start))
            air = var.airflow(now) if self.gust is None else var.airflow(now) + self.gust(now)
            sheet.substep(sheet.clamp_positions(attach, var.attach_yaw), air)
            if self.boxes and (k % every == 0 or k == steps):
                distance = self.min_distance_to_obstacles()
                self.min_distance_seen = np.minimum(self.min_distance_seen, distance)
                self.contact_steps += distance <= self.contact_distance
        self.endpoint = target.copy()
        self.time = float(t)

    # --- ground truth -------------------------------------------------------------------------

    def fabric_vertices(self) -> np.ndarray:
        """Vertices (N, 3) of the visible fabric: every row from the clamp's lip down [m].

        (K, N, 3) for a batch.
        """
        x = self.sheet.x[..., 1:, :, :]
        return x.reshape(x.shape[:-3] + (-1, 3))

    def true_obb(self) -> np.ndarray:
        """OBB S (7,) of the true fabric mesh by the paper's eqs 1-6 [m, rad, base_link].

        (K, 7) for a batch.
        """
        vertices = self.fabric_vertices()
        if self.batch is None:
            return obb_from_points(vertices)
        return np.array([obb_from_points(v) for v in vertices])

    def min_distance_to_obstacles(self):
        """Smallest distance between the fabric surface and any obstacle now [m] (inf: none).

        A float, or (K,) for a batch. The nodes first; the finer surface samples only where a
        node is within FINE_CHECK_DISTANCE (farther, the sampling error does not matter).
        """
        if not self.boxes:
            return float('inf') if self.batch is None else np.full(self.batch, np.inf)
        distance = _nearest(self.boxes, self.fabric_vertices())
        near = distance <= FINE_CHECK_DISTANCE
        if np.any(near):
            distance = np.where(near, _nearest(self.boxes, self.sheet.surface_samples()),
                                distance)
        return float(distance) if self.batch is None else distance

    def in_contact(self):
        """Whether the fabric touches (or penetrates) an obstacle now ((K,) for a batch)."""
        return self.min_distance_to_obstacles() <= self.contact_distance

    def fully_in_view(self) -> bool:
        """Whether every fabric vertex projects into the image, in front of the camera."""
        if self.camera is None:
            return True
        m = self.camera.model
        vertices = self.fabric_vertices()
        depth = (vertices - np.asarray(m.position)) @ m.rotation[:, 2]
        uv = m.project(vertices)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < m.width) & (uv[:, 1] >= 0) & (uv[:, 1] < m.height)
        return bool(np.all(inside & (depth > m.min_depth) & (depth < m.max_depth)))

    # --- camera -------------------------------------------------------------------------------

    @staticmethod
    def tool_boxes(endpoint) -> list[Box]:
        """Return the clamp tool and the robot flange on top of it at an endpoint [m].

        endpoint (3,), or (K, 3) for a batch: then each box is one per member (K, 1, 3).
        """
        endpoint = np.asarray(endpoint, dtype=float)
        if endpoint.ndim > 1:
            endpoint = endpoint[..., None, :]
        tool = Box(endpoint + CLAMP_TOOL_OFFSET - CLAMP_TOOL_SIZE / 2,
                   endpoint + CLAMP_TOOL_OFFSET + CLAMP_TOOL_SIZE / 2)
        flange_base = endpoint + [0.0, 0.0, CLAMP_TOOL_OFFSET[2] + CLAMP_TOOL_SIZE[2] / 2]
        flange = Box(flange_base - FLANGE_SIZE * [0.5, 0.5, 0.0],
                     flange_base + FLANGE_SIZE * [0.5, 0.5, 1.0])
        return [tool, flange]

    def meshes(self) -> list:
        """Every surface of the cell as (vertices (V, 3), triangles (T, 3)) [m, base_link]."""
        tool, flange = self.tool_boxes(self.endpoint)
        z, h, y = self.floor_z, _FLOOR_HALF, START[1]
        floor = _quad((-h, y - h, z), (h, y - h, z), (h, y + h, z), (-h, y + h, z))
        wall = _quad((_WALL_X, y - h, z), (_WALL_X, y + h, z), (_WALL_X, y + h, z + 2 * h),
                     (_WALL_X, y - h, z + 2 * h))
        fabric = (self.sheet.x.reshape(-1, 3), self.sheet.triangles())
        return [fabric, box_triangles(tool), box_triangles(flange), floor, wall,
                *(box_triangles(box) for box in self.boxes)]

    def render_cloud(self) -> np.ndarray:
        """Render an organized cloud (H, W, 3) float32 in the optical frame; NaN: no return."""
        if self.camera is None:
            raise RuntimeError('this SimCell was made without a camera')
        return self.camera.render(self.meshes(), self._camera_rng)


def _nearest(boxes, points) -> np.ndarray:
    """Smallest signed distance of points (..., N, 3) to any box: (...) [m]."""
    return np.min([box.distance(points).min(axis=-1) for box in boxes], axis=0)


def run_trial(trajectory, obstacles=None, seed=0, fabric=None, *, variation=1.0,
              orientation='across', camera: CameraModel | None = DEFAULT_CAMERA, rest=0.5,
              settle=0.5, endpoint_rate=125.0, render=True, cell: SimCell | None = None,
              physics=None) -> TrialResult:
    """Execute one endpoint trajectory in the twin and observe it like the paper's trials.

    trajectory: anything with `duration` [s] and `sample(times) -> (positions, velocities, ...)`
    (obb_fabric.trajectory.TransportTrajectory); it starts after `rest` seconds at its
    start point (the L observed frames before the motion) and is followed by `settle` seconds
    at the goal. Endpoint samples come at `endpoint_rate` [Hz], camera frames at the camera's
    rate (13 Hz) with the ground truth at each stamp; clouds only with `render` and a camera.
    Pass `cell` to reuse one SimCell (and its camera) across trials: it is reset with this
    seed, and `fabric` and `obstacles` replace its own unless None. Without `cell`, fabric None
    is fabric A and obstacles None is none, and `physics` names the cloth model (None: the
    default; a given cell keeps its own).
    """
    if cell is None:
        cell = SimCell(fabric or 'A', obstacles, seed, variation, orientation, camera,
                       endpoint=trajectory.sample(np.zeros(1))[0][0], physics=physics)
    else:
        cell.reset(seed, fabric, obstacles, trajectory.sample(np.zeros(1))[0][0])
    frames = []
    schedule = _Schedule(trajectory, rest, settle, endpoint_rate,
                         cell.camera.model.rate if cell.camera is not None else CameraModel.rate)
    for t, where, contact in schedule.execute(cell):
        frames.append(Frame(
            time=t, endpoint=where.copy(), obb=cell.true_obb(), partial=not cell.fully_in_view(),
            mesh=cell.sheet.x[1:].copy(), contact=bool(contact),
            min_distance=cell.min_distance_to_obstacles(),
            cloud=cell.render_cloud() if render and cell.camera is not None else None))
    return TrialResult(
        seed=cell.seed, fabric=cell.fabric.name, frames=frames,
        endpoint_times=schedule.endpoint_times, endpoint_positions=schedule.positions,
        endpoint_velocities=schedule.velocities, min_distance=float(cell.min_distance_seen),
        contact=bool(cell.contact_seen), variation=cell.variation.summary(),
        obb_min_distance=_obb_clearance(frames, cell.boxes))


def run_trials(trajectory, seeds, obstacles=None, fabric='A', *, variation=1.0,
               orientation='across', rest=0.5, settle=0.5, endpoint_rate=125.0, physics=None,
               gust=None) -> list[TrialResult]:
    """Execute endpoint trajectories once per seed, all seeds as one vectorized batch.

    trajectory: one for every seed, or a list of them, one per seed (e.g. a scene's
    candidates; they may differ in duration). The results are `run_trial(trajectory,
    obstacles, seed, fabric, camera=None, render=False, ...)`'s for each seed and its
    trajectory (the same factors drawn from the seed, the same contact and clearance
    tracking), in the order of `seeds`; frames carry no cloud. A member whose trial ends
    before the longest one's rests at its goal, untracked. A batch of K costs a fraction of
    K single executions (numpy's per-call cost is shared; `obb-fabric bench sim` measures
    it). gust: extra air for every member, as SimCell.gust (a function of the cell's time [s]
    -> (3,) [m/s], e.g. disturbances.Gust), or None.
    """
    seeds = [int(s) for s in seeds]
    trajectories = list(trajectory) if isinstance(trajectory, list | tuple) else [trajectory]
    trajectories *= len(seeds) if len(trajectories) == 1 else 1
    if len(trajectories) != len(seeds):
        raise ValueError(f'{len(trajectories)} trajectories for {len(seeds)} seeds')
    schedule = _Schedule(trajectories, rest, settle, endpoint_rate, CameraModel.rate)
    # Each member's (T, 3) samples, from the shared (T, 3) or the batch's (T, K, 3).
    member = ((lambda a, k: a) if schedule.positions.ndim == 2 else (lambda a, k: a[:, k]))
    cell = SimCell(fabric, obstacles, seeds, variation, orientation, camera=None,
                   endpoint=schedule.positions[0], physics=physics)
    cell.gust = gust
    frames = [[] for _ in seeds]
    for t, where, contact in schedule.execute(cell):
        obbs, distance = cell.true_obb(), cell.min_distance_to_obstacles()
        for k in np.flatnonzero(t <= schedule.ends):
            frames[k].append(Frame(time=t, endpoint=member(where[None], k)[0].copy(),
                                   obb=obbs[k], partial=False, mesh=cell.sheet.x[k, 1:].copy(),
                                   contact=bool(contact[k]), min_distance=float(distance[k])))
    results = []
    for k, seed in enumerate(seeds):
        n = schedule.samples[k]
        seen, steps = schedule.finished[k]  # the tracking until the member's last event
        results.append(TrialResult(
            seed=seed, fabric=cell.fabric.name, frames=frames[k],
            endpoint_times=schedule.endpoint_times[:n],
            endpoint_positions=member(schedule.positions, k)[:n],
            endpoint_velocities=member(schedule.velocities, k)[:n], min_distance=seen,
            contact=steps > 0, variation=cell.variations[k].summary(),
            obb_min_distance=_obb_clearance(frames[k], cell.boxes)))
    return results


class _Schedule:
    """The endpoint samples and camera stamps of a trial, and its execution in a cell.

    A trajectory starts after `rest` seconds at its start point and is followed by `settle`
    seconds at the goal; endpoint samples at `endpoint_rate` [Hz], camera frames at `rate`
    [Hz]. `trajectories` is one, or a list of one per member of a batch: then the samples
    run to the end of the longest trial, positions are (T, K, 3), and each member's own
    samples, stamps and events are the first ones (`samples`, `ends` [s]).
    """

    def __init__(self, trajectories, rest, settle, endpoint_rate, rate):
        items = trajectories if isinstance(trajectories, list) else [trajectories]
        durations = [rest + float(t.duration) + settle for t in items]
        step = 1.0 / endpoint_rate
        self.endpoint_times = np.arange(0.0, max(durations) + 1e-9, step)
        self.frame_times = np.arange(0.0, max(durations) + 1e-9, 1.0 / rate)
        # One trajectory for every member: its samples (T, 3) drive them all.
        shared = all(t is items[0] for t in items)
        own = items[:1] if shared else items
        sampled = [t.sample(self.endpoint_times - rest) for t in own]
        framed = [t.sample(self.frame_times - rest)[0] for t in own]
        pick = (lambda arrays: arrays[0]) if shared else (lambda arrays: np.stack(arrays, 1))
        self.positions = pick([s[0] for s in sampled])
        self.velocities = pick([s[1] for s in sampled])
        self.frame_positions = pick(framed)
        #: Per member: its endpoint samples and its last event's time [s].
        self.samples = np.array([len(np.arange(0.0, d + 1e-9, step)) for d in durations])
        self.ends = np.array([max(self.endpoint_times[n - 1],
                                  self.frame_times[len(np.arange(0.0, d + 1e-9, 1.0 / rate)) - 1])
                              for n, d in zip(self.samples, durations, strict=True)])
        #: Filled by execute for a batch: member -> (smallest clearance [m], contact steps).
        self.finished = {}

    def execute(self, cell: SimCell):
        """Step the cell through the trial, yielding at every camera stamp.

        Yields (time [s], endpoint (3,) or (K, 3) [m], contact since the previous stamp or
        now (a bool, or (K,) for a batch)).
        """
        events = sorted([(t, 1, i) for i, t in enumerate(self.endpoint_times)]
                        + [(t, 0, i) for i, t in enumerate(self.frame_times)])
        contact_steps = np.array(cell.contact_steps)  # a batch's counts grow in place
        for t, kind, i in events:
            cell.step_to(t, (self.positions if kind == 1 else self.frame_positions)[i])
            if kind == 0:
                yield (float(t), self.frame_positions[i],
                       (cell.contact_steps > contact_steps) | cell.in_contact())
                contact_steps = np.array(cell.contact_steps)
            if cell.batch is not None:
                for k in np.flatnonzero(self.ends == t):
                    self.finished[int(k)] = (float(cell.min_distance_seen[k]),
                                             int(cell.contact_steps[k]))


def _obb_clearance(frames, boxes) -> float:
    """Planner-style d_min of the frames' true OBBs against the boxes [m]."""
    if not boxes:
        return float('inf')
    obstacles = [BoxObstacle.from_corners(b.min_corner, b.max_corner) for b in boxes]
    return float(clearance(np.array([[f.obb for f in frames]]), obstacles).d_min[0])


def nominal_rollout(times, positions, fabric='A', orientation='across', physics=None
                    ) -> np.ndarray:
    """Return the true OBBs of the nominal fabric (no variation, still air) along paths.

    times (T,) [s, increasing]; endpoint positions (T, 3) or a batch (B, T, 3) [m, base_link].
    Each fabric settles at rest under its first position, then its box is taken at every time:
    (T, 7) or (B, T, 7). The batch runs as one vectorized sheet (25 paths cost about 10 times
    one, against 25 times one by one). This is the twin's physics as a predictor (the paper's
    mass-spring-damper baseline).
    Give samples at 125 Hz or more: the endpoint moves linearly between them. physics: the
    cloth model (None: cloth.DEFAULT_PHYSICS).
    """
    times = np.asarray(times, dtype=float)
    attach = np.asarray(positions, dtype=float) + FABRIC_ATTACH_OFFSET
    spec = fabric if isinstance(fabric, FabricSpec) else fabric_by_name(fabric)
    sheet = ClothSheet(spec, attach[..., 0, :], WIDTH_AXES[orientation], physics=physics)
    still = np.zeros(3)
    clamp = sheet.clamp_positions(attach[..., 0, :])
    for _ in range(int(round(PRESETTLE_TIME / sheet.dt))):
        sheet.substep(clamp, still)
    states = [_sheet_obbs(sheet)]
    for k in range(1, len(times)):
        steps = int(np.ceil((times[k] - times[k - 1]) / sheet.dt - 1e-6))
        begin, end = attach[..., k - 1, :], attach[..., k, :]
        for j in range(1, steps + 1):
            sheet.substep(sheet.clamp_positions(begin + (j / steps) * (end - begin)), still)
        states.append(_sheet_obbs(sheet))
    return np.stack(states, axis=-2)


def _sheet_obbs(sheet: ClothSheet) -> np.ndarray:
    """OBBs (..., 7) of the visible rows of a (batched) sheet."""
    visible = sheet.x[..., 1:, :, :]
    points = visible.reshape(visible.shape[:-3] + (-1, 3))
    if points.ndim == 2:
        return obb_from_points(points)
    return np.array([obb_from_points(p) for p in points])
