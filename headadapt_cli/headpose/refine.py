"""Refinement of a head pose by aligning the head's depth points to a template's distance field.

The template is a signed distance field ``D(q)`` [m] of a head surface on a voxel grid of the
head frame (negative inside), stored with its gradient. Given points ``p`` (camera frame) near a
first estimate, Gauss-Newton with robust (Geman-McClure) weights minimises
``Σ w·(s·D(q))²`` over the pose and a scale ``s`` of the head (people's heads differ in size),
with ``q = s⁻¹·Rᵀ(p − t)``; points that map outside the grid do not count. Updates:
``R ← R·exp(δω)``, ``t ← t + δt``, ``s ← s·exp(δs)``, ``s`` kept within ``scale_range``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.headpose.frames import rotvec_to_matrix

F32 = NDArray[np.float32]


@dataclass(frozen=True, eq=False)
class HeadTemplate:
    """``grid`` (nx, ny, nz, 4) float32: signed distance [m] and its gradient at the voxel
    centres ``origin_m + voxel_m·(i, j, k)`` of the head frame."""

    grid: F32
    origin_m: NDArray[np.float64]
    voxel_m: float

    def sample(self, q: NDArray) -> tuple[NDArray, NDArray, NDArray[np.bool_]]:
        """Trilinear ``D`` (N,), gradient (N, 3) at head-frame points ``q`` (N, 3), and which
        points lie inside the grid."""
        g = self.grid
        f = (q - self.origin_m) * (1.0 / self.voxel_m)
        n = np.array(g.shape[:3]) - 1
        ok = np.all((f >= 0) & (f < n), axis=1)
        np.clip(f, 0, n - 1e-6, out=f)
        i = f.astype(np.intp)
        a = f - i
        sy, sz = g.shape[1] * g.shape[2], g.shape[2]
        base = i @ np.array([sy, sz, 1])
        idx = base[:, None] + self._corners                       # (N, 8)
        ax, ay, az = a[:, 0:1], a[:, 1:2], a[:, 2:3]
        bx, by, bz = 1 - ax, 1 - ay, 1 - az
        w = np.concatenate([bx * by * bz, bx * by * az, bx * ay * bz, bx * ay * az,
                            ax * by * bz, ax * by * az, ax * ay * bz, ax * ay * az], axis=1)
        v = self._flat[idx]                                        # (N, 8, 4)
        out = np.einsum("nk,nkc->nc", w, v)
        return out[:, 0], out[:, 1:], ok

    def __post_init__(self) -> None:
        g = self.grid
        sy, sz = g.shape[1] * g.shape[2], g.shape[2]
        corners = np.array([dx * sy + dy * sz + dz for dx in (0, 1) for dy in (0, 1)
                            for dz in (0, 1)])
        object.__setattr__(self, "_flat", g.reshape(-1, 4).astype(np.float64))
        object.__setattr__(self, "_corners", corners)


def template_from_solid(inside: NDArray[np.bool_], origin_m: NDArray,
                        voxel_m: float) -> HeadTemplate:
    """Signed distance field (and gradient) of an occupancy grid ``inside`` (nx, ny, nz)."""
    from scipy.ndimage import distance_transform_edt

    d_out = distance_transform_edt(~inside) * voxel_m
    d_in = distance_transform_edt(inside) * voxel_m
    sdf = np.where(inside, -d_in + 0.5 * voxel_m, d_out - 0.5 * voxel_m)
    grad = np.stack(np.gradient(sdf, voxel_m), axis=-1)
    grid = np.concatenate([sdf[..., None], grad], axis=-1).astype(np.float32)
    return HeadTemplate(grid, np.asarray(origin_m, float), float(voxel_m))


def simulator_template(voxel_m: float = 0.004, fine: int = 2) -> HeadTemplate:
    """The template of the simulator's average subject (:class:`SubjectShape` defaults): its
    head primitives voxelised at ``voxel_m / fine``, then the distance field at ``voxel_m``."""
    from headadapt_cli.sim.person import SubjectShape, head_parts

    parts = list(head_parts(SubjectShape()).values())
    lo, hi = np.array([-0.14, -0.13, -0.17]), np.array([0.15, 0.13, 0.14])
    h = voxel_m / fine
    axes = [np.arange(lo[k], hi[k] + h / 2, h) for k in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    P = np.stack([X, Y, Z], -1)
    inside = np.zeros(X.shape, bool)
    for e in parts:
        M = (e.R / e.axes_m ** 2) @ e.R.T
        d = P - e.centre_m
        q = np.einsum("...i,ij,...j->...", d, M, d) <= 1.0
        if e.keep is not None:
            n, o = e.keep
            q &= P @ n <= o
        inside |= q
    t = template_from_solid(inside, lo, h)
    sub = t.grid[::fine, ::fine, ::fine]
    return HeadTemplate(np.ascontiguousarray(sub), lo, voxel_m)


@dataclass(frozen=True)
class RefineParams:
    """Gauss-Newton settings: iterations, robust scale ``sigma_m`` [m], damping, scale range,
    points used. When the fit from the voted pose costs more than ``retry_cost`` (a wrong
    basin: good fits cost about 0.1, wrong ones 0.3 and more), it is also tried from the voted
    rotation turned by ``yaw_starts_deg`` about the head's vertical axis; the cheapest wins.
    (Off by default: on rendered frames it fixed as many profile views as it broke.)"""

    iterations: int = 8
    sigma_m: float = 0.006
    damping: float = 1e-6
    scale_range: tuple[float, float] = (0.85, 1.15)
    max_points: int = 500
    yaw_starts_deg: tuple[float, ...] = ()
    retry_cost: float = 0.2


@dataclass(frozen=True)
class RefineResult:
    """Refined ``T_cam_head`` (7,), head ``scale``, robust RMS residual [m], inlier count and
    ``cost``: the mean Geman-McClure loss ``r²/(r² + σ²)`` over all points (1 for a point
    outside the template's grid), the score that compares fits from different starts."""

    T_cam_head: NDArray[np.float64]
    scale: float
    rms_m: float
    n_inliers: int
    cost: float


def refine_pose(template: HeadTemplate, points_cam: NDArray, R0: NDArray, t0: NDArray,
                params: RefineParams = RefineParams(), scale0: float = 1.0) -> RefineResult:
    """Align ``points_cam`` (N, 3) [m] to the template from the pose ``(R0, t0)``."""
    from headadapt_cli.geometry import matrix_to_quat

    p = np.asarray(points_cam, float)
    if len(p) > params.max_points:
        p = p[np.linspace(0, len(p) - 1, params.max_points).astype(np.intp)]
    R, t, s = np.array(R0, float), np.array(t0, float), float(scale0)
    lo, hi = params.scale_range
    sig2 = params.sigma_m ** 2
    for _ in range(params.iterations):
        q = ((p - t) @ R) / s
        D, g, ok = template.sample(q)
        r = s * D
        w = ok * (sig2 / (sig2 + r * r)) ** 2
        J = np.empty((len(p), 7))
        J[:, 0:3] = s * np.cross(g, q)
        J[:, 3:6] = -(g @ R.T)
        J[:, 6] = s * (D - (g * q).sum(1))
        Jw = J * w[:, None]
        A = Jw.T @ J + params.damping * np.eye(7)
        b = Jw.T @ r
        try:
            delta = -np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            break
        R = R @ rotvec_to_matrix(delta[0:3])
        t = t + delta[3:6]
        s = float(np.clip(s * np.exp(delta[6]), lo, hi))
        if np.abs(delta[:6]).max() < 1e-5:
            break
    q = ((p - t) @ R) / s
    D, _, ok = template.sample(q)
    r = s * D
    w = ok * (sig2 / (sig2 + r * r)) ** 2
    rho = np.where(ok, r * r / (r * r + sig2), 1.0)
    rms = float(np.sqrt((w * r * r).sum() / max(w.sum(), 1e-12)))
    return RefineResult(np.concatenate([t, matrix_to_quat(R)]), s, rms,
                        int(np.count_nonzero(w > 0.25)), float(rho.mean()))


def refine_multi(template: HeadTemplate, points_cam: NDArray, starts: list[NDArray],
                 t0: NDArray, params: RefineParams = RefineParams()) -> RefineResult:
    """:func:`refine_pose` from ``starts[0]``, and from the other rotations of ``starts`` only
    when that fit costs more than ``params.retry_cost``; the fit of lowest ``cost``."""
    best = refine_pose(template, points_cam, starts[0], t0, params)
    if best.cost <= params.retry_cost:
        return best
    for R0 in starts[1:]:
        res = refine_pose(template, points_cam, R0, t0, params)
        if res.cost < best.cost:
            best = res
    return best
