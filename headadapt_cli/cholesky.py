"""A small symmetric positive definite solve, compiled (numba): the IK solver's and the head-pose
fit's 6×6 normal equations, where LAPACK's call overhead would dominate."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, error_model="numpy")
def cholesky_solve(A: np.ndarray, b: np.ndarray, L: np.ndarray, x: np.ndarray) -> None:
    """``x ← A⁻¹·b`` for a symmetric positive definite ``A`` (n, n); ``L`` (n, n) scratch."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        d = math.sqrt(max(d, 1e-300))
        L[j, j] = d
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / d
    for i in range(n):
        v = b[i]
        for k in range(i):
            v -= L[i, k] * x[k]
        x[i] = v / L[i, i]
    for i in range(n - 1, -1, -1):
        v = x[i]
        for k in range(i + 1, n):
            v -= L[k, i] * x[k]
        x[i] = v / L[i, i]
