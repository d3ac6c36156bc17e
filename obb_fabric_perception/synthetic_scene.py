"""Synthetic depth frames of a hanging sheet of known pose, for tests and the benchmark.

An Open3D RaycastingScene holds a flat (optionally bowed) sheet hanging from the clamp, the
clamp tool box, an optional obstacle box, the floor and a back wall; a pinhole camera at the
cell's camera pose casts one ray per pixel. Returns an organized cloud (H, W, 3) float32 in the
camera's optical frame with NaN where no surface was hit or the ray grazes the surface, and
depth noise along the ray, as a structured-light sensor gives.
"""

from dataclasses import dataclass

import numpy as np

from obb_fabric.cell_geometry import (
    CAMERA_POSITION,
    CAMERA_QUATERNION,
    CLAMP_TOOL_OFFSET,
    CLAMP_TOOL_SIZE,
    FABRIC_ATTACH_OFFSET,
    OBSTACLE_A_SIZE,
    PAPER_CASES,
    START,
)
from obb_fabric.geometry import pose_matrix

#: Full-resolution frame of the paper's camera class [px].
FRAME_WIDTH, FRAME_HEIGHT = 1120, 800
#: Horizontal field of view of the synthetic camera [rad] (the twin's camera model's; square
#: pixels, so the vertical one follows from the aspect).
HORIZONTAL_FOV = np.radians(56.0)
#: Floor height of the synthetic cell [m, base_link], and the distance in x from the camera to
#: a back wall across the cell (on the side the camera looks to) [m].
FLOOR_Z = PAPER_CASES[0].z_floor
WALL_DISTANCE_X = 2.4


@dataclass(frozen=True)
class SheetPose:
    """A rectangular sheet hanging from the attachment point [m, rad, base_link].

    Its top edge lies along y through the attachment point; the sheet is swung by `tilt`
    about that edge (positive: lower edge towards +x) and bowed by `bow` (sagitta of its
    centre line across the face) to look like a fabric under drag.
    """

    endpoint: tuple = tuple(START)
    width: float = 0.280
    hanging_length: float = 0.400
    tilt: float = 0.0
    bow: float = 0.0

    def down(self) -> np.ndarray:
        """Return the unit vector from the top edge down the sheet [base_link]."""
        return np.array([np.sin(self.tilt), 0.0, -np.cos(self.tilt)])

    def normal(self) -> np.ndarray:
        """Return the unit normal of the flat sheet [base_link]."""
        return np.array([np.cos(self.tilt), 0.0, np.sin(self.tilt)])

    def surface(self, rows: int = 81, cols: int = 57) -> np.ndarray:
        """Return a grid of points on the sheet (rows, cols, 3) [m, base_link]."""
        attach = np.asarray(self.endpoint) + FABRIC_ATTACH_OFFSET
        s = np.linspace(0.0, self.hanging_length, rows)[:, None, None]
        w = np.linspace(-0.5, 0.5, cols)[None, :, None]
        bow = self.bow * (1.0 - (2.0 * w) ** 2)
        return (attach + s * self.down() + w * self.width * np.array([0.0, 1.0, 0.0])
                + bow * self.normal())


def _grid_triangles(rows: int, cols: int) -> np.ndarray:
    index = np.arange(rows * cols).reshape(rows, cols)
    a, b = index[:-1, :-1].ravel(), index[:-1, 1:].ravel()
    c, d = index[1:, :-1].ravel(), index[1:, 1:].ravel()
    return np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)]).astype(np.uint32)


def _box_mesh(lower, upper):
    import open3d as o3d
    box = o3d.geometry.TriangleMesh.create_box(*(np.asarray(upper) - np.asarray(lower)))
    box.translate(np.asarray(lower, float))
    return o3d.t.geometry.TriangleMesh.from_legacy(box)


@dataclass(frozen=True)
class SyntheticCamera:
    """Pinhole camera at the cell's camera pose [px, m]."""

    width: int = FRAME_WIDTH
    height: int = FRAME_HEIGHT
    pose: tuple = tuple(map(tuple, pose_matrix(CAMERA_POSITION, CAMERA_QUATERNION)))
    #: Depth noise along the ray, standard deviation [m].
    noise: float = 0.0003
    #: Rays hitting a surface at a grazing angle (|cos| below this) return nothing.
    min_incidence_cos: float = 0.1

    def pose_array(self) -> np.ndarray:
        """Return the camera pose as a 4x4 array (base_link <- camera, m)."""
        return np.asarray(self.pose)

    def focal(self) -> float:
        """Return the focal length fx = fy [px]."""
        return 0.5 * self.width / np.tan(0.5 * HORIZONTAL_FOV)

    def render(self, sheet: SheetPose | None, obstacle=None, seed: int = 0) -> np.ndarray:
        """Return the organized cloud (H, W, 3) float32 [m, camera frame] of the scene.

        `obstacle` is a box (min_corner, max_corner) [m, base_link] or None.
        """
        import open3d as o3d
        scene = o3d.t.geometry.RaycastingScene()
        if sheet is not None:
            grid = sheet.surface()
            scene.add_triangles(grid.reshape(-1, 3).astype(np.float32),
                                _grid_triangles(*grid.shape[:2]))
        clamp_center = np.asarray(sheet.endpoint if sheet else START) + CLAMP_TOOL_OFFSET
        clamp_half = 0.5 * CLAMP_TOOL_SIZE
        pose = np.asarray(self.pose)
        wall_x = pose[0, 3] + np.sign(pose[0, 2]) * WALL_DISTANCE_X
        for lower, upper in [(clamp_center - clamp_half, clamp_center + clamp_half),
                             ((-3.0, -3.0, FLOOR_Z - 0.01), (3.0, 3.0, FLOOR_Z)),
                             ((wall_x - 0.005, -3.0, -3.0), (wall_x + 0.005, 3.0, 1.0))]:
            scene.add_triangles(_box_mesh(lower, upper))
        if obstacle is not None:
            scene.add_triangles(_box_mesh(*obstacle))
        f = self.focal()
        v, u = np.mgrid[0:self.height, 0:self.width].astype(np.float32)
        rays_camera = np.stack([(u - 0.5 * (self.width - 1)) / f,
                                (v - 0.5 * (self.height - 1)) / f, np.ones_like(u)], -1)
        rays_camera /= np.linalg.norm(rays_camera, axis=-1, keepdims=True)
        rays_base = rays_camera @ pose[:3, :3].T.astype(np.float32)
        origins = np.broadcast_to(pose[:3, 3].astype(np.float32), rays_base.shape)
        rays = np.concatenate([origins, rays_base], -1).astype(np.float32)
        hits = scene.cast_rays(o3d.core.Tensor(rays))
        distance = hits['t_hit'].numpy()
        normals = hits['primitive_normals'].numpy()
        grazing = np.abs(np.sum(normals * rays_base, axis=-1)) < self.min_incidence_cos
        distance = distance + np.random.default_rng(seed).normal(0.0, self.noise, distance.shape)
        distance[~np.isfinite(distance) | grazing] = np.nan
        return (rays_camera * distance[..., None]).astype(np.float32)


def obstacle_box(case) -> tuple:
    """Return the box (min_corner, max_corner) of an ObstacleCase, obstacle A's depth in y [m]."""
    half_depth = 0.5 * OBSTACLE_A_SIZE[1]
    return ((case.x_min, START[1] - half_depth, case.z_floor),
            (case.x_max, START[1] + half_depth, case.z_max))


def half_resolution_camera(**kwargs) -> SyntheticCamera:
    """Return the camera's optics at half its resolution: a quarter of the rays (fast tests).

    kwargs: other SyntheticCamera fields (noise, pose, ...).
    """
    return SyntheticCamera(width=FRAME_WIDTH // 2, height=FRAME_HEIGHT // 2, **kwargs)
