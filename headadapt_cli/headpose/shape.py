"""A linear model of head shape: the head's signed distance field as a mean plus shape modes.

``D(q; β) = D₀(q) + Σ_k β_k·B_k(q)`` [m] at head-frame points ``q`` (negative inside the head),
on a voxel grid of the head frame, sampled trilinearly (values and their exact gradient). The
fields are built by principal component analysis of the distance fields of simulator subjects
(:func:`simulator_shape_model`), each at unit ``head_scale`` (the fit's scale takes the size);
every mode is scaled by its standard deviation over those subjects, so ``β ~ N(0, I)``. With no
modes the model is a plain template of one head.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]

#: Head-frame box of the grid [m] (holds the cranium, face, ears and hair of every subject).
GRID_LO_M = (-0.14, -0.13, -0.17)
GRID_HI_M = (0.15, 0.13, 0.14)
#: Distances are clipped to ± this [m]: the fit only needs the band around the surface (a wider
#: band, 5 cm for the mean, widened no basin that mattered and cost accuracy).
TRUNCATION_M = 0.02


@dataclass(frozen=True, eq=False)
class HeadShapeModel:
    """``fields`` (nx, ny, nz, 1 + K) float32: the mean distance field and ``K`` modes [m] at the
    voxel centres ``origin_m + voxel_m·(i, j, k)`` of the head frame."""

    fields: F32
    origin_m: NDArray[np.float64]
    voxel_m: float

    @property
    def n_modes(self) -> int:
        return int(self.fields.shape[3]) - 1

    def __post_init__(self) -> None:
        f = self.fields
        sy, sz = f.shape[1] * f.shape[2], f.shape[2]
        corners = np.array([dx * sy + dy * sz + dz for dx in (0, 1) for dy in (0, 1)
                            for dz in (0, 1)])
        flat = np.ascontiguousarray(f.reshape(-1, f.shape[3]), np.float32)
        object.__setattr__(self, "_flat", flat)
        object.__setattr__(self, "_flat0", np.ascontiguousarray(flat[:, 0]))
        # per voxel and field: value and gradient (float16 in memory: a quarter of float64)
        C = f.shape[3]
        table = np.empty(f.shape[:3] + (C, 4), np.float16)
        for c in range(C):
            table[..., c, 0] = f[..., c]
            table[..., c, 1:] = np.stack(np.gradient(f[..., c].astype(np.float64),
                                                     self.voxel_m), axis=-1)
        table = table.reshape(-1, C, 4)
        object.__setattr__(self, "_taylor", table)
        object.__setattr__(self, "_taylor0", np.ascontiguousarray(table[:, 0]))
        object.__setattr__(self, "_corners", corners)
        object.__setattr__(self, "_strides", np.array([sy, sz, 1]))

    def taylor_bits(self, n_fields: int) -> NDArray[np.uint16]:
        """(voxels, ≥ n_fields, 4) float16 bit patterns of each field's value and gradient (the
        mean's alone, compact, for ``n_fields == 1``)."""
        table = self._taylor0[:, None] if n_fields == 1 else self._taylor
        return table.view(np.uint16)

    @property
    def max_index(self) -> NDArray[np.int64]:
        """(3,) largest voxel index along each axis."""
        return np.array(self.fields.shape[:3], np.int64) - 1

    @property
    def voxel_strides(self) -> NDArray[np.int64]:
        """(3,) flat-index step of each axis."""
        return self._strides.astype(np.int64)

    def sample_nearest(self, q: NDArray, coef: NDArray, n_fields: int
                       ) -> tuple[NDArray, NDArray, NDArray, NDArray[np.bool_]]:
        """At head-frame points ``q`` (M, 3) [m], cheaply, from each point's nearest voxel
        moved along its gradient (a first-order step): the combined field
        ``D = Σ_c coef_c·field_c`` (M,) of the first ``n_fields`` fields with per-point
        coefficients ``coef`` (M, n_fields), its gradient (M, 3), every field's value
        (M, n_fields), and which points lie inside the grid."""
        f = (np.asarray(q, float) - self.origin_m) * (1.0 / self.voxel_m)
        n = np.array(self.fields.shape[:3]) - 1
        i = np.rint(f).astype(np.intp)
        ok = np.all((i >= 0) & (i <= n), axis=1)
        np.clip(i, 0, n, out=i)
        step = (f - i) * self.voxel_m                              # (M, 3) [m]
        vox = i @ self._strides
        if n_fields == 1:
            t = self._taylor0[vox].astype(float)                   # (M, 4)
            g = t[:, 1:] * coef[:, :1]
            values = (t[:, 0] + (step * t[:, 1:]).sum(1))[:, None]
            return values[:, 0] * coef[:, 0], g, values, ok
        t = self._taylor[vox, :n_fields].astype(float)             # (M, C, 4)
        values = t[..., 0] + np.matmul(t[..., 1:], step[:, :, None])[..., 0]
        g = np.matmul(coef[:, None, :], t[..., 1:])[:, 0]
        return (values * coef).sum(1), g, values, ok

    def sample_trilinear(self, q: NDArray, coef: NDArray, n_fields: int
                        ) -> tuple[NDArray, NDArray, NDArray, NDArray[np.bool_]]:
        """At head-frame points ``q`` (M, 3) [m], trilinearly: the combined field
        ``D = Σ_c coef_c·field_c`` (M,) of the first ``n_fields`` fields with per-point
        coefficients ``coef`` (M, n_fields), its exact gradient (M, 3) [m/m], every field's
        value (M, n_fields), and which points lie inside the grid (outside ones get the
        border's values)."""
        flat = self._flat if n_fields > 1 else self._flat0
        f = (np.asarray(q, float) - self.origin_m) * (1.0 / self.voxel_m)
        n = np.array(self.fields.shape[:3]) - 1
        ok = np.all((f >= 0) & (f < n), axis=1)
        np.clip(f, 0, n - 1e-6, out=f)
        i = f.astype(np.intp)
        a = f - i                                                   # (M, 3) in [0, 1)
        idx = (i @ self._strides)[:, None] + self._corners         # (M, 8)
        M = len(a)
        # corner weights w = wx·wy·wz (corner order dx, dy, dz) and their derivatives in a
        wx, wy, wz = (np.stack([1.0 - a[:, k], a[:, k]], axis=1) for k in range(3))   # (M, 2)
        wxy = (wx[:, :, None] * wy[:, None, :]).reshape(M, 4, 1)
        w = (wxy * wz[:, None, :]).reshape(M, 8)
        d = np.array([-1.0, 1.0])
        dw = np.empty((M, 3, 8))
        dw[:, 0] = ((d[None, :, None] * wy[:, None, :]).reshape(M, 4, 1)
                    * wz[:, None, :]).reshape(M, 8)
        dw[:, 1] = ((wx[:, :, None] * d[None, None, :]).reshape(M, 4, 1)
                    * wz[:, None, :]).reshape(M, 8)
        dw[:, 2] = (wxy * d[None, None, :]).reshape(M, 8)
        if n_fields > 1:
            v = flat[idx]                                           # (M, 8, C)
            if v.shape[2] != n_fields:
                v = v[..., :n_fields]
            vc = np.matmul(v, coef[:, :, None])[..., 0]             # (M, 8)
            values = np.matmul(w[:, None, :], v)[:, 0]              # (M, C)
        else:
            v0 = flat[idx]                                          # (M, 8)
            vc = v0 * coef[:, :1]
            values = (w * v0).sum(1)[:, None]
        D = (w * vc).sum(1)
        grad = np.matmul(dw, vc[:, :, None])[..., 0] * (1.0 / self.voxel_m)
        return D, grad, values, ok


def grid_points(voxel_m: float) -> tuple[NDArray, NDArray]:
    """Voxel centres (nx, ny, nz, 3) [m] of the head-frame box, and its origin."""
    lo, hi = np.array(GRID_LO_M), np.array(GRID_HI_M)
    axes = [np.arange(lo[k], hi[k] + voxel_m / 2, voxel_m) for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1), lo


def head_distance(subject, points: NDArray) -> NDArray:
    """Approximate signed distance [m] of head-frame ``points`` (..., 3) to the head of the
    simulator subject ``subject`` (its head primitives: the union of ellipsoids, some cut by a
    plane), clipped to ± :data:`TRUNCATION_M`. Per ellipsoid ``k₀(k₀ − 1)/k₁`` with
    ``k₀ = |p/a|``, ``k₁ = |p/a²|`` in its own axes (exact on the surface, close near it)."""
    from headadapt_cli.sim.person import head_parts

    d = np.full(points.shape[:-1], np.inf)
    for e in head_parts(subject).values():
        p = (points - e.centre_m) @ e.R
        k0 = np.linalg.norm(p / e.axes_m, axis=-1)
        k1 = np.maximum(np.linalg.norm(p / e.axes_m ** 2, axis=-1), 1e-9)
        de = k0 * (k0 - 1.0) / k1
        if e.keep is not None:
            n, o = e.keep
            de = np.maximum(de, points @ n - o)
        np.minimum(d, de, out=d)
    return np.clip(d, -TRUNCATION_M, TRUNCATION_M)


def simulator_shape_model(n_subjects: int = 300, seed: int = 1, n_modes: int = 12,
                          voxel_m: float = 0.004) -> HeadShapeModel:
    """Mean and the first ``n_modes`` principal modes (each times its standard deviation) of
    the distance fields of ``subject_shapes(n_subjects, seed)`` at unit head scale."""
    from dataclasses import replace

    from headadapt_cli.sim.person import subject_shapes

    P, lo = grid_points(voxel_m)
    shape = P.shape[:3]
    X = np.empty((n_subjects, int(np.prod(shape))), np.float32)
    for i, s in enumerate(subject_shapes(n_subjects, seed)):
        X[i] = head_distance(replace(s, head_scale=1.0), P).ravel()
    mean = X.mean(axis=0)
    X -= mean
    k = min(n_modes, max(n_subjects - 1, 0))
    if k > 0:
        # modes from the small Gram matrix (n_subjects²) rather than the voxel covariance
        G = X.astype(np.float64) @ X.T.astype(np.float64)
        val, vec = np.linalg.eigh(G)
        order = np.argsort(val)[::-1][:k]
        val, vec = np.maximum(val[order], 0.0), vec[:, order]
        modes = (vec.T @ X) / np.sqrt(np.maximum(val, 1e-30))[:, None]   # unit rows
        modes *= np.sqrt(val / n_subjects)[:, None]                       # times std
    else:
        modes = np.zeros((0, X.shape[1]), np.float32)
    fields = np.concatenate([mean[None], modes.astype(np.float32)], axis=0)
    fields = np.moveaxis(fields.reshape((k + 1,) + shape), 0, -1)
    return HeadShapeModel(np.ascontiguousarray(fields, np.float32), lo, voxel_m)
