"""Simulated structured-light depth camera: Open3D ray casting into an organized cloud.

Pinhole model of the paper's Photoneo MotionCam-3D M+ (1120 x 800 at full resolution; lower
resolutions keep the field of view and scale the intrinsics). The pose of the optical frame
(z forward, x right, y down) in base_link is CAMERA_POSITION / CAMERA_QUATERNION. Each frame
casts one ray per pixel against every mesh of the scene (fabric, clamp tool, robot flange,
obstacle, floor, back wall), so occlusion is exact. Returns are then degraded like a
structured-light sensor's: depth noise growing with the square of the range, no return outside
the working range, dropouts that grow with the angle of incidence and are certain at grazing
angles, and a few random speckle dropouts. A pixel without a return is NaN.
"""

from dataclasses import dataclass

import numpy as np

from obb_fabric.cell_geometry import CAMERA_DEPTH_RANGE, CAMERA_POSITION, CAMERA_QUATERNION

#: Full sensor resolution of the MotionCam-3D M+ (width, height) [px].
FULL_RESOLUTION = (1120, 800)


def quaternion_matrix(quaternion) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (x, y, z, w)."""
    x, y, z, w = np.asarray(quaternion, dtype=float) / np.linalg.norm(quaternion)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics, pose and noise of the depth camera (SI units, angles in rad)."""

    width: int = 280
    height: int = 200
    #: Horizontal field of view [rad]; the vertical one follows from the aspect (square pixels).
    horizontal_fov: float = np.radians(56.0)
    position: tuple = tuple(CAMERA_POSITION)
    quaternion: tuple = tuple(CAMERA_QUATERNION)
    #: Working range along the optical axis [m]: the fabric near the goal leaves it.
    min_depth: float = CAMERA_DEPTH_RANGE[0]
    max_depth: float = CAMERA_DEPTH_RANGE[1]
    #: Depth noise: sigma = depth_noise_at_1m * (depth / 1 m)^2 [m].
    depth_noise_at_1m: float = 0.0003
    #: Incidence angles [rad] where dropouts start and where no return is left.
    dropout_start: float = np.radians(65.0)
    dropout_full: float = np.radians(82.0)
    #: Share of pixels lost at random (speckle).
    speckle: float = 0.003
    #: Frame rate [Hz].
    rate: float = 13.0

    @property
    def rotation(self) -> np.ndarray:
        """Rotation (3, 3) of the optical frame in base_link (columns: its axes)."""
        return quaternion_matrix(self.quaternion)

    @property
    def focal(self) -> float:
        """Focal length [px]."""
        return 0.5 * self.width / np.tan(0.5 * self.horizontal_fov)

    def pixel_rays(self) -> np.ndarray:
        """Ray directions (H, W, 3) in the optical frame, scaled to unit z."""
        u = np.arange(self.width) + 0.5 - 0.5 * self.width
        v = np.arange(self.height) + 0.5 - 0.5 * self.height
        uu, vv = np.meshgrid(u / self.focal, v / self.focal)
        return np.stack([uu, vv, np.ones_like(uu)], axis=-1)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (..., 2) (u right, v down) of base_link points (..., 3)."""
        local = (np.asarray(points) - np.asarray(self.position)) @ self.rotation
        uv = local[..., :2] / local[..., 2:3] * self.focal
        return uv + 0.5 * np.array([self.width, self.height])

    def to_base(self, points: np.ndarray) -> np.ndarray:
        """Optical-frame points (..., 3) to base_link."""
        return points @ self.rotation.T + np.asarray(self.position)


class DepthCamera:
    """Renders organized clouds (H, W, 3) float32 in the optical frame; NaN = no return."""

    def __init__(self, model: CameraModel = CameraModel()):
        import open3d as o3d

        self._o3d = o3d
        self.model = model
        self._rays_optical = model.pixel_rays()
        directions = self._rays_optical.reshape(-1, 3) @ model.rotation.T
        origins = np.broadcast_to(np.asarray(model.position), directions.shape)
        self._rays = o3d.core.Tensor(np.hstack([origins, directions]).astype(np.float32))
        self._unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)

    def render(self, meshes, rng: np.random.Generator) -> np.ndarray:
        """Cast every pixel's ray against meshes [(vertices (V, 3), triangles (T, 3))]."""
        o3d = self._o3d
        scene = o3d.t.geometry.RaycastingScene()
        for vertices, triangles in meshes:
            scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, dtype=np.float32)),
                                o3d.core.Tensor(np.asarray(triangles, dtype=np.uint32)))
        hit = scene.cast_rays(self._rays)
        depth = hit['t_hit'].numpy().astype(float)  # = optical z: the rays have unit z
        normals = hit['primitive_normals'].numpy()
        m = self.model
        cos_incidence = np.abs(np.sum(normals * self._unit, axis=1))
        incidence = np.arccos(np.clip(cos_incidence, 0.0, 1.0))
        p_drop = np.clip((incidence - m.dropout_start) / (m.dropout_full - m.dropout_start),
                         0.0, 1.0) + m.speckle
        lost = ~np.isfinite(depth) | (depth < m.min_depth) | (depth > m.max_depth)
        lost |= rng.random(depth.shape) < p_drop
        depth[lost] = np.nan
        depth += m.depth_noise_at_1m * depth**2 * rng.standard_normal(depth.shape)
        cloud = self._rays_optical * depth.reshape(m.height, m.width, 1)
        return cloud.astype(np.float32)


#: The camera of the T-shirt scenario (paper V-C4; the paper gives no pose): behind and above
#: its start (450, 250, -880) mm, looking at (200, 350, -1100) mm [m, quaternion x, y, z, w].
TSHIRT_CAMERA = CameraModel(position=(1.2, 0.85, -0.65),
                            quaternion=(0.43566, 0.70491, -0.47614, -0.29427))
