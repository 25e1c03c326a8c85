"""The head shape model built from simulator subjects (training only: imports the simulator).

The distance field of each subject's head primitives on the grid of :mod:`.shape`, clipped to
± :data:`TRUNCATION_M`; the mean and the principal modes over ``subject_shapes(n, seed)`` make
the :class:`~headadapt_cli.headpose.shape.HeadShapeModel` that the run-time fit samples. With a
:class:`~headadapt_cli.headpose.widen.Widening`, a fraction of the subjects are widened first as
the training frames are (proportions, hair volumes, beards, glasses, displacement fields).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.headpose.shape import HeadShapeModel, grid_points
from headadapt_cli.headpose.widen import (
    Widening,
    ellipsoid_distance,
    random_extras,
    widen_subject,
    widened_head_distance,
)
from headadapt_cli.sim.person import head_parts, subject_shapes

#: Distances are clipped to ± this [m]: the fit only needs the band around the surface (a wider
#: band, 5 cm for the mean, widened no basin that mattered and cost accuracy).
TRUNCATION_M = 0.02


def head_distance(subject, points: NDArray, clip: bool = True) -> NDArray:
    """Approximate signed distance [m] of head-frame ``points`` (..., 3) to the head of the
    simulator subject ``subject`` (its head primitives: the union of ellipsoids, some cut by a
    plane, :func:`~headadapt_cli.headpose.widen.ellipsoid_distance`), clipped to
    ± :data:`TRUNCATION_M` (``clip=False``: not clipped, and points farther than
    ``3·TRUNCATION_M`` beyond every ellipsoid's largest semi-axis are inf: only the band matters).
    """
    flat = points.reshape(-1, 3)
    d = np.full(flat.shape[0], np.inf)
    for e in head_parts(subject).values():
        r = float(np.max(e.axes_m)) + 3.0 * TRUNCATION_M
        near = np.flatnonzero(((flat - e.centre_m) ** 2).sum(-1) < r * r)
        d[near] = np.minimum(d[near], ellipsoid_distance(e, flat[near]))
    out = d.reshape(points.shape[:-1])
    return np.clip(out, -TRUNCATION_M, TRUNCATION_M) if clip else out


def _subject_field(s, P: NDArray, i: int, seed: int, widening: Widening | None) -> NDArray:
    """The clipped distance field of subject number ``i`` at unit head scale (widened when the
    draw of ``default_rng([seed, i, 11])`` falls within ``widening.fraction``)."""
    s = replace(s, head_scale=1.0)
    rng = np.random.default_rng([int(seed), i, 11])
    if widening is None or rng.random() >= widening.fraction:
        return head_distance(s, P)
    s = replace(widen_subject(rng, s, widening), head_scale=1.0)
    d = widened_head_distance(head_distance(s, P, clip=False), random_extras(rng, s, widening), P)
    return np.clip(d, -TRUNCATION_M, TRUNCATION_M)


def simulator_shape_model(n_subjects: int = 300, seed: int = 1, n_modes: int = 12,
                          voxel_m: float = 0.004,
                          widening: Widening | None = None) -> HeadShapeModel:
    """Mean and the first ``n_modes`` principal modes (each times its standard deviation) of
    the distance fields of ``subject_shapes(n_subjects, seed)`` at unit head scale (a fraction
    of them widened by ``widening``)."""
    P, lo = grid_points(voxel_m)
    shape = P.shape[:3]
    X = np.empty((n_subjects, int(np.prod(shape))), np.float32)
    for i, s in enumerate(subject_shapes(n_subjects, seed)):
        X[i] = _subject_field(s, P, i, seed, widening).ravel()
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
