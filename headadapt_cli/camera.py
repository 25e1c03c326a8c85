"""The pinhole camera shared by the simulator, the head-pose estimator and the task metrics.

Optical frame: z forward, x right, y down; no distortion; the pixel ``(u, v)`` has its centre at
integer coordinates. Focal lengths and principal point are in pixels, points in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from headadapt_cli.errors import InputError

F32 = NDArray[np.float32]


@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole intrinsics ``fx, fy, cx, cy`` [px] and the image size ``width`` x ``height``
    [px]; the size is ``None`` for a bare camera matrix (the estimator takes each frame's)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int | None = None
    height: int | None = None

    @classmethod
    def from_K(cls, K: ArrayLike, width: int | None = None,
               height: int | None = None) -> PinholeCamera:
        """From a 3x3 camera matrix (or the 9 values of ``camera_info.K``, row-major)."""
        k = np.asarray(K, dtype=float).reshape(-1)
        if k.size != 9:
            raise InputError(f"camera matrix must have 9 values, not {k.size}")
        if not (np.isfinite(k).all() and k[0] > 0 and k[4] > 0):
            raise InputError(f"camera matrix has no valid focal lengths (fx={k[0]}, fy={k[4]})")
        return cls(float(k[0]), float(k[4]), float(k[2]), float(k[5]), width, height)

    @property
    def K(self) -> NDArray[np.float64]:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def size_px(self) -> tuple[int, int]:
        """``(width, height)`` [px]; ValueError for a camera without an image size."""
        if self.width is None or self.height is None:
            raise ValueError("this camera has no image size (a bare camera matrix)")
        return self.width, self.height

    def ray_xy(self) -> tuple[F32, F32]:
        """Normalised coordinates of the pixel centres, float32: ``x = (u − cx)/fx`` (W,) and
        ``y = (v − cy)/fy`` (H,)."""
        w, h = self.size_px()
        xs = ((np.arange(w) - self.cx) / self.fx).astype(np.float32)
        ys = ((np.arange(h) - self.cy) / self.fy).astype(np.float32)
        return xs, ys

    def rays(self) -> F32:
        """(H, W, 3) ray directions with z = 1 (so a ray parameter equals the depth z [m])."""
        xs, ys = self.ray_xy()
        out = np.empty((ys.size, xs.size, 3), np.float32)
        out[..., 0] = xs[None, :]
        out[..., 1] = ys[:, None]
        out[..., 2] = 1.0
        return out

    def project(self, points_cam_m: ArrayLike) -> NDArray[np.float64]:
        """(N, 2) pixel coordinates ``u, v`` [px] of (N, 3) optical-frame points [m]; NaN for
        points with z ≤ 0."""
        p = np.asarray(points_cam_m, dtype=float).reshape(-1, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(p[:, 2] > 0, p[:, 2], np.nan)
            return np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], -1)

    def backproject(self, uv_px: ArrayLike, z_m: ArrayLike) -> NDArray[np.float64]:
        """(N, 3) optical-frame points [m] of pixels ``uv_px`` (N, 2) at depths ``z_m`` (N,)."""
        uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
        z = np.asarray(z_m, dtype=float).reshape(-1)
        return np.stack([(uv[:, 0] - self.cx) / self.fx * z, (uv[:, 1] - self.cy) / self.fy * z,
                         z], -1)
