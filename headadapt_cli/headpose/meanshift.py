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
    of it (N,) bool (compiled: :func:`~headadapt_cli.headpose.kernels.mean_shift_flat`)."""
    from headadapt_cli.headpose.kernels import mean_shift_flat

    return mean_shift_flat(np.ascontiguousarray(votes_m, float),
                           np.asarray(start_m, dtype=float), radius_m * radius_m, max_iter,
                           tol_m)
