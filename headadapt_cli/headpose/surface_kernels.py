"""Compiled inner loops of the session mode (:mod:`headadapt_cli.headpose.session`; numba,
compiled on first use and cached).

- The ICP of :func:`headadapt_cli.headpose.session.fit_surfaces`: the frames' points into their
  head frames (:func:`head_points`), their cells in a surface's lookup grid (:func:`grid_pairs`),
  and one step of every frame (:func:`icp_step`: its pairs' weights, 6 × 6 normal equations,
  solve and update); with numpy's temporaries over all the frames' points the session mode's
  second stage took 1.2-1.7 times as long (five training sets).
- A fused surface (:func:`headadapt_cli.headpose.session.build_surface`): its voxels
  (:func:`voxel_means`; numpy's unique and bincounts took 2-3 times as long) and the scatter
  matrices of its normals (:func:`neighbour_scatter`).

Each computes what the numpy code it stands for computes, in the same arithmetic but for the
order of the 6 × 6 normal equations' sums (the tests compare them with numpy).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from headadapt_cli.cholesky import cholesky_solve
from headadapt_cli.headpose.kernels import rotate_by


@numba.njit(cache=True, error_model="numpy")
def head_points(P: np.ndarray, counts: np.ndarray, R: np.ndarray, t: np.ndarray,
                act: np.ndarray, q: np.ndarray) -> None:
    """``q[a, n] ← R[f]ᵀ·(P[f, n] − t[f])`` for each frame ``f = act[a]`` and its first
    ``counts[f]`` points of ``P`` (F, N, 3): camera-frame points into the frame's head frame."""
    for a in range(act.size):
        f = act[a]
        Rf, tf = R[f], t[f]
        for n in range(counts[f]):
            d0, d1, d2 = P[f, n, 0] - tf[0], P[f, n, 1] - tf[1], P[f, n, 2] - tf[2]
            for j in range(3):
                q[a, n, j] = d0 * Rf[0, j] + d1 * Rf[1, j] + d2 * Rf[2, j]


@numba.njit(cache=True, error_model="numpy")
def grid_pairs(q: np.ndarray, counts: np.ndarray, origin: np.ndarray, inv_cell: float,
               grid: np.ndarray, unset: int, j: np.ndarray, todo_at: np.ndarray,
               todo_cell: np.ndarray) -> int:
    """The lookup grid's entry (``grid`` (nx, ny, nz), cells ``1 / inv_cell`` from ``origin``)
    for each of the first ``counts[a]`` head-frame points of ``q`` (A, N, 3) into ``j`` (A, N)
    (-1: outside the grid or past a frame's points); each point whose cell is still ``unset``
    has its flat index in ``j`` put into ``todo_at`` and its cell's flat index into
    ``todo_cell``; returns their number."""
    nx, ny, nz = grid.shape
    flat = grid.reshape(-1)
    n_todo = 0
    for a in range(q.shape[0]):
        for n in range(q.shape[1]):
            j[a, n] = -1
            if n >= counts[a]:
                continue
            i0 = math.floor((q[a, n, 0] - origin[0]) * inv_cell)
            i1 = math.floor((q[a, n, 1] - origin[1]) * inv_cell)
            i2 = math.floor((q[a, n, 2] - origin[2]) * inv_cell)
            if i0 < 0 or i1 < 0 or i2 < 0 or i0 >= nx or i1 >= ny or i2 >= nz:
                continue
            cell = (int(i0) * ny + int(i1)) * nz + int(i2)
            v = flat[cell]
            if v == unset:
                todo_at[n_todo] = a * q.shape[1] + n
                todo_cell[n_todo] = cell
                n_todo += 1
            j[a, n] = v
    return n_todo


@numba.njit(cache=True, error_model="numpy")
def icp_step(q: np.ndarray, j: np.ndarray, counts: np.ndarray, act: np.ndarray,
             Ps: np.ndarray, Ns: np.ndarray, s2: float, pair2: float, far_cost: float,
             final: bool, last: np.ndarray, R: np.ndarray, t: np.ndarray, step_rad: float,
             step_m: float, rms: np.ndarray, inliers: np.ndarray, cost: np.ndarray
             ) -> np.ndarray:
    """One step of the side-by-side point-to-plane ICP of
    :func:`headadapt_cli.headpose.session.fit_surfaces` for each frame ``f = act[a]``: its
    head-frame points ``q[a]`` paired with the surface points ``j[a]`` (-1: none; pairs farther
    than ``pair2`` [m²] dropped), Cauchy weights of scale² ``s2``. A frame with fewer than 6
    pairs stops unscored; one that converged at its last step (``last[f]``) or at the
    ``final`` evaluation is scored (``rms``, ``inliers``, ``cost``); the others take a
    Gauss-Newton step (``R[f]``, ``t[f]`` updated in place, ``last[f]`` whether the step
    turned less than ``step_rad`` and moved less than ``step_m``). Returns which of ``act``
    stepped."""
    stepped = np.zeros(act.size, np.bool_)
    H, g = np.empty((6, 6)), np.empty(6)
    L, x, Jr = np.empty((6, 6)), np.empty(6), np.empty(6)
    for a in range(act.size):
        f = act[a]
        H[:] = 0.0
        g[:] = 0.0
        n_pair = 0
        sw = swr2 = slog = 0.0
        n_pts = counts[f]
        for n in range(n_pts):
            k = j[a, n]
            if k < 0:
                continue
            q0, q1, q2 = q[a, n, 0], q[a, n, 1], q[a, n, 2]
            d0, d1, d2 = q0 - Ps[k, 0], q1 - Ps[k, 1], q2 - Ps[k, 2]
            if d0 * d0 + d1 * d1 + d2 * d2 >= pair2:
                continue
            n0, n1, n2 = Ns[k, 0], Ns[k, 1], Ns[k, 2]
            r = d0 * n0 + d1 * n1 + d2 * n2
            r2 = r * r
            w = 1.0 / (1.0 + r2 / s2)
            n_pair += 1
            sw += w
            swr2 += w * r2
            slog += math.log1p(r2 / s2)
            Jr[0] = q1 * n2 - q2 * n1
            Jr[1] = q2 * n0 - q0 * n2
            Jr[2] = q0 * n1 - q1 * n0
            Jr[3], Jr[4], Jr[5] = n0, n1, n2
            for u in range(6):
                wu = w * Jr[u]
                g[u] += wu * r
                for v in range(u + 1):
                    H[u, v] += wu * Jr[v]
        if n_pair < 6:                                  # no fit: infinite RMS, no inliers
            continue
        if last[f] or final:
            rms[f] = math.sqrt(swr2 / sw)
            inliers[f] = n_pair / n_pts
            cost[f] = (slog + (n_pts - n_pair) * far_cost) / n_pts
            continue
        for u in range(6):
            H[u, u] += 1e-9
            for v in range(u):
                H[v, u] = H[u, v]
        cholesky_solve(H, g, L, x)                      # the step is −x
        rotate_by(R[f], x[0], x[1], x[2])
        Rf, tf = R[f], t[f]
        for i in range(3):
            tf[i] += Rf[i, 0] * x[3] + Rf[i, 1] * x[4] + Rf[i, 2] * x[5]
        last[f] = (math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]) < step_rad
                   and math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5]) < step_m)
        stepped[a] = True
    return stepped


@numba.njit(cache=True, error_model="numpy")
def neighbour_scatter(points: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """(n, 3, 3) the scatter matrix about their mean of each point's neighbours ``points[nb[i]]``
    (``nb`` (n, k) indices into ``points`` (m, 3))."""
    n, k = nb.shape
    C = np.zeros((n, 3, 3))
    for i in range(n):
        m0 = m1 = m2 = 0.0
        for a in range(k):
            p = points[nb[i, a]]
            m0 += p[0]
            m1 += p[1]
            m2 += p[2]
        m0, m1, m2 = m0 / k, m1 / k, m2 / k
        for a in range(k):
            p = points[nb[i, a]]
            x, y, z = p[0] - m0, p[1] - m1, p[2] - m2
            C[i, 0, 0] += x * x
            C[i, 0, 1] += x * y
            C[i, 0, 2] += x * z
            C[i, 1, 1] += y * y
            C[i, 1, 2] += y * z
            C[i, 2, 2] += z * z
        C[i, 1, 0], C[i, 2, 0], C[i, 2, 1] = C[i, 0, 1], C[i, 0, 2], C[i, 1, 2]
    return C


@numba.njit(cache=True, error_model="numpy")
def voxel_means(P: np.ndarray, frame: np.ndarray, voxel: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """The points ``P`` (n, 3) [m] averaged per voxel of side ``voxel``: each occupied voxel's
    mean point (v, 3) and the number of frames among its points (``frame`` (n,), the index of
    each point's frame, in non-decreasing order), the voxels in the order of their flat index
    over the points' bounding box (as :func:`numpy.unique` of the indices gives them); the
    sums taken point by point (as :func:`numpy.bincount` takes them)."""
    n = P.shape[0]
    key = np.empty((n, 3), np.int64)
    for i in range(n):
        for j in range(3):
            key[i, j] = np.int64(math.floor(P[i, j] / voxel))
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    for j in range(3):
        lo[j], hi[j] = key[:, j].min(), key[:, j].max()
    span1, span2 = hi[1] - lo[1] + 1, hi[2] - lo[2] + 1
    flat = np.empty(n, np.int64)
    for i in range(n):
        flat[i] = ((key[i, 0] - lo[0]) * span1 + (key[i, 1] - lo[1])) * span2 + key[i, 2] - lo[2]
    order = np.argsort(flat, kind="mergesort")
    inv = np.empty(n, np.int64)
    n_vox = 0
    for a in range(n):
        i = order[a]
        if a == 0 or flat[i] != flat[order[a - 1]]:
            n_vox += 1
        inv[i] = n_vox - 1
    total = np.zeros((n_vox, 3))
    count = np.zeros(n_vox)
    seen = np.zeros(n_vox, np.int64)
    last = np.full(n_vox, -1, np.int64)
    for i in range(n):
        v = inv[i]
        for j in range(3):
            total[v, j] += P[i, j]
        count[v] += 1.0
        if last[v] != frame[i]:
            last[v] = frame[i]
            seen[v] += 1
    for v in range(n_vox):
        for j in range(3):
            total[v, j] /= count[v]
    return total, seen
