"""The head shape model built from simulator subjects (training only: imports the simulator).

The distance field of each subject's head primitives on the grid of :mod:`.shape`, clipped to
± :data:`TRUNCATION_M`; the mean and the principal modes over ``subject_shapes(n, seed)`` make
the :class:`~headadapt_cli.headpose.shape.HeadShapeModel` that the run-time fit samples.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.headpose.shape import HeadShapeModel, grid_points
from headadapt_cli.sim.person import head_parts, subject_shapes

#: Distances are clipped to ± this [m]: the fit only needs the band around the surface (a wider
#: band, 5 cm for the mean, widened no basin that mattered and cost accuracy).
TRUNCATION_M = 0.02


def head_distance(subject, points: NDArray) -> NDArray:
    """Approximate signed distance [m] of head-frame ``points`` (..., 3) to the head of the
    simulator subject ``subject`` (its head primitives: the union of ellipsoids, some cut by a
    plane), clipped to ± :data:`TRUNCATION_M`. Per ellipsoid ``k₀(k₀ − 1)/k₁`` with
    ``k₀ = |p/a|``, ``k₁ = |p/a²|`` in its own axes (exact on the surface, close near it)."""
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
