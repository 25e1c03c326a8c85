"""A linear model of head shape: the head's signed distance field as a mean plus shape modes.

``D(q; β) = D₀(q) + Σ_k β_k·B_k(q)`` [m] at head-frame points ``q`` (negative inside the head),
on a voxel grid of the head frame, sampled trilinearly (values and their exact gradient). The
fields are built by principal component analysis of the distance fields of simulator subjects
(:func:`~headadapt_cli.headpose.simshape.simulator_shape_model`, training only), each at unit
``head_scale`` (the fit's scale takes the size); every mode is scaled by its standard deviation
over those subjects, so ``β ~ N(0, I)``. With no modes the model is a plain template of one
head. This module loads and samples the model; it does not import the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]

#: Head-frame box of the grid [m] (holds the cranium, face, ears and hair of every subject).
GRID_LO_M = (-0.14, -0.13, -0.17)
GRID_HI_M = (0.15, 0.13, 0.14)

@dataclass(frozen=True, eq=False)
class HeadShapeModel:
    """``fields`` (nx, ny, nz, 1 + K) float32: the mean distance field and ``K`` modes [m] at the
    voxel centres ``origin_m + voxel_m·(i, j, k)`` of the head frame."""

    fields: F32
    origin_m: NDArray[np.float64]
    voxel_m: float
    # derived in __post_init__: the fields flat (voxels, 1 + K) and the mean's alone, per voxel
    # and field value and gradient (voxels, 1 + K, 4) float16 and the mean's alone, the flat
    # offsets of a cell's 8 corners and the flat-index step of each axis
    _flat: F32 = field(init=False, repr=False)
    _flat0: F32 = field(init=False, repr=False)
    _taylor: NDArray[np.float16] = field(init=False, repr=False)
    _taylor0: NDArray[np.float16] = field(init=False, repr=False)
    _corners: NDArray[np.intp] = field(init=False, repr=False)
    _strides: NDArray[np.intp] = field(init=False, repr=False)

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
        grid: NDArray[np.float16] = np.empty(f.shape[:3] + (C, 4), np.float16)
        for c in range(C):
            grid[..., c, 0] = f[..., c]
            # a 3-D field has one gradient array per axis (numpy's stub: ndarray | Any)
            grads = cast(tuple[NDArray[np.float64], ...],
                         np.gradient(f[..., c].astype(np.float64), self.voxel_m))
            grid[..., c, 1:] = np.stack(grads, axis=-1)
        table = grid.reshape(-1, C, 4)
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
