"""Data collection in the twin: the paper's protocol (V-B), one MCAP bag per trajectory.

Each trajectory: p_c drawn uniformly in ABCD (or in the T-shirt scenario's box with `three_d`),
fixed p_s and p_g, v_c^x = -0.8 m/s; the fabric hangs at rest for REST_TIME (at least L = 5
camera frames) before the motion and SETTLE_TIME after it. Bags hold

    /camera/points      sensor_msgs/PointCloud2 (sensor QoS), 13 Hz, organized, frame `camera`
    /robot/endpoint     obb_fabric_msgs/EndpointState, 125 Hz, base_link
    /sim/fabric_obb     obb_fabric_msgs/FabricObb of the true mesh at each camera stamp
                        (partial = fabric not fully in the camera's view)
    /sim/fabric_mesh    sensor_msgs/PointCloud2, the true mesh nodes (rows x columns), base_link
    /sim/contact        std_msgs/Bool per camera frame: contact since the previous frame
    /sim/clearance      std_msgs/Float64 per camera frame: true clearance [m] (inf: no obstacle)
    /sim/obstacles      obb_fabric_msgs/ObstacleArray, latched: the true boxes
    /sim/trial          std_msgs/String, latched: JSON with seed, fabric, p_s, p_c, p_g, the
                        drawn factors, the trial's true d_min (mesh and OBB; null without
                        obstacle) and contact

Stamps start at BASE_STAMP_NS, so the same seed gives the same messages at the same times.
"""

import json
import multiprocessing
import pathlib
from dataclasses import dataclass, replace

import numpy as np
from tqdm import tqdm

from obb_fabric.cell_geometry import (
    GOAL,
    SEARCH_X,
    SEARCH_Z,
    SETTLE_TIME,
    START,
    TSHIRT_SCENARIO,
)
from obb_fabric.obb import obb_to_msg
from obb_fabric.pointcloud import make_cloud
from obb_fabric.trajectory import TransportTrajectory
from obb_fabric_sim.camera import TSHIRT_CAMERA, CameraModel
from obb_fabric_sim.cell import SimCell, run_trial
from obb_fabric_sim.cloth import Box, physics_by_name

#: Rest before the motion [s] (7 camera frames at 13 Hz); after it, cell_geometry.SETTLE_TIME.
REST_TIME = 0.5
#: Endpoint state rate [Hz]: the RC8's 8 ms slave-mode cycle.
ENDPOINT_RATE = 125.0
#: Time of the first message of every bag: 2026-01-01T00:00:00Z [ns since epoch].
BASE_STAMP_NS = 1_767_225_600 * 10**9
CAMERA_FRAME = 'camera'
BASE_FRAME = 'base_link'


@dataclass(frozen=True)
class CollectJob:
    """One trajectory to simulate and record."""

    path: str
    seed: int
    fabric: str
    obstacle: str | None
    control: tuple
    three_d: bool
    width: int
    height: int
    variation: float
    #: Cloth model (obb_fabric_sim.cloth.PHYSICS; None: the default).
    physics: str | None = None


#: The T-shirt scenario's cloth model: models/obb_transformer_3d.pt was trained on 'v1' data,
#: and is not retrained on 'v2' yet (models/README.md).
THREE_D_PHYSICS = 'v1'


def trajectory_seed(seed: int, index: int) -> int:
    """Return the seed of the index-th trajectory of a collection seeded with `seed`."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def scenario_endpoints(three_d: bool):
    """(p_s, p_g, (low, high) of p_c) of the 2D paper scenario or the 3D T-shirt one [m]."""
    if three_d:
        s = TSHIRT_SCENARIO
        return (np.array(s.start), np.array(s.goal),
                (np.array(s.search.min_corner), np.array(s.search.max_corner)))
    low = np.array([SEARCH_X[0], START[1], SEARCH_Z[0]])
    high = np.array([SEARCH_X[1], START[1], SEARCH_Z[1]])
    return START, GOAL, (low, high)


def draw_controls(count: int, seed: int, three_d=False) -> np.ndarray:
    """Control points p_c (count, 3) drawn uniformly in the search area [m, base_link]."""
    low, high = scenario_endpoints(three_d)[2]
    rng = np.random.default_rng(np.random.SeedSequence([seed, 2**31]))
    return low + (high - low) * rng.random((count, 3))


def make_trajectory(control, three_d=False):
    """Return the transport trajectory p_s -> p_c -> p_g of the scenario (paper IV-A)."""
    start, goal, _ = scenario_endpoints(three_d)
    return TransportTrajectory(start, control, goal, planar=not three_d)


def scenario_obstacles(obstacle: str | None, three_d: bool):
    """Return the obstacle argument for SimCell: a 2D case, or the T-shirt scenario's boxes."""
    if not three_d or obstacle in (None, 'none'):
        return obstacle
    return [Box(b.min_corner, b.max_corner) for b in TSHIRT_SCENARIO.obstacles]


def _stamp(seconds: float):
    """builtin_interfaces/Time of a trial time [s]."""
    from builtin_interfaces.msg import Time
    ns = BASE_STAMP_NS + int(round(seconds * 1e9))
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def obstacle_array(cell, stamp):
    """ObstacleArray of the cell's true boxes (2D fields from the box's x range and top)."""
    from obb_fabric_msgs.msg import Obstacle, ObstacleArray
    msg = ObstacleArray()
    msg.header.stamp, msg.header.frame_id = stamp, BASE_FRAME
    for box in cell.boxes:
        o = Obstacle()
        o.header = msg.header
        o.x_min, o.x_max, o.z_max = (float(box.min_corner[0]), float(box.max_corner[0]),
                                     float(box.max_corner[2]))
        o.min_corner.x, o.min_corner.y, o.min_corner.z = map(float, box.min_corner)
        o.max_corner.x, o.max_corner.y, o.max_corner.z = map(float, box.max_corner)
        msg.obstacles.append(o)
    return msg


def endpoint_state(position, velocity, stamp):
    """EndpointState [m, m/s, base_link]."""
    from obb_fabric_msgs.msg import EndpointState
    msg = EndpointState()
    msg.header.stamp, msg.header.frame_id = stamp, BASE_FRAME
    msg.position.x, msg.position.y, msg.position.z = map(float, position)
    msg.velocity.x, msg.velocity.y, msg.velocity.z = map(float, velocity)
    return msg


def record_trial(job: CollectJob) -> dict:
    """Simulate one trajectory, write its bag to job.path; return the trial's summary.

    The bag is written as job.path + '.part' and renamed when complete, so a bag under its
    own name is always whole (`collect` skips it on a rerun).
    """
    from std_msgs.msg import Bool, Float64, String

    trajectory = make_trajectory(job.control, job.three_d)
    camera = replace(TSHIRT_CAMERA if job.three_d else CameraModel(), width=job.width,
                     height=job.height)
    fabric = 'tshirt' if job.three_d and job.fabric == 'A' else job.fabric
    cell = SimCell(fabric, scenario_obstacles(job.obstacle, job.three_d), job.seed,
                   job.variation, camera=camera, endpoint=trajectory.start, physics=job.physics)
    result = run_trial(trajectory, seed=job.seed, rest=REST_TIME, settle=SETTLE_TIME,
                       endpoint_rate=ENDPOINT_RATE, cell=cell)
    summary = {
        'seed': job.seed, 'fabric': cell.fabric.name, 'obstacle': job.obstacle or 'none',
        'three_d': job.three_d, 'start': trajectory.start.tolist(),
        'control': list(map(float, job.control)), 'goal': trajectory.goal.tolist(),
        'control_velocity_x': trajectory.control_velocity_x, 'rest_time': REST_TIME,
        'settle_time': SETTLE_TIME, 'motion_duration': trajectory.duration,
        'camera': {'width': job.width, 'height': job.height, 'rate': camera.rate,
                   'horizontal_fov': camera.horizontal_fov, 'position': list(camera.position),
                   'quaternion': list(camera.quaternion)},
        'variation_scale': job.variation, 'variation': result.variation,
        # Strict JSON has no infinity: null when there is no obstacle.
        'min_distance': result.min_distance if np.isfinite(result.min_distance) else None,
        'obb_min_distance': (result.obb_min_distance if np.isfinite(result.obb_min_distance)
                             else None),
        'contact': result.contact,
        'orientation': cell.orientation,
        'physics': cell.physics.name,
    }
    events = [(t, 'endpoint', i) for i, t in enumerate(result.endpoint_times)]
    events += [(f.time, 'frame', i) for i, f in enumerate(result.frames)]
    events.sort(key=lambda e: (e[0], e[1] != 'endpoint', e[2]))
    pathlib.Path(job.path).parent.mkdir(parents=True, exist_ok=True)
    from obb_fabric.bag import BagWriter  # rclpy (serialization): only where bags are used
    part = pathlib.Path(job.path + '.part')
    with BagWriter(part) as bag:
        stamp0 = _stamp(0.0)
        bag.write('/sim/obstacles', obstacle_array(cell, stamp0), BASE_STAMP_NS, 'latched')
        bag.write('/sim/trial', String(data=json.dumps(summary, sort_keys=True)),
                  BASE_STAMP_NS, 'latched')
        for t, kind, i in events:
            stamp, ns = _stamp(t), BASE_STAMP_NS + int(round(t * 1e9))
            if kind == 'endpoint':
                bag.write('/robot/endpoint', endpoint_state(
                    result.endpoint_positions[i], result.endpoint_velocities[i], stamp), ns)
                continue
            frame = result.frames[i]
            bag.write('/camera/points', make_cloud(frame.cloud, CAMERA_FRAME, stamp), ns,
                      'sensor')
            bag.write('/sim/fabric_obb', obb_to_msg(frame.obb, stamp, BASE_FRAME,
                                                    frame.mesh.shape[0] * frame.mesh.shape[1],
                                                    frame.partial), ns)
            bag.write('/sim/fabric_mesh', make_cloud(frame.mesh.astype(np.float32), BASE_FRAME,
                                                     stamp), ns)
            bag.write('/sim/contact', Bool(data=bool(frame.contact)), ns)
            bag.write('/sim/clearance', Float64(data=float(frame.min_distance)), ns)
    part.replace(job.path)
    return summary


def recorded_summary(path) -> dict:
    """Return the `/sim/trial` summary of a bag `record_trial` wrote."""
    from obb_fabric.bag import BagReader
    for _, msg, _ in BagReader(path).messages(['/sim/trial']):
        return json.loads(msg.data)
    raise ValueError(f'{path} has no /sim/trial')


def collect(out, trajectories: int, seed: int, fabric='A', obstacle=None, three_d=False,
            width=280, height=200, variation=1.0, workers=2, progress=True,
            prefix='trial', physics=None) -> list[dict]:
    """Record `trajectories` bags into `out` (PREFIX_NNNN.mcap) on `workers` processes.

    physics: the cloth model's name (None: cloth.DEFAULT_PHYSICS, and THREE_D_PHYSICS for the
    T-shirt scenario). Resumable: a bag already complete under its name is kept (its summary
    read back) when it was recorded with the same seed, control and physics, else it is an
    error (another collection into the same names); a '.part' left by an interrupt is redone.
    """
    if physics is None and three_d:
        physics = THREE_D_PHYSICS


    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    controls = draw_controls(trajectories, seed, three_d)
    jobs = [CollectJob(str(out / f'{prefix}_{i:04d}.mcap'), trajectory_seed(seed, i), fabric,
                       obstacle, tuple(map(float, controls[i])), three_d, width, height,
                       variation, physics) for i in range(trajectories)]
    done = {}
    for job in jobs:
        if pathlib.Path(job.path).is_file():
            done[job.path] = _check_recorded(job)
    todo = [job for job in jobs if job.path not in done]
    bar = tqdm(total=len(todo), desc='sim collect', unit='traj', disable=not progress)
    if workers <= 1:
        for job in todo:
            done[job.path] = record_trial(job)
            bar.update()
    else:
        with multiprocessing.get_context('spawn').Pool(workers) as pool:
            for job, summary in zip(todo, pool.imap(record_trial, todo), strict=True):
                done[job.path] = summary
                bar.update()
    bar.close()
    return [done[job.path] for job in jobs]


def _check_recorded(job: CollectJob) -> dict:
    """Return the summary of job's existing bag; ValueError when it is another trial's."""
    summary = recorded_summary(job.path)
    expected = (job.seed, list(job.control), physics_by_name(job.physics).name)
    found = (summary.get('seed'), summary.get('control'), summary.get('physics'))
    if found != expected:
        raise ValueError(f'{job.path} exists with seed, control, physics {found}, not '
                         f'{expected}: collect into another folder or prefix')
    return summary
