"""Compiled inner loops of the head-pose estimator (numba, compiled on first use and cached).

- :func:`fit_nearest`: the Gauss-Newton fit of :func:`headadapt_cli.headpose.refine.fit_from`
  with the fields sampled at the nearest voxel (:meth:`HeadShapeModel.sample_nearest`): one
  pass over the points per iteration fills their Jacobian rows (parameters × points, one
  start at a time: no starts × points × parameters arrays), then each entry of the normal
  equations is one pass over two contiguous rows (:func:`_normal_equations`, the only kernel
  compiled with ``fastmath``: its sums may be reordered; summing each point's outer product
  into the matrix, as before, made the fit take 12-22 % longer). Each start stops on its own
  once its step is below 1e-5.
  :func:`fit_trilinear` is the same fit sampled trilinearly (the polish of the best
  candidate), its starts stopping together.
- :func:`forest_leaves`: :meth:`Forest.apply` (the leaf of each patch in each tree, with the
  rectangle tests of :func:`headadapt_cli.headpose.features.rect_feature`), patch by patch.
- :func:`mean_shift_flat`: :func:`headadapt_cli.headpose.meanshift.mean_shift`.
- :func:`vote_centres`: the head centres of the forest's votes (``_votes`` of
  :mod:`headadapt_cli.headpose.estimate`).
- :func:`carried_counts` and :func:`see_through_cells`: the surroundings checks of a fitted
  head (:func:`headadapt_cli.headpose.estimate.surroundings_failure`): the body below it and
  the surfaces it would hide.
- :func:`range_cells`: the cells and range integral image of
  :func:`headadapt_cli.headpose.features.prepare`, in one pass over the pixels.
- :func:`inside_fits` and :func:`through_fits`: the free-space term of
  :func:`headadapt_cli.headpose.refine.free_space_fraction`.

The session mode's loops are in :mod:`.surface_kernels`.

Tried and left (each measured on the fits of 40 strongly widened training frames, or the
forest walks of 60 frames, against the shipped kernel in the same process): the fields'
table decoded to float32 (as stored, or with each field's values contiguous) made the fits
5-12 % slower than the float16 table with its decoding table; the forest's patches walked four
at a time, or each rectangle's corners held in scalars, 2-4 % faster; the normal equations
four rows at a time, a tenth faster for themselves (a fifth of a full fit).

Each computes what the numpy code it stands for computes, in the same arithmetic but for the
order of the normal equations' sums and the 3x3 products of the surroundings checks (numpy
hands those to BLAS, which may fuse them; a last-bit difference there moves a count only at a
threshold), and the tests compare them with numpy sampling, rectangle features, numpy's
counts and brute-force sums.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from headadapt_cli.cholesky import cholesky_solve

#: float16 bit pattern → float32 value (numba has no float16 arrays on the CPU)
HALF_TO_FLOAT = np.arange(65536, dtype=np.uint16).view(np.float16).astype(np.float32)


@numba.njit(cache=True, error_model="numpy", inline="always")
def rotate_by(R: np.ndarray, wx: float, wy: float, wz: float) -> None:
    """``R ← R·exp([w]×)`` in place (Rodrigues)."""
    th2 = wx * wx + wy * wy + wz * wz
    th = math.sqrt(th2)
    if th < 1e-12:
        a, b = 1.0, 0.5
    else:
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    # E = I + a·K + b·K², K = [w]×, K² = w·wᵀ − θ²·I
    e00, e11, e22 = 1.0 + b * (wx * wx - th2), 1.0 + b * (wy * wy - th2), 1.0 + b * (wz * wz - th2)
    e01, e10 = b * wx * wy - a * wz, b * wx * wy + a * wz
    e02, e20 = b * wx * wz + a * wy, b * wx * wz - a * wy
    e12, e21 = b * wy * wz - a * wx, b * wy * wz + a * wx
    for i in range(3):
        r0, r1, r2 = R[i, 0], R[i, 1], R[i, 2]
        R[i, 0] = r0 * e00 + r1 * e10 + r2 * e20
        R[i, 1] = r0 * e01 + r1 * e11 + r2 * e21
        R[i, 2] = r0 * e02 + r1 * e12 + r2 * e22


@numba.njit(cache=True, error_model="numpy", inline="always")
def _row(JT: np.ndarray, w: np.ndarray, m: int, r: float, sig2: float, sk: float,
         Rk: np.ndarray, q: np.ndarray, g: np.ndarray, V: np.ndarray) -> None:
    """Column ``m`` of ``JT`` (7 + K, N): one point's row of the Gauss-Newton Jacobian of its
    residual ``r``; ``w[m]``: the Geman-McClure weight of ``r``."""
    n_par = JT.shape[0]
    wm = sig2 / (sig2 + r * r)
    w[m] = wm * wm
    JT[0, m] = sk * (g[1] * q[2] - g[2] * q[1])
    JT[1, m] = sk * (g[2] * q[0] - g[0] * q[2])
    JT[2, m] = sk * (g[0] * q[1] - g[1] * q[0])
    for i in range(3):
        JT[3 + i, m] = -(Rk[i, 0] * g[0] + Rk[i, 1] * g[1] + Rk[i, 2] * g[2])
    JT[6, m] = r - sk * (g[0] * q[0] + g[1] * q[1] + g[2] * q[2])
    for i in range(n_par - 7):
        JT[7 + i, m] = sk * V[i]


@numba.njit(cache=True, error_model="numpy", fastmath=True)
def _normal_equations(A: np.ndarray, b: np.ndarray, JT: np.ndarray, w: np.ndarray,
                      r: np.ndarray, n: int, wi: np.ndarray) -> None:
    """The lower triangle of ``A = WJ·Jᵀ`` and ``b = WJ·r`` over the first ``n`` points (columns
    of ``JT``, weights ``w``): each row of ``WJ`` formed once in ``wi`` (N,), each entry one
    pass over two contiguous rows; summing every point's outer product into ``A`` took 6-10
    times as long for these sums, and a weighted copy of ``JT`` beside it (stored point by
    point) made the fits take 5-12 % longer."""
    n_par = JT.shape[0]
    for i in range(n_par):
        ji = JT[i]
        for k in range(n):
            wi[k] = w[k] * ji[k]
        acc = 0.0
        for k in range(n):
            acc += wi[k] * r[k]
        b[i] = acc
        for j in range(i + 1):
            jj = JT[j]
            acc = 0.0
            for k in range(n):
                acc += wi[k] * jj[k]
            A[i, j] = acc


@numba.njit(cache=True, error_model="numpy", inline="always")
def _tally(tally: np.ndarray, r: float, ok: bool, sig2: float) -> None:
    """Add one point's residual ``r`` at the fitted pose to ``tally``: its Geman-McClure loss
    (1 outside the grid), weight, weighted squared residual, and whether it is an inlier
    (weight above 0.25)."""
    if not ok:
        tally[0] += 1.0
        return
    r2 = r * r
    tally[0] += r2 / (r2 + sig2)
    w = sig2 / (sig2 + r2)
    w *= w
    tally[1] += w
    tally[2] += w * r2
    if w > 0.25:
        tally[3] += 1.0


@numba.njit(cache=True, error_model="numpy", inline="always")
def _step(A: np.ndarray, b: np.ndarray, L: np.ndarray, delta: np.ndarray, Rk: np.ndarray,
          tk: np.ndarray, s: np.ndarray, k: int, bk: np.ndarray, damping: float, prior: float,
          lo: float, hi: float) -> None:
    """The damped step of start ``k`` from its normal equations (``A`` lower triangle, the
    shape prior added), applied to its rotation, translation, scale (within ``[lo, hi]``) and
    shape coefficients ``bk``; ``delta`` holds the step."""
    n_par, K = b.size, bk.size
    for i in range(n_par):
        A[i, i] += damping
        for j in range(i):
            A[j, i] = A[i, j]
    for i in range(K):
        A[7 + i, 7 + i] += prior
        b[7 + i] += prior * bk[i]
    cholesky_solve(A, b, L, delta)
    rotate_by(Rk, -delta[0], -delta[1], -delta[2])
    for i in range(3):
        tk[i] -= delta[3 + i]
    s[k] = min(max(s[k] * math.exp(-delta[6]), lo), hi)
    for i in range(K):
        bk[i] -= delta[7 + i]


@numba.njit(cache=True, error_model="numpy")
def fit_nearest(p: np.ndarray, R: np.ndarray, t: np.ndarray, s: np.ndarray, beta: np.ndarray,
                iterations: int, table: np.ndarray, h2f: np.ndarray, origin: np.ndarray,
                voxel: float, nmax: np.ndarray, strides: np.ndarray, sig2: float,
                damping: float, prior: float, lo: float, hi: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gauss-Newton (see :mod:`headadapt_cli.headpose.refine`) from S starts on points ``p``
    (N, 3) [m], updating ``R`` (S, 3, 3), ``t`` (S, 3), ``s`` (S,), ``beta`` (S, K) in place;
    ``table`` (voxels, fields, 4) float16 bits of every field's value and gradient. Returns
    per start the cost (mean Geman-McClure loss, 1 outside the grid), the robust RMS [m] and
    the inlier count. Each pass over the points either fills the Jacobian of a step or, once
    the steps are done, scores the start; the pose, the grid and each point's values are held
    in scalars (with the point's head-frame position, gradient and modes' values in scratch
    arrays, filled by a helper, the fits took 1.15-1.5 times as long, with the same
    results)."""
    S, N, K = R.shape[0], p.shape[0], beta.shape[1]
    n_par = 7 + K
    cost, rms = np.empty(S), np.empty(S)
    inliers = np.zeros(S, np.int64)
    tally = np.empty(4)
    JT, w_pt, res, wi = np.empty((n_par, N)), np.empty(N), np.empty(N), np.empty(N)
    A, b, L, delta = np.empty((n_par, n_par)), np.empty(n_par), np.empty((n_par, n_par)), \
        np.empty(n_par)
    o0, o1, o2 = origin[0], origin[1], origin[2]
    n0, n1, n2 = float(nmax[0]), float(nmax[1]), float(nmax[2])
    st0, st1, st2 = strides[0], strides[1], strides[2]
    for k in range(S):
        Rk, tk, bk = R[k], t[k], beta[k]
        steps, converged = 0, False
        while True:
            score = converged or steps == iterations
            sk = s[k]
            r00, r01, r02 = Rk[0, 0], Rk[0, 1], Rk[0, 2]
            r10, r11, r12 = Rk[1, 0], Rk[1, 1], Rk[1, 2]
            r20, r21, r22 = Rk[2, 0], Rk[2, 1], Rk[2, 2]
            tally[:] = 0.0
            m = 0
            for n in range(N):
                # the point into the head frame, its nearest voxel, the fields there (inlined
                # by hand: a compiled helper returning them took longer)
                dx, dy, dz = p[n, 0] - tk[0], p[n, 1] - tk[1], p[n, 2] - tk[2]
                q0 = (dx * r00 + dy * r10 + dz * r20) / sk
                q1 = (dx * r01 + dy * r11 + dz * r21) / sk
                q2 = (dx * r02 + dy * r12 + dz * r22) / sk
                f0, f1, f2 = (q0 - o0) / voxel, (q1 - o1) / voxel, (q2 - o2) / voxel
                i0, i1, i2 = np.rint(f0), np.rint(f1), np.rint(f2)
                ok = not (i0 < 0 or i0 > n0 or i1 < 0 or i1 > n1 or i2 < 0 or i2 > n2)
                r = g0 = g1 = g2 = 0.0
                if ok:
                    s0, s1, s2 = (f0 - i0) * voxel, (f1 - i1) * voxel, (f2 - i2) * voxel
                    vox = int(i0) * st0 + int(i1) * st1 + int(i2) * st2
                    g0, g1, g2 = h2f[table[vox, 0, 1]], h2f[table[vox, 0, 2]], \
                        h2f[table[vox, 0, 3]]
                    D = h2f[table[vox, 0, 0]] + s0 * g0 + s1 * g1 + s2 * g2
                    for c in range(1, K + 1):
                        gx, gy, gz = h2f[table[vox, c, 1]], h2f[table[vox, c, 2]], \
                            h2f[table[vox, c, 3]]
                        v = h2f[table[vox, c, 0]] + s0 * gx + s1 * gy + s2 * gz
                        JT[6 + c, m] = sk * v
                        wc = bk[c - 1]
                        D += wc * v
                        g0 += wc * gx
                        g1 += wc * gy
                        g2 += wc * gz
                    r = sk * D
                if score:
                    _tally(tally, r, ok, sig2)
                    continue
                if not ok:
                    continue
                w = sig2 / (sig2 + r * r)
                w *= w
                JT[0, m] = sk * (g1 * q2 - g2 * q1)
                JT[1, m] = sk * (g2 * q0 - g0 * q2)
                JT[2, m] = sk * (g0 * q1 - g1 * q0)
                JT[3, m] = -(r00 * g0 + r01 * g1 + r02 * g2)
                JT[4, m] = -(r10 * g0 + r11 * g1 + r12 * g2)
                JT[5, m] = -(r20 * g0 + r21 * g1 + r22 * g2)
                JT[6, m] = r - sk * (g0 * q0 + g1 * q1 + g2 * q2)
                w_pt[m] = w
                res[m] = r
                m += 1
            if score:
                break
            _normal_equations(A, b, JT, w_pt, res, m, wi)
            _step(A, b, L, delta, Rk, tk, s, k, bk, damping, prior, lo, hi)
            steps += 1
            big = 0.0
            for i in range(6):
                big = max(big, abs(delta[i]))
            converged = big < 1e-5
        cost[k] = tally[0] / N
        rms[k] = math.sqrt(tally[2] / max(tally[1], 1e-12))
        inliers[k] = int(tally[3])
    return cost, rms, inliers


@numba.njit(cache=True, error_model="numpy", inline="always")
def _mean_mm(s: float, count_scale: float, inv_count_scale: float, empty_mm: float) -> float:
    """Mean range [mm] of one packed rectangle sum (``empty_mm`` without a valid cell)."""
    n = math.floor(s * inv_count_scale)
    if n <= 0:
        return empty_mm
    return (s - n * count_scale) / n


@numba.njit(cache=True, error_model="numpy", inline="always")
def _rect_pair(ii: np.ndarray, W: int, H: int, rects: np.ndarray, nd: int, u: float, x0: float,
               y0: float, c: np.ndarray, count_scale: float, inv_count_scale: float,
               empty_mm: float) -> float:
    """Mean range of rectangle a minus that of rectangle b [mm] (``rects[nd, :8]`` in patch
    units, rows of :data:`~headadapt_cli.headpose.features.RECT_ROWS`) of the patch at ``x0,
    y0`` [cells] with ``u`` cells per unit, on the packed integral image ``ii`` of a ``W`` ×
    ``H`` cell grid; ``c`` (8,) scratch for the corners."""
    row = W + 1
    for j in range(8):
        v = np.floor(np.float32(rects[nd, j]) * u + (x0 if j < 4 else y0))
        iv = min(max(int(v) + (j & 1), 0), W if j < 4 else H)
        c[j] = iv * row if j >= 4 else iv
    sa = ii[c[5] + c[1]] - ii[c[5] + c[0]] - ii[c[4] + c[1]] + ii[c[4] + c[0]]
    sb = ii[c[7] + c[3]] - ii[c[7] + c[2]] - ii[c[6] + c[3]] + ii[c[6] + c[2]]
    return (_mean_mm(sa, count_scale, inv_count_scale, empty_mm)
            - _mean_mm(sb, count_scale, inv_count_scale, empty_mm))


@numba.njit(cache=True, error_model="numpy")
def rect_pair_features(ii: np.ndarray, W: int, H: int, uc: np.ndarray, vc: np.ndarray,
                       unit: np.ndarray, rect: np.ndarray, count_scale: float,
                       inv_count_scale: float, empty_mm: float) -> np.ndarray:
    """(P,) the one rectangle pair ``rect`` (1, 8) int8 at every patch (centres ``uc, vc``
    (P,) float32 [cells], ``unit`` (P,) float32): :func:`.features.rect_feature` with the
    same rectangles for all, as :func:`forest_leaves` computes a node's test."""
    out = np.empty(uc.size)
    c = np.empty(8, np.int64)
    for p in range(uc.size):
        out[p] = _rect_pair(ii, W, H, rect, 0, unit[p], uc[p], vc[p], c, count_scale,
                            inv_count_scale, empty_mm)
    return out


@numba.njit(cache=True, error_model="numpy")
def forest_leaves(ii: np.ndarray, W: int, H: int, uc: np.ndarray, vc: np.ndarray,
                  unit: np.ndarray, roots: np.ndarray, rects: np.ndarray, thr: np.ndarray,
                  left: np.ndarray, count_scale: float, inv_count_scale: float,
                  empty_mm: float) -> np.ndarray:
    """(P, T) leaf reached by each patch (centres ``uc, vc`` (P,) float32 [cells], ``unit``
    (P,) float32 cells per patch unit) in each tree of ``roots`` (T,); ``ii`` the packed
    integral image of a ``W`` × ``H`` cell grid (flat, rows of W + 1). The nodes are one
    16-byte record each (:attr:`Forest.records`), read through three views of it: ``rects``
    (nodes, 16) int8, its first 8 the rectangle rows of
    :data:`~headadapt_cli.headpose.features.RECT_ROWS`; ``thr`` (nodes, 4) float32, [:, 2]
    the threshold [mm]; ``left`` (nodes, 4) int32, [:, 3] the left child (−1 at a leaf): one
    cache line per node visited."""
    P, T = uc.size, roots.size
    out = np.empty((P, T), np.int32)
    c = np.empty(8, np.int64)
    node = np.empty(T, np.int64)
    for p in range(P):
        u, x0, y0 = unit[p], uc[p], vc[p]
        for k in range(T):
            node[k] = roots[k]
        active = T
        while active:              # the trees in lockstep: their memory reads overlap
            active = 0
            for k in range(T):
                nd = node[k]
                child = left[nd, 3]
                if child < 0:
                    continue
                active += 1
                f = _rect_pair(ii, W, H, rects, nd, u, x0, y0, c, count_scale, inv_count_scale,
                               empty_mm)
                node[k] = child + (1 if f >= thr[nd, 2] else 0)
        for k in range(T):
            out[p, k] = node[k]
    return out


@numba.njit(cache=True, error_model="numpy")
def vote_centres(pts: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """(N, 3) head centres the patches at ``pts`` (N, 3) [m] vote for: each point plus its
    leaf's ``offset`` (N, 3) [m] (float32) rotated out of the point's line-of-sight frame, as
    ``pts + los_rotate(pts, offset)`` (:func:`headadapt_cli.headpose.frames.los_rotate`) computes
    it, in the same operations (the numpy form took 0.2-0.3 ms a call on a frame's votes)."""
    N = pts.shape[0]
    out = np.empty((N, 3))
    for n in range(N):
        dx, dy, dz = pts[n, 0], pts[n, 1], pts[n, 2]
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        ax, ay, c = -(dy / norm), dx / norm, dz / norm
        vx, vy, vz = float(offset[n, 0]), float(offset[n, 1]), float(offset[n, 2])
        cx, cy, cz = ay * vz, (-ax) * vz, ax * vy - ay * vx
        ccx, ccy, ccz = ay * cz, (-ax) * cz, ax * cy - ay * cx
        k = 1.0 / (1.0 + c)
        out[n, 0] = dx + (vx + cx + k * ccx)
        out[n, 1] = dy + (vy + cy + k * ccy)
        out[n, 2] = dz + (vz + cz + k * ccz)
    return out


@numba.njit(cache=True, error_model="numpy")
def carried_counts(c: np.ndarray, axes: np.ndarray, offsets: np.ndarray, z_m: np.ndarray,
                   fx: float, fy: float, cx: float, cy: float,
                   margin: float) -> tuple[int, int, int]:
    """Of the points ``c + offsets @ axes`` (``offsets`` (N, 3) [m]), how many lie before the
    camera (z > 5 cm) and project into the cells ``z_m`` (H, W) [m] (intrinsics ``fx, fy, cx,
    cy`` [cells]), how many of those see a return, and how many a return at most ``margin``
    [m] behind them (the neck and body checks of :mod:`headadapt_cli.headpose.estimate`)."""
    H, W = z_m.shape
    n_in = n_seen = n_carried = 0
    for n in range(offsets.shape[0]):
        o0, o1, o2 = offsets[n, 0], offsets[n, 1], offsets[n, 2]
        p0 = c[0] + (o0 * axes[0, 0] + o1 * axes[1, 0] + o2 * axes[2, 0])
        p1 = c[1] + (o0 * axes[0, 1] + o1 * axes[1, 1] + o2 * axes[2, 1])
        p2 = c[2] + (o0 * axes[0, 2] + o1 * axes[1, 2] + o2 * axes[2, 2])
        if not p2 > 0.05:
            continue
        u = np.rint(p0 / p2 * fx + cx)
        v = np.rint(p1 / p2 * fy + cy)
        if u < 0 or u >= W or v < 0 or v >= H:
            continue
        n_in += 1
        z = z_m[int(v), int(u)]
        if np.isfinite(z):
            n_seen += 1
            if z <= p2 + margin:
                n_carried += 1
    return n_in, n_seen, n_carried


@numba.njit(cache=True, error_model="numpy")
def see_through_cells(z_m: np.ndarray, u0: int, u1: int, v0: int, v1: int, every: int,
                      fx: float, fy: float, cx: float, cy: float, t: np.ndarray,
                      R: np.ndarray, scale: float, table: np.ndarray, h2f: np.ndarray,
                      origin: np.ndarray, voxel: float, nmax: np.ndarray,
                      strides: np.ndarray, margin: float) -> float:
    """:func:`headadapt_cli.headpose.estimate.see_through_fraction` over the cells ``z_m``
    [m] of the box ``u0:u1:every``, ``v0:v1:every``: of the cells with a return whose ray, at
    the head centre's depth ``t[2]``, lies a centimetre inside the head (pose ``R``, ``t``,
    ``scale``; the mean shape's field ``table`` sampled at the nearest voxel as
    :meth:`HeadShapeModel.sample_nearest` does), the fraction whose return lies more than
    ``margin`` [m] behind that depth; 0 without such cells. The sampling is written out
    beside :func:`_inside`'s on purpose: this test is a centimetre inside the mean shape, in
    the arithmetic of the numpy check it replaced (the reciprocal of the voxel, the gradient
    terms summed first)."""
    zc = t[2]
    inv_voxel = 1.0 / voxel
    n_in = n_far = 0
    for v in range(v0, v1, every):
        for u in range(u0, u1, every):
            z = z_m[v, u]
            if not np.isfinite(z):
                continue
            d0, d1, d2 = (u - cx) / fx * zc - t[0], (v - cy) / fy * zc - t[1], zc - t[2]
            q0 = (d0 * R[0, 0] + d1 * R[1, 0] + d2 * R[2, 0]) / scale
            q1 = (d0 * R[0, 1] + d1 * R[1, 1] + d2 * R[2, 1]) / scale
            q2 = (d0 * R[0, 2] + d1 * R[1, 2] + d2 * R[2, 2]) / scale
            f0 = (q0 - origin[0]) * inv_voxel
            f1 = (q1 - origin[1]) * inv_voxel
            f2 = (q2 - origin[2]) * inv_voxel
            i0, i1, i2 = np.rint(f0), np.rint(f1), np.rint(f2)
            if i0 < 0 or i0 > nmax[0] or i1 < 0 or i1 > nmax[1] or i2 < 0 or i2 > nmax[2]:
                continue
            vox = int(i0) * strides[0] + int(i1) * strides[1] + int(i2) * strides[2]
            D = h2f[table[vox, 0, 0]] + ((f0 - i0) * voxel * h2f[table[vox, 0, 1]]
                                         + (f1 - i1) * voxel * h2f[table[vox, 0, 2]]
                                         + (f2 - i2) * voxel * h2f[table[vox, 0, 3]])
            if D < -0.01:
                n_in += 1
                if z > zc + margin:
                    n_far += 1
    return n_far / n_in if n_in else 0.0


@numba.njit(cache=True, error_model="numpy")
def range_cells(depth: np.ndarray, millimetres: bool, norm: np.ndarray, count_scale: float,
                max_range_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 2x2-pixel cells of a depth image (H, W) (even sizes; float [m], NaN or ≤ 0 or ≥ 65 m
    = no return, or uint16 [mm], 0 = none), in the float32 arithmetic of
    :func:`headadapt_cli.headpose.features.prepare`: the packed range integral image
    (h + 1, w + 1) (``count·count_scale + range sum [mm]`` per cell, ``norm`` (h, w) the ray
    lengths turning z-depth into range; cells farther than ``max_range_mm`` dropped), the mean
    z-depth [m] (h, w) float32 (NaN without a valid pixel) and the valid pixels per cell."""
    h, w = depth.shape[0] // 2, depth.shape[1] // 2
    ii = np.zeros((h + 1, w + 1))
    z_m = np.empty((h, w), np.float32)
    count = np.empty((h, w), np.uint8)
    scale = np.float32(1.0) if millimetres else np.float32(1000.0)
    zero, top = np.float32(0.0), np.float32(65.0)
    z = np.empty(4, np.float32)
    for i in range(h):
        for j in range(w):
            n = 0
            for k in range(4):
                d = depth[2 * i + (k >> 1), 2 * j + (k & 1)]
                if millimetres:
                    v = np.float32(d)
                    ok = d > 0
                else:
                    v = np.float32(d)
                    if not v >= zero:          # NaN or negative
                        v = zero
                    if v > top:
                        v = top
                    ok = v > zero and v < top
                    if not ok:
                        v = zero
                z[k] = v
                n += 1 if ok else 0
            zs = (np.float32(z[0] + z[2]) + np.float32(z[1] + z[3])) * scale
            r = zs * norm[i, j]
            if np.float64(r) > max_range_mm * n:
                n = 0
                r = zero
            ii[i + 1, j + 1] = n * count_scale + np.float64(np.rint(r))
            count[i, j] = n
            z_m[i, j] = np.float32(zs / (1000.0 * max(n, 1))) if n > 0 else np.float32(np.nan)
    for i in range(1, h + 1):
        for j in range(1, w + 1):
            ii[i, j] += ii[i - 1, j]
    for i in range(1, h + 1):
        for j in range(1, w + 1):
            ii[i, j] += ii[i, j - 1]
    return ii, z_m, count


@numba.njit(cache=True, error_model="numpy", inline="always")
def _inside(x0: float, x1: float, x2: float, Rk: np.ndarray, tk: np.ndarray, sk: float,
            bk: np.ndarray, table: np.ndarray, h2f: np.ndarray, origin: np.ndarray,
            voxel: float, nmax: np.ndarray, strides: np.ndarray) -> bool:
    """Whether the camera-frame point ``x`` lies inside the fitted head (pose ``Rk``, ``tk``,
    scale ``sk``, shape ``bk``): its field sampled as in :func:`fit_nearest` below zero, and
    inside the grid. The sampling is :func:`fit_nearest`'s, written out again: that kernel
    keeps it inlined by hand (through a shared inlined helper its mean-shape fits took 1.4
    times as long)."""
    dx, dy, dz = x0 - tk[0], x1 - tk[1], x2 - tk[2]
    q0 = (dx * Rk[0, 0] + dy * Rk[1, 0] + dz * Rk[2, 0]) / sk
    q1 = (dx * Rk[0, 1] + dy * Rk[1, 1] + dz * Rk[2, 1]) / sk
    q2 = (dx * Rk[0, 2] + dy * Rk[1, 2] + dz * Rk[2, 2]) / sk
    f0, f1, f2 = (q0 - origin[0]) / voxel, (q1 - origin[1]) / voxel, (q2 - origin[2]) / voxel
    i0, i1, i2 = np.rint(f0), np.rint(f1), np.rint(f2)
    if i0 < 0 or i0 > nmax[0] or i1 < 0 or i1 > nmax[1] or i2 < 0 or i2 > nmax[2]:
        return False
    s0, s1, s2 = (f0 - i0) * voxel, (f1 - i1) * voxel, (f2 - i2) * voxel
    vox = int(i0) * strides[0] + int(i1) * strides[1] + int(i2) * strides[2]
    D = h2f[table[vox, 0, 0]] + s0 * h2f[table[vox, 0, 1]] \
        + s1 * h2f[table[vox, 0, 2]] + s2 * h2f[table[vox, 0, 3]]
    for c in range(1, bk.size + 1):
        D += bk[c - 1] * (h2f[table[vox, c, 0]] + s0 * h2f[table[vox, c, 1]]
                          + s1 * h2f[table[vox, c, 2]] + s2 * h2f[table[vox, c, 3]])
    return sk * D < 0.0


@numba.njit(cache=True, error_model="numpy")
def inside_fits(x: np.ndarray, R: np.ndarray, t: np.ndarray, s: np.ndarray, beta: np.ndarray,
                table: np.ndarray, h2f: np.ndarray, origin: np.ndarray, voxel: float,
                nmax: np.ndarray, strides: np.ndarray) -> np.ndarray:
    """(S, N) whether each camera-frame point ``x[k]`` (S, N, 3) lies inside fit ``k`` (pose
    ``R``, ``t``, scale ``s``, shape ``beta``; :func:`_inside`): the point by point form of
    :func:`through_fits`, which the tests compare with numpy's sampling and with it."""
    S, N = x.shape[0], x.shape[1]
    out = np.zeros((S, N), np.bool_)
    for k in range(S):
        for n in range(N):
            out[k, n] = _inside(x[k, n, 0], x[k, n, 1], x[k, n, 2], R[k], t[k], s[k], beta[k],
                                table, h2f, origin, voxel, nmax, strides)
    return out


@numba.njit(cache=True, error_model="numpy")
def through_fits(ray: np.ndarray, z_obs: np.ndarray, margin: float, R: np.ndarray,
                 t: np.ndarray, s: np.ndarray, beta: np.ndarray, table: np.ndarray,
                 h2f: np.ndarray, origin: np.ndarray, voxel: float, nmax: np.ndarray,
                 strides: np.ndarray) -> np.ndarray:
    """(S,) for each fit ``k`` the fraction of the rays ``ray`` (M, 3, at unit z) that pass
    through it (:func:`_inside`) ``margin`` [m] or more before their observed depth
    ``z_obs`` (M,): at the observed point brought ``margin`` nearer, or at the fit's centre
    depth ``t[k, 2]`` where the surface is seen farther than that depth plus ``margin`` (the
    test at the centre's depth is made only for such rays)."""
    S, M = R.shape[0], ray.shape[0]
    out = np.zeros(S)
    for k in range(S):
        Rk, tk, sk, bk = R[k], t[k], s[k], beta[k]
        zc = tk[2]
        n = 0
        for m in range(M):
            zn = z_obs[m] - margin
            if _inside(ray[m, 0] * zn, ray[m, 1] * zn, ray[m, 2] * zn, Rk, tk, sk, bk, table,
                       h2f, origin, voxel, nmax, strides):
                n += 1
            elif z_obs[m] > zc + margin and _inside(ray[m, 0] * zc, ray[m, 1] * zc,
                                                    ray[m, 2] * zc, Rk, tk, sk, bk, table,
                                                    h2f, origin, voxel, nmax, strides):
                n += 1
        out[k] = n / M
    return out


@numba.njit(cache=True, error_model="numpy")
def _residual_trilinear(p: np.ndarray, R: np.ndarray, t: np.ndarray, s: float,
                        beta: np.ndarray, flat: np.ndarray, origin: np.ndarray, voxel: float,
                        nmax: np.ndarray, strides: np.ndarray, q: np.ndarray, g: np.ndarray,
                        V: np.ndarray, vc: np.ndarray) -> tuple[float, bool]:
    """Residual ``s·D`` of one point, sampled trilinearly
    (:meth:`HeadShapeModel.sample_trilinear`: the eight voxels around the point, the exact
    gradient; a point outside the grid gets the border's values); fills its head-frame ``q``,
    gradient ``g`` and the modes' values ``V`` (K,); whether it lies inside the grid.
    ``flat`` (voxels, ≥ 1 + K) float32 fields, ``vc`` (8,) scratch."""
    K = beta.size
    inv_s = 1.0 / s
    for j in range(3):
        q[j] = ((p[0] - t[0]) * R[0, j] + (p[1] - t[1]) * R[1, j]
                + (p[2] - t[2]) * R[2, j]) * inv_s
    ok = True
    base = 0
    a0 = a1 = a2 = 0.0
    for j in range(3):
        f = (q[j] - origin[j]) * (1.0 / voxel)
        top = float(nmax[j])
        if not (f >= 0.0 and f < top):
            ok = False
        f = min(max(f, 0.0), top - 1e-6)
        i = int(f)
        a = f - i
        if j == 0:
            a0 = a
        elif j == 1:
            a1 = a
        else:
            a2 = a
        base += i * strides[j]
    wx0, wx1, wy0, wy1, wz0, wz1 = 1.0 - a0, a0, 1.0 - a1, a1, 1.0 - a2, a2
    for c in range(K):
        V[c] = 0.0
    D = gx = gy = gz = 0.0
    for c in range(8):
        dx, dy, dz = c >> 2, (c >> 1) & 1, c & 1
        idx = base + dx * strides[0] + dy * strides[1] + dz * strides[2]
        wx = wx1 if dx else wx0
        wy = wy1 if dy else wy0
        wz = wz1 if dz else wz0
        w = wx * wy * wz
        v = np.float64(flat[idx, 0])
        for m in range(K):
            fm = np.float64(flat[idx, 1 + m])
            v += fm * beta[m]
            V[m] += w * fm
        D += w * v
        gx += (1.0 if dx else -1.0) * wy * wz * v
        gy += wx * (1.0 if dy else -1.0) * wz * v
        gz += wx * wy * (1.0 if dz else -1.0) * v
        vc[c] = v
    g[0], g[1], g[2] = gx / voxel, gy / voxel, gz / voxel
    return s * D, ok


@numba.njit(cache=True, error_model="numpy")
def fit_trilinear(p: np.ndarray, R: np.ndarray, t: np.ndarray, s: np.ndarray,
                  beta: np.ndarray, iterations: int, flat: np.ndarray, origin: np.ndarray,
                  voxel: float, nmax: np.ndarray, strides: np.ndarray, sig2: float,
                  damping: float, prior: float, lo: float, hi: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Gauss-Newton fit of :func:`headadapt_cli.headpose.refine.fit_from` sampled
    trilinearly (:func:`_residual_trilinear`), as :func:`fit_nearest` otherwise, except that
    the S starts iterate together and stop together, once every one's step is below 1e-5
    (as the numpy fit did); ``flat`` (voxels, ≥ 1 + K) float32 fields."""
    S, N, K = R.shape[0], p.shape[0], beta.shape[1]
    n_par = 7 + K
    cost, rms = np.empty(S), np.empty(S)
    inliers = np.zeros(S, np.int64)
    tally = np.empty(4)
    q, g, V, vc = np.empty(3), np.empty(3), np.empty(max(K, 1)), np.empty(8)
    JT, w_pt, res, wi = np.empty((n_par, N)), np.empty(N), np.empty(N), np.empty(N)
    A, b, L, delta = np.empty((n_par, n_par)), np.empty(n_par), np.empty((n_par, n_par)), \
        np.empty(n_par)
    for _ in range(iterations):
        big = 0.0
        for k in range(S):
            Rk, tk, bk, sk = R[k], t[k], beta[k], s[k]
            m = 0
            for n in range(N):
                r, ok = _residual_trilinear(p[n], Rk, tk, sk, bk, flat, origin, voxel, nmax,
                                            strides, q, g, V, vc)
                if not ok:
                    continue
                _row(JT, w_pt, m, r, sig2, sk, Rk, q, g, V)
                res[m] = r
                m += 1
            _normal_equations(A, b, JT, w_pt, res, m, wi)
            _step(A, b, L, delta, Rk, tk, s, k, bk, damping, prior, lo, hi)
            for i in range(6):
                big = max(big, abs(delta[i]))
        if big < 1e-5:
            break
    for k in range(S):
        tally[:] = 0.0
        for n in range(N):
            r, ok = _residual_trilinear(p[n], R[k], t[k], s[k], beta[k], flat, origin, voxel,
                                        nmax, strides, q, g, V, vc)
            _tally(tally, r, ok, sig2)
        cost[k] = tally[0] / N
        rms[k] = math.sqrt(tally[2] / max(tally[1], 1e-12))
        inliers[k] = int(tally[3])
    return cost, rms, inliers


@numba.njit(cache=True, error_model="numpy")
def mean_shift_flat(votes: np.ndarray, start: np.ndarray, r2: float, max_iter: int,
                    tol: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`headadapt_cli.headpose.meanshift.mean_shift` over ``votes`` (N, 3) float64: the
    mode (3,) and the votes within ``sqrt(r2)`` of it (N,) bool, in one pass per step."""
    N = votes.shape[0]
    c0, c1, c2 = start[0], start[1], start[2]
    for _ in range(max_iter):
        n = 0
        s0 = s1 = s2 = 0.0
        for i in range(N):
            d0, d1, d2 = votes[i, 0] - c0, votes[i, 1] - c1, votes[i, 2] - c2
            if d0 * d0 + d1 * d1 + d2 * d2 < r2:
                n += 1
                s0 += votes[i, 0]
                s1 += votes[i, 1]
                s2 += votes[i, 2]
        if n == 0:
            break
        m0, m1, m2 = s0 / n, s1 / n, s2 / n
        step = math.sqrt((m0 - c0) ** 2 + (m1 - c1) ** 2 + (m2 - c2) ** 2)
        c0, c1, c2 = m0, m1, m2
        if step < tol:
            break
    inside = np.empty(N, np.bool_)
    for i in range(N):
        d0, d1, d2 = votes[i, 0] - c0, votes[i, 1] - c1, votes[i, 2] - c2
        inside[i] = d0 * d0 + d1 * d1 + d2 * d2 < r2
    c = np.empty(3)
    c[0], c[1], c[2] = c0, c1, c2
    return c, inside
