"""Camera pose and pinhole model of an organized cloud (no rclpy).

The camera pose is the optical frame `camera` (z forward, x right, y down) in base_link, a
4x4 homogeneous matrix T_base_camera [m] (obb_fabric.geometry: pose_matrix, transform_points).
tf2 is not available here, so the pose is a parameter (CAMERA_POSITION / CAMERA_QUATERNION in
obb_fabric.cell_geometry by default).

An organized cloud does not carry its intrinsics, but each valid pixel (u, v) holds the 3D
point it saw, so the pinhole projection u = fx x/z + cx, v = fy y/z + cy is fitted from the
cloud itself; a crop box in space then becomes a pixel window.
"""

from dataclasses import dataclass

import numpy as np

#: Pixel stride of the sample used to fit the pinhole model (a 1120 x 800 frame: ~3,500 px).
FIT_STRIDE = 16
#: Largest fit residual [px] for which the cloud counts as a pinhole image (noise in the
#: points moves their projection by a fraction of a pixel; a window is padded by the residual).
FIT_MAX_RESIDUAL_PX = 5.0


@dataclass(frozen=True)
class Pinhole:
    """Pinhole intrinsics of an organized cloud of `height` x `width` pixels [px]."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    #: Largest deviation of a sampled pixel from its point's projection [px].
    residual: float = 0.0

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Return pixel coordinates (..., 2) = (u, v) of points (..., 3) in the camera frame."""
        points_camera = np.asarray(points_camera, dtype=float)
        z = points_camera[..., 2]
        return np.stack([self.fx * points_camera[..., 0] / z + self.cx,
                         self.fy * points_camera[..., 1] / z + self.cy], axis=-1)

    def window(self, corners_camera: np.ndarray):
        """Return the pixel window (row slice, column slice) covering a convex 3D region.

        `corners_camera` (K, 3) are the region's corners in the camera frame. Returns None
        when a corner is not in front of the camera (the window would be unbounded). The
        window is padded by the fit residual, clipped to the image; `clipped` says whether
        clipping cut it.
        """
        if np.any(corners_camera[:, 2] <= 1e-6):
            return None
        uv = self.project(corners_camera)
        pad = int(np.ceil(self.residual)) + 2
        u0, v0 = np.floor(uv.min(axis=0)).astype(int) - pad
        u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + pad + 1
        clipped = u0 < 0 or v0 < 0 or u1 > self.width or v1 > self.height
        rows = slice(max(v0, 0), max(min(v1, self.height), 0))
        cols = slice(max(u0, 0), max(min(u1, self.width), 0))
        return rows, cols, clipped

    def inside(self, points_camera: np.ndarray, margin_px: float) -> bool:
        """Whether all points (K, 3) project inside the image, `margin_px` from its border."""
        if np.any(points_camera[:, 2] <= 1e-6):
            return False
        uv = self.project(points_camera)
        return bool(np.all(uv[:, 0] >= margin_px) and np.all(uv[:, 0] <= self.width - 1 - margin_px)
                    and np.all(uv[:, 1] >= margin_px)
                    and np.all(uv[:, 1] <= self.height - 1 - margin_px))


def fit_pinhole(organized: np.ndarray, stride: int = FIT_STRIDE) -> Pinhole | None:
    """Fit the pinhole model of an organized cloud (H, W, 3) in the camera frame.

    Returns None when too few pixels are valid or the cloud is not a pinhole image (residual
    above FIT_MAX_RESIDUAL_PX), in which case callers fall back to a mask over the whole frame.
    """
    height, width = organized.shape[:2]
    sample = organized[::stride, ::stride].astype(np.float64)
    v, u = np.mgrid[0:height:stride, 0:width:stride]
    valid = np.isfinite(sample).all(axis=-1) & (sample[..., 2] > 1e-6)
    if np.count_nonzero(valid) < 8:
        return None
    p, u, v = sample[valid], u[valid].astype(float), v[valid].astype(float)
    a = p[:, 0] / p[:, 2]
    b = p[:, 1] / p[:, 2]
    if np.ptp(a) < 1e-9 or np.ptp(b) < 1e-9:
        return None
    (fx, cx), *_ = np.linalg.lstsq(np.stack([a, np.ones_like(a)], 1), u, rcond=None)
    (fy, cy), *_ = np.linalg.lstsq(np.stack([b, np.ones_like(b)], 1), v, rcond=None)
    residual = max(np.abs(fx * a + cx - u).max(), np.abs(fy * b + cy - v).max())
    if residual > FIT_MAX_RESIDUAL_PX:
        return None
    return Pinhole(float(fx), float(fy), float(cx), float(cy), width, height, float(residual))
