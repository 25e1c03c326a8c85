"""SE(3) helpers on poses stored as arrays ``(..., 7)``: ``x, y, z`` [m] then ``qx, qy, qz, qw``.

A pose ``T_a_b`` is the pose of frame ``b`` expressed in frame ``a`` (it maps points in ``b`` to
``a``), so products cancel inner frames: ``T_base_head = pose_mul(T_base_cam, T_cam_head)``.
All functions broadcast over leading axes and never interpolate rotations component-wise.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


# --- the small operations over the last axis ----------------------------------------------------
# numpy's reductions and stacking over a last axis of 3 or 4 cost several times the arithmetic on
# the arrays of a control batch; these give the same floats (the same products, summed in the
# same order as ``np.add.reduce``)

def dot_last(a: Array, b: Array) -> Array:
    """``np.sum(a * b, axis=-1)``, bit for bit, for a short last axis."""
    out = a[..., 0] * b[..., 0]
    for i in range(1, a.shape[-1]):
        out += a[..., i] * b[..., i]
    return out


def norm_last(v: Array) -> Array:
    """``np.linalg.norm(v, axis=-1)``, bit for bit, for a short last axis."""
    return np.sqrt(dot_last(v, v))


def stack_last(parts: list[Array]) -> Array:
    """``np.stack(parts, axis=-1)`` of arrays that broadcast together."""
    out = np.empty(np.broadcast(*parts).shape + (len(parts),))
    for i, x in enumerate(parts):
        out[..., i] = x
    return out


def join_last(a: Array, b: Array) -> Array:
    """``np.concatenate([a, b], axis=-1)`` of arrays of the same leading shape."""
    na = a.shape[-1]
    lead = a.shape[:-1] if a.shape[:-1] == b.shape[:-1] else np.broadcast(a[..., 0],
                                                                           b[..., 0]).shape
    out = np.empty(lead + (na + b.shape[-1],))
    out[..., :na] = a
    out[..., na:] = b
    return out


# --- quaternions (x, y, z, w) -------------------------------------------------------------------

def quat_normalize(q: ArrayLike) -> Array:
    """Unit quaternions; shape ``(..., 4)``. Zero quaternions become NaN."""
    q = np.asarray(q, dtype=float)
    n = norm_last(q)[..., None]
    return np.divide(q, n, out=np.full(q.shape, np.nan), where=n > 1e-12)


def quat_mul(a: ArrayLike, b: ArrayLike) -> Array:
    """Hamilton product ``a ⊗ b`` (rotation ``b`` first, then ``a``); shape ``(..., 4)``."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return stack_last([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])


def quat_conj(q: ArrayLike) -> Array:
    """Conjugate (= inverse for unit quaternions); shape ``(..., 4)``."""
    q = np.asarray(q, dtype=float)
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_rotate(q: ArrayLike, v: ArrayLike) -> Array:
    """Rotate vectors ``v`` ``(..., 3)`` by unit quaternions ``q`` ``(..., 4)``."""
    return stack_last(_rotated(np.asarray(q, dtype=float), np.asarray(v, dtype=float)))


def _rotated(q: Array, v: Array) -> list[Array]:
    """The components of :func:`quat_rotate`: ``v + w·t + u × t``, ``t = 2 u × v`` (one array
    per component: cheaper than the same products on the rows of ``(..., 3)`` arrays)."""
    ux, uy, uz, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    tx = 2.0 * (uy * vz - uz * vy)
    ty = 2.0 * (uz * vx - ux * vz)
    tz = 2.0 * (ux * vy - uy * vx)
    return [vx + w * tx + (uy * tz - uz * ty),
            vy + w * ty + (uz * tx - ux * tz),
            vz + w * tz + (ux * ty - uy * tx)]


def quat_angle(q: ArrayLike) -> Array:
    """Geodesic rotation angle [rad] in ``[0, pi]`` of unit quaternions ``(..., 4)``."""
    q = np.asarray(q, dtype=float)
    return 2.0 * np.arctan2(norm_last(q[..., :3]), np.abs(q[..., 3]))


def rotation_distance(qa: ArrayLike, qb: ArrayLike) -> Array:
    """Geodesic angle ``θ(R(a)ᵀ R(b)) = ‖log(R(a)ᵀR(b))‖`` [rad] between unit quaternions."""
    return quat_angle(quat_mul(quat_conj(qa), qb))


def quat_slerp(q0: ArrayLike, q1: ArrayLike, t: ArrayLike) -> Array:
    """Spherical interpolation from ``q0`` (t=0) to ``q1`` (t=1) along the shorter arc."""
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    t = np.asarray(t, dtype=float)
    dot = dot_last(q0, q1)
    # q1 on q0's hemisphere: its sign folded into its weight (the same products, exactly)
    sign = np.where(dot < 0.0, -1.0, 1.0)
    theta = np.arccos(np.minimum(np.abs(dot), 1.0))
    sin_theta = np.sin(theta)
    small = sin_theta < 1e-9
    divisor = np.where(small, 1.0, sin_theta)
    with np.errstate(invalid="ignore", divide="ignore"):
        w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / divisor)
        w1 = np.where(small, t, np.sin(t * theta) / divisor) * sign
    # one array per component (the weights' products with the rows of (..., 4) arrays cost
    # several times as much)
    return quat_normalize(stack_last([w0 * q0[..., i] + w1 * q1[..., i] for i in range(4)]))


def quat_to_matrix(q: ArrayLike) -> Array:
    """Rotation matrices ``(..., 3, 3)`` from unit quaternions ``(..., 4)``."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_quat(R: ArrayLike, orthonormal: bool = False) -> Array:
    """Unit quaternions ``(..., 4)`` (``w ≥ 0``) from rotation matrices ``(..., 3, 3)``;
    ``orthonormal``: the matrices are rotations to rounding (e.g. forward kinematics'), so the
    determinant check and the orthogonalisation of others are skipped (20× faster)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=float)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3), assume_valid=orthonormal).as_quat()
    q = q.reshape(R.shape[:-2] + (4,))
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_mean(q: ArrayLike, weights: ArrayLike) -> Array:
    """Weighted mean rotation (Markley's eigenvector method) of ``q`` ``(..., n, 4)``."""
    q = np.asarray(q, dtype=float)
    w = np.asarray(weights, dtype=float)
    M = np.einsum("...n,...ni,...nj->...ij", w, q, q)
    _, vecs = np.linalg.eigh(M)
    mean = vecs[..., :, -1]
    return np.where(mean[..., 3:4] < 0, -mean, mean)


# --- poses (x, y, z, qx, qy, qz, qw) ----------------------------------------------------------

def pose_mul(T_a_b: ArrayLike, T_b_c: ArrayLike) -> Array:
    """``T_a_c = T_a_b · T_b_c``; shapes ``(..., 7)``."""
    A = np.asarray(T_a_b, dtype=float)
    B = np.asarray(T_b_c, dtype=float)
    r = _rotated(A[..., 3:], B[..., :3])
    return join_last(stack_last([A[..., i] + r[i] for i in range(3)]),
                     quat_mul(A[..., 3:], B[..., 3:]))


def transform_point(T_a_b: ArrayLike, p_b: ArrayLike) -> Array:
    """Points ``p_b`` (..., 3) given in frame ``b``, expressed in frame ``a``."""
    T = np.asarray(T_a_b, dtype=float)
    r = _rotated(T[..., 3:], np.asarray(p_b, dtype=float))
    return stack_last([T[..., i] + r[i] for i in range(3)])


def pose_inv(T_a_b: ArrayLike) -> Array:
    """``T_b_a = (T_a_b)⁻¹``; shape ``(..., 7)``."""
    A = np.asarray(T_a_b, dtype=float)
    qi = quat_conj(A[..., 3:])
    return join_last(-quat_rotate(qi, A[..., :3]), qi)


def pose_to_matrix(T: ArrayLike) -> Array:
    """Homogeneous matrices ``(..., 4, 4)`` from poses ``(..., 7)``."""
    T = np.asarray(T, dtype=float)
    M = np.zeros(T.shape[:-1] + (4, 4))
    M[..., :3, :3] = quat_to_matrix(T[..., 3:])
    M[..., :3, 3] = T[..., :3]
    M[..., 3, 3] = 1.0
    return M


def matrix_to_pose(M: ArrayLike) -> Array:
    """Poses ``(..., 7)`` from homogeneous matrices ``(..., 4, 4)``."""
    M = np.asarray(M, dtype=float)
    return np.concatenate([M[..., :3, 3], matrix_to_quat(M[..., :3, :3])], axis=-1)


def pose_interp(T0: ArrayLike, T1: ArrayLike, t: ArrayLike) -> Array:
    """Lerp of positions and slerp of rotations from ``T0`` (t=0) to ``T1`` (t=1)."""
    T0 = np.asarray(T0, dtype=float)
    T1 = np.asarray(T1, dtype=float)
    t = np.asarray(t, dtype=float)
    p = stack_last([T0[..., i] + t * (T1[..., i] - T0[..., i]) for i in range(3)])
    return join_last(p, quat_slerp(T0[..., 3:], T1[..., 3:], t))


def pose_distance(T0: ArrayLike, T1: ArrayLike) -> tuple[Array, Array]:
    """Translation [m] and geodesic rotation [rad] between poses."""
    T0 = np.asarray(T0, dtype=float)
    T1 = np.asarray(T1, dtype=float)
    return (norm_last(T1[..., :3] - T0[..., :3]),
            rotation_distance(T0[..., 3:], T1[..., 3:]))


def head_distance(h: ArrayLike, h_prime: ArrayLike, beta_m_per_rad: float) -> Array:
    """Eq. 2: ``‖p(h) − p(h')‖ + β·θ(R(h)ᵀR(h'))`` [m]."""
    dp, dr = pose_distance(h, h_prime)
    return dp + beta_m_per_rad * dr


def normalize_poses(T: ArrayLike) -> tuple[Array, int]:
    """Normalise quaternions; rows with NaN or a zero quaternion become all-NaN (missing).

    Returns the poses and how many rows had a non-unit (but usable) quaternion.
    """
    T = np.array(T, dtype=float)
    n = np.linalg.norm(T[..., 3:], axis=-1)
    bad = ~np.isfinite(T).all(axis=-1) | (n < 1e-6)
    non_unit = int(np.count_nonzero(~bad & (np.abs(n - 1.0) > 1e-6)))
    T[bad] = np.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        T[..., 3:] = T[..., 3:] / n[..., None]
    T[bad] = np.nan
    return T, non_unit


def resample_poses(t_src: ArrayLike, T_src: ArrayLike, t_dst: ArrayLike) -> Array:
    """Poses at times ``t_dst`` by lerp/slerp between the bracketing samples of ``T_src``.

    ``t_src`` must be increasing and the poses valid; times outside are held at the ends.
    """
    t_src = np.asarray(t_src, dtype=float)
    T_src = np.asarray(T_src, dtype=float)
    t_dst = np.asarray(t_dst, dtype=float)
    if len(t_src) == 1:
        return np.repeat(T_src[:1], len(t_dst), axis=0)
    i = np.clip(np.searchsorted(t_src, t_dst, side="right") - 1, 0, len(t_src) - 2)
    span = t_src[i + 1] - t_src[i]
    u = np.clip((t_dst - t_src[i]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    return pose_interp(T_src[i], T_src[i + 1], u)


def ema_filter(t_s: ArrayLike, T: ArrayLike, alpha: float, max_gap_s: float) -> Array:
    """Eq. 1 on SE(3): ``p̄ = α·p + (1−α)·p̄₋₁``, ``q̄ = slerp(q̄₋₁, q, α)``.

    ``alpha`` is the weight of the newest sample. Missing samples (NaN rows) stay NaN and leave the
    state alone; a gap between valid samples longer than ``max_gap_s`` restarts the filter at the
    next valid sample. ``q`` is taken on the hemisphere of ``q̄₋₁`` before the slerp.
    """
    t_s = np.asarray(t_s, dtype=float)
    T = np.asarray(T, dtype=float)
    out = np.full_like(T, np.nan)
    valid = np.flatnonzero(np.isfinite(T).all(axis=1))
    rows = T[valid].tolist()
    times = t_s[valid].tolist()
    filtered = []
    t_last = -math.inf
    beta = 1.0 - alpha
    # the state as scalars and the slerp written out (a sample's step is the filter's whole
    # cost): on the newest sample's hemisphere, plain weights where the two nearly agree
    p0 = p1 = p2 = a0 = a1 = a2 = a3 = 0.0
    acos, sin, sqrt = math.acos, math.sin, math.sqrt
    first = True
    for (x0, x1, x2, b0, b1, b2, b3), t in zip(rows, times):
        if first or t - t_last > max_gap_s:
            first = False
            p0, p1, p2, a0, a1, a2, a3 = x0, x1, x2, b0, b1, b2, b3
        else:
            p0, p1, p2 = alpha * x0 + beta * p0, alpha * x1 + beta * p1, alpha * x2 + beta * p2
            dot = a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3
            if dot < 0.0:
                b0, b1, b2, b3, dot = -b0, -b1, -b2, -b3, -dot
            if dot > 1.0 - 1e-12:
                w0, w1 = beta, alpha
            else:
                theta = acos(dot)
                s = sin(theta)
                w0, w1 = sin(beta * theta) / s, sin(alpha * theta) / s
            c0, c1 = w0 * a0 + w1 * b0, w0 * a1 + w1 * b1
            c2, c3 = w0 * a2 + w1 * b2, w0 * a3 + w1 * b3
            n = sqrt(c0 * c0 + c1 * c1 + c2 * c2 + c3 * c3)
            a0, a1, a2, a3 = c0 / n, c1 / n, c2 / n, c3 / n
        t_last = t
        filtered.append((p0, p1, p2, a0, a1, a2, a3))
    if filtered:
        out[valid] = filtered
    return out

