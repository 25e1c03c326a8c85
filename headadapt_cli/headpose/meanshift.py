"""Clustering of head-centre votes: a density seed on a voxel grid, then mean shift."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def densest_seed(votes_m: NDArray[np.float64], cell_m: float) -> NDArray[np.float64]:
    """(3,) mean of the votes in the most populated ``2x2x2`` block of ``cell_m`` voxels."""
    best_n, best = -1, votes_m.mean(0)
    for shift in (0.0, 0.5):
        key = np.clip(np.floor(votes_m / cell_m + shift).astype(np.int64), -4096, 4095) + 4096
        k = (key[:, 0] << 26) | (key[:, 1] << 13) | key[:, 2]
        uniq, inv, cnt = np.unique(k, return_inverse=True, return_counts=True)
        j = int(np.argmax(cnt))
        if cnt[j] > best_n:
            best_n, best = int(cnt[j]), votes_m[inv.reshape(-1) == j].mean(0)
    return best


def mean_shift(votes_m: NDArray[np.float64], start_m: NDArray[np.float64], radius_m: float,
               max_iter: int = 20, tol_m: float = 2e-4) -> tuple[NDArray[np.float64],
                                                                 NDArray[np.bool_]]:
    """Flat-kernel mean shift from ``start_m``: the mode (3,) and the votes within ``radius_m``
    of it (N,) bool."""
    c = np.asarray(start_m, dtype=float)
    r2 = radius_m * radius_m
    inside = np.zeros(len(votes_m), bool)
    for _ in range(max_iter):
        d2 = ((votes_m - c) ** 2).sum(1)
        inside = d2 < r2
        if not inside.any():
            break
        new = votes_m[inside].mean(0)
        step = float(np.linalg.norm(new - c))
        c = new
        if step < tol_m:
            break
    inside = ((votes_m - c) ** 2).sum(1) < r2
    return c, inside
