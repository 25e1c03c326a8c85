"""A serial arm as plain arrays, and its compiled forward kinematics, frame Jacobian and IK solve.

:func:`chain_from_model` reads, once per loaded model, the joints from the model's root to one
frame of a pinocchio model: each joint's placement in its parent's frame, its motion axis, whether
it slides (prismatic) or turns (revolute, continuous or not), its index in the model's velocity
vector, and the frame's placement on the last joint. The kernels below (numba, compiled on first
use and cached on disk) evaluate that chain: :func:`fk`, :func:`fk_frames` (every joint's
frame, for the person check's link placements), :func:`fk_jacobian` (the frame
Jacobian in ``LOCAL_WORLD_ALIGNED`` axes, rows ``v_x, v_y, v_z, ω_x, ω_y, ω_z``, pinocchio's
convention) and :func:`newton`, the whole damped-least-squares solve of
:mod:`headadapt_cli.kinematics` in one call.

Joint vectors are in the model's velocity order, one angle [rad] (or length [m]) per joint, also
for continuous joints (which pinocchio stores as ``cos, sin``); a continuous joint has the limits
``-inf, +inf``. Any number of joints, any axis. Joints of the model off the path to the frame have
zero Jacobian columns. The 6-D error and Jacobian rows may be weighted per axis (``weights``):
a 5-joint arm can hold the position and weight the orientation; the residuals reported and
compared with the tolerances are then the weighted ones.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from headadapt_cli.cholesky import cholesky_solve

log = logging.getLogger(__name__)

Array = NDArray[np.float64]

#: pinocchio joint type (``shortname()``) -> (motion axis in the joint frame, prismatic,
#: continuous); ``None``: the axis is the joint's own (``axis`` attribute)
_JOINT_TYPES: dict[str, tuple[tuple[float, float, float] | None, bool, bool]] = {
    "JointModelRX": ((1.0, 0.0, 0.0), False, False),
    "JointModelRY": ((0.0, 1.0, 0.0), False, False),
    "JointModelRZ": ((0.0, 0.0, 1.0), False, False),
    "JointModelRevoluteUnaligned": (None, False, False),
    "JointModelRUBX": ((1.0, 0.0, 0.0), False, True),
    "JointModelRUBY": ((0.0, 1.0, 0.0), False, True),
    "JointModelRUBZ": ((0.0, 0.0, 1.0), False, True),
    "JointModelRevoluteUnboundedUnaligned": (None, False, True),
    "JointModelPX": ((1.0, 0.0, 0.0), True, False),
    "JointModelPY": ((0.0, 1.0, 0.0), True, False),
    "JointModelPZ": ((0.0, 0.0, 1.0), True, False),
    "JointModelPrismaticUnaligned": (None, True, False),
}


@dataclass(frozen=True)
class Chain:
    """The joints from the model's root to one frame, root first.

    ``placement`` (n, 3, 4): each joint's frame in its parent joint's frame at zero motion,
    ``[R | p]`` [m]; ``axis`` (n, 3): the unit motion axis in the joint's frame; ``prismatic``
    (n,); ``column`` (n,): the joint's index in the joint vector; ``tool`` (3, 4): the frame on
    the last joint; ``n_dof``: the length of the joint vector; ``continuous`` (n_dof,).
    """

    placement: Array
    axis: Array
    prismatic: NDArray[np.bool_]
    column: NDArray[np.int64]
    tool: Array
    n_dof: int
    continuous: NDArray[np.bool_]


def _se3(M: Any) -> Array:
    out = np.empty((3, 4))
    out[:, :3] = np.asarray(M.rotation)
    out[:, 3] = np.asarray(M.translation)
    return out


def chain_from_model(model: Any, frame_id: int) -> Chain:
    """The chain of a pinocchio ``model`` from its root to frame ``frame_id``.

    Raises ValueError for a joint on the path that is not a one-axis revolute, continuous or
    prismatic joint."""
    frame = model.frames[frame_id]
    path = []
    jid = int(frame.parentJoint)
    while jid > 0:
        path.append(jid)
        jid = int(model.parents[jid])
    path.reverse()
    n = len(path)
    placement = np.empty((n, 3, 4))
    axis = np.empty((n, 3))
    prismatic = np.zeros(n, dtype=bool)
    column = np.empty(n, dtype=np.int64)
    continuous = np.zeros(int(model.nv), dtype=bool)
    for k, jid in enumerate(path):
        joint = model.joints[jid]
        kind = _JOINT_TYPES.get(joint.shortname())
        if kind is None:
            raise ValueError(f"joint {model.names[jid]} is a {joint.shortname()}, not a "
                             "revolute, continuous or prismatic joint")
        a = np.asarray(kind[0] if kind[0] is not None else joint.extract().axis, dtype=float)
        axis[k] = a / np.linalg.norm(a)
        prismatic[k] = kind[1]
        column[k] = int(model.idx_vs[jid])
        continuous[column[k]] = kind[2]
        placement[k] = _se3(model.jointPlacements[jid])
    return Chain(placement, axis, prismatic, column, _se3(frame.placement), int(model.nv),
                 continuous)


# --- kernels ------------------------------------------------------------------------------------

@numba.njit(cache=True)
def _axis_rotation(a: Array, theta: float, out: Array) -> None:
    """``out`` (3, 3) ← the rotation by ``theta`` [rad] about the unit axis ``a`` (Rodrigues)."""
    c, s = math.cos(theta), math.sin(theta)
    v = 1.0 - c
    x, y, z = a[0], a[1], a[2]
    out[0, 0] = c + x * x * v
    out[0, 1] = x * y * v - z * s
    out[0, 2] = x * z * v + y * s
    out[1, 0] = y * x * v + z * s
    out[1, 1] = c + y * y * v
    out[1, 2] = y * z * v - x * s
    out[2, 0] = z * x * v - y * s
    out[2, 1] = z * y * v + x * s
    out[2, 2] = c + z * z * v


@numba.njit(cache=True)
def _chain_fk(placement: Array, axis: Array, prismatic: NDArray[np.bool_],
              column: NDArray[np.int64], tool: Array, q: Array, R: Array, p: Array,
              w_axes: Array, p_joints: Array) -> None:
    """FK: ``R`` (3, 3), ``p`` (3,) of the frame; each joint's axis ``w_axes`` (n, 3) and origin
    ``p_joints`` (n, 3) in the root frame."""
    Rc = np.eye(3)
    pc = np.zeros(3)
    Rm = np.empty((3, 3))
    Rt = np.empty((3, 3))
    for k in range(placement.shape[0]):
        # parent ∘ placement
        for i in range(3):
            pi = pc[i]
            for j in range(3):
                pi += Rc[i, j] * placement[k, j, 3]
            p[i] = pi
            for j in range(3):
                Rt[i, j] = (Rc[i, 0] * placement[k, 0, j] + Rc[i, 1] * placement[k, 1, j]
                            + Rc[i, 2] * placement[k, 2, j])
        for i in range(3):
            w_axes[k, i] = Rt[i, 0] * axis[k, 0] + Rt[i, 1] * axis[k, 1] + Rt[i, 2] * axis[k, 2]
        qk = q[column[k]]
        if prismatic[k]:
            for i in range(3):
                pc[i] = p[i] + w_axes[k, i] * qk
                for j in range(3):
                    Rc[i, j] = Rt[i, j]
        else:
            _axis_rotation(axis[k], qk, Rm)
            for i in range(3):
                pc[i] = p[i]
                for j in range(3):
                    Rc[i, j] = Rt[i, 0] * Rm[0, j] + Rt[i, 1] * Rm[1, j] + Rt[i, 2] * Rm[2, j]
        for i in range(3):
            p_joints[k, i] = pc[i]
    for i in range(3):
        pi = pc[i]
        for j in range(3):
            pi += Rc[i, j] * tool[j, 3]
        p[i] = pi
        for j in range(3):
            R[i, j] = Rc[i, 0] * tool[0, j] + Rc[i, 1] * tool[1, j] + Rc[i, 2] * tool[2, j]


@numba.njit(cache=True)
def _chain_jacobian(prismatic: NDArray[np.bool_], column: NDArray[np.int64], p: Array,
                    w_axes: Array, p_joints: Array, J: Array) -> None:
    """``J`` (6, n_dof) ← the frame Jacobian at the frame origin ``p``, LOCAL_WORLD_ALIGNED."""
    J[:, :] = 0.0
    for k in range(w_axes.shape[0]):
        c = column[k]
        wx, wy, wz = w_axes[k, 0], w_axes[k, 1], w_axes[k, 2]
        if prismatic[k]:
            J[0, c] = wx
            J[1, c] = wy
            J[2, c] = wz
        else:
            rx, ry, rz = p[0] - p_joints[k, 0], p[1] - p_joints[k, 1], p[2] - p_joints[k, 2]
            J[0, c] = wy * rz - wz * ry
            J[1, c] = wz * rx - wx * rz
            J[2, c] = wx * ry - wy * rx
            J[3, c] = wx
            J[4, c] = wy
            J[5, c] = wz


@numba.njit(cache=True)
def fk(placement: Array, axis: Array, prismatic: NDArray[np.bool_], column: NDArray[np.int64],
       tool: Array, Q: Array) -> tuple[Array, Array]:
    """The frame's rotations (N, 3, 3) and positions (N, 3) at joints ``Q`` (N, n_dof)."""
    n = placement.shape[0]
    R = np.empty((Q.shape[0], 3, 3))
    p = np.empty((Q.shape[0], 3))
    w_axes = np.empty((n, 3))
    p_joints = np.empty((n, 3))
    for i in range(Q.shape[0]):
        _chain_fk(placement, axis, prismatic, column, tool, Q[i], R[i], p[i], w_axes, p_joints)
    return R, p


@numba.njit(cache=True)
def fk_jacobian(placement: Array, axis: Array, prismatic: NDArray[np.bool_],
                column: NDArray[np.int64], tool: Array, Q: Array
                ) -> tuple[Array, Array, Array]:
    """As :func:`fk`, with the frame Jacobians (N, 6, n_dof) in LOCAL_WORLD_ALIGNED axes."""
    n = placement.shape[0]
    R = np.empty((Q.shape[0], 3, 3))
    p = np.empty((Q.shape[0], 3))
    J = np.empty((Q.shape[0], 6, Q.shape[1]))
    w_axes = np.empty((n, 3))
    p_joints = np.empty((n, 3))
    for i in range(Q.shape[0]):
        _chain_fk(placement, axis, prismatic, column, tool, Q[i], R[i], p[i], w_axes, p_joints)
        _chain_jacobian(prismatic, column, p[i], w_axes, p_joints, J[i])
    return R, p, J


@numba.njit(cache=True)
def fk_frames(placement: Array, axis: Array, prismatic: NDArray[np.bool_],
              column: NDArray[np.int64], root: Array, Q: Array) -> Array:
    """Every joint's frame after its motion, ``[R | p]`` (N, n, 3, 4), at joints ``Q``
    (N, n_dof), in the frame where the chain's root is at ``root`` (3, 4) (the identity's first
    three rows: the root frame itself). The same products as :func:`fk`, kept per joint."""
    n = placement.shape[0]
    out = np.empty((Q.shape[0], n, 3, 4))
    Rc = np.empty((3, 3))
    pc = np.empty(3)
    Rt = np.empty((3, 3))
    Rm = np.empty((3, 3))
    for m in range(Q.shape[0]):
        for i in range(3):
            pc[i] = root[i, 3]
            for j in range(3):
                Rc[i, j] = root[i, j]
        for k in range(n):
            for i in range(3):
                pi = pc[i]
                for j in range(3):
                    pi += Rc[i, j] * placement[k, j, 3]
                out[m, k, i, 3] = pi
                for j in range(3):
                    Rt[i, j] = (Rc[i, 0] * placement[k, 0, j] + Rc[i, 1] * placement[k, 1, j]
                                + Rc[i, 2] * placement[k, 2, j])
            qk = Q[m, column[k]]
            if prismatic[k]:
                for i in range(3):
                    out[m, k, i, 3] += (Rt[i, 0] * axis[k, 0] + Rt[i, 1] * axis[k, 1]
                                        + Rt[i, 2] * axis[k, 2]) * qk
                    for j in range(3):
                        Rc[i, j] = Rt[i, j]
            else:
                _axis_rotation(axis[k], qk, Rm)
                for i in range(3):
                    for j in range(3):
                        Rc[i, j] = Rt[i, 0] * Rm[0, j] + Rt[i, 1] * Rm[1, j] + Rt[i, 2] * Rm[2, j]
            for i in range(3):
                pc[i] = out[m, k, i, 3]
                for j in range(3):
                    out[m, k, i, j] = Rc[i, j]
    return out


@numba.njit(cache=True)
def log3(R: Array, out: Array) -> None:
    """``out`` (3,) ← the rotation vector [rad] of the rotation ``R`` (3, 3), angle in [0, π]."""
    vx = 0.5 * (R[2, 1] - R[1, 2])
    vy = 0.5 * (R[0, 2] - R[2, 0])
    vz = 0.5 * (R[1, 0] - R[0, 1])
    s = math.sqrt(vx * vx + vy * vy + vz * vz)          # sin θ
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)       # cos θ
    theta = math.atan2(s, c)
    if c > -0.9:
        # θ / sin θ, by its series where sin θ vanishes with θ
        f = 1.0 + theta * theta / 6.0 if s < 1e-6 else theta / s
        out[0], out[1], out[2] = f * vx, f * vy, f * vz
        return
    # near π: the axis from the symmetric part, (R + Rᵀ)/2 − cos θ I = (1 − cos θ) a aᵀ, its sign
    # from the antisymmetric part (sin θ a)
    k = 0
    if R[1, 1] > R[k, k]:
        k = 1
    if R[2, 2] > R[k, k]:
        k = 2
    d = 1.0 - c
    akk = math.sqrt(max((R[k, k] - c) / d, 0.0))
    a = np.empty(3)
    for i in range(3):
        a[i] = akk if i == k else 0.5 * (R[i, k] + R[k, i]) / (d * akk)
    if a[0] * vx + a[1] * vy + a[2] * vz < 0.0:
        a = -a
    out[0], out[1], out[2] = theta * a[0], theta * a[1], theta * a[2]


@numba.njit(cache=True)
def _jjt(J: Array, free: NDArray[np.bool_], lam: float, A: Array) -> None:
    """``A`` ← ``J_f J_fᵀ + λ I`` over the columns where ``free``."""
    for i in range(6):
        for j in range(i + 1):
            v = 0.0
            for c in range(J.shape[1]):
                if free[c]:
                    v += J[i, c] * J[j, c]
            A[i, j] = v
            A[j, i] = v
        A[i, i] += lam


@numba.njit(cache=True)
def _clamp_step(q: Array, qn: Array, J: Array, e: Array, z: Array, has_z: bool, lam: float,
                lo: Array, hi: Array, A: Array, L: Array) -> None:
    """Keep a step inside the limits (``qn`` in place): fix the joints that would leave them at
    the limit and re-solve the pose correction (and posture pull) with the remaining joints."""
    n = q.shape[0]
    free = np.ones(n, dtype=np.bool_)
    dq = np.empty(n)
    r = np.empty(6)
    x = np.empty(6)
    for _ in range(3):
        out = False
        for j in range(n):
            if qn[j] < lo[j] or qn[j] > hi[j]:
                out = True
                free[j] = False
        if not out:
            return
        any_free = False
        for j in range(n):
            dq[j] = min(max(qn[j], lo[j]), hi[j]) - q[j]
            any_free |= free[j]
        if not any_free:
            for j in range(n):
                qn[j] = q[j] + dq[j]
            return
        for i in range(6):
            v = e[i]
            for j in range(n):
                if free[j]:
                    if has_z:
                        v -= J[i, j] * z[j]
                else:
                    v -= J[i, j] * dq[j]
            r[i] = v
        _jjt(J, free, lam, A)
        cholesky_solve(A, r, L, x)
        for j in range(n):
            if free[j]:
                v = z[j] if has_z else 0.0
                for i in range(6):
                    v += J[i, j] * x[i]
                dq[j] = v
        for j in range(n):
            qn[j] = q[j] + dq[j]
    for j in range(n):
        qn[j] = min(max(qn[j], lo[j]), hi[j])


@numba.njit(cache=True)
def newton(placement: Array, axis: Array, prismatic: NDArray[np.bool_],
           column: NDArray[np.int64], tool: Array, lo: Array, hi: Array, weights: Array,
           constants: Array, q0: Array, p_des: Array, R_des: Array, posture: Array,
           has_posture: bool, max_iter: int, pos_tol: float, rot_tol: float,
           posture_step: float, avoid_limits: bool) -> tuple[Array, float, float, int]:
    """The damped-least-squares solve of :meth:`headadapt_cli.kinematics.ArmKinematics._newton`
    from ``q0`` (within the limits) to ``p_des`` (3,), ``R_des`` (3, 3) in the root frame.

    ``constants``: see :func:`solver_constants`. Returns the configuration, its position [m] /
    rotation [rad] residual and the steps taken."""
    fine_pos, fine_rot, step_done, max_step = constants[0], constants[1], constants[2], constants[3]
    damping_floor, damping_gain, posture_gain = constants[4], constants[5], constants[6]
    rot_weight, posture_damping = constants[7], constants[8]
    limit_margin, limit_gain = constants[9], constants[10]
    n = q0.shape[0]
    nj = placement.shape[0]
    R = np.empty((3, 3))
    p = np.empty(3)
    w_axes = np.empty((nj, 3))
    p_joints = np.empty((nj, 3))
    J = np.empty((6, n))
    Rerr = np.empty((3, 3))
    e = np.empty(6)
    A = np.empty((6, 6))
    L = np.zeros((6, 6))
    x = np.empty(6)
    Jz = np.empty(6)
    z = np.zeros(n)
    dq = np.empty(n)
    qn = np.empty(n)
    all_free = np.ones(n, dtype=np.bool_)
    bounded = np.empty(n, dtype=np.bool_)
    mid = np.empty(n)
    zone = np.empty(n)
    margin = np.empty(n)
    for j in range(n):
        bounded[j] = math.isfinite(lo[j]) and math.isfinite(hi[j])
        if bounded[j]:
            mid[j] = 0.5 * (lo[j] + hi[j])
            margin[j] = limit_margin * (hi[j] - lo[j])
            zone[j] = 0.5 * (hi[j] - lo[j]) - margin[j]
    q = q0.copy()
    budget = posture_step
    fine_p2, fine_r2 = fine_pos * fine_pos, fine_rot * fine_rot
    tol_p2, tol_r2 = pos_tol * pos_tol, rot_tol * rot_tol
    w2 = rot_weight * rot_weight
    best_q = q.copy()
    best_p2, best_r2, best_cost = math.inf, math.inf, math.inf
    fine_q = q.copy()
    have_fine = False
    fine_p2_, fine_r2_ = 0.0, 0.0
    prev_cost = math.inf
    stalled = 0
    it = 0
    while True:
        _chain_fk(placement, axis, prismatic, column, tool, q, R, p, w_axes, p_joints)
        _chain_jacobian(prismatic, column, p, w_axes, p_joints, J)
        for i in range(3):
            e[i] = p_des[i] - p[i]
            for j in range(3):
                Rerr[i, j] = (R_des[i, 0] * R[j, 0] + R_des[i, 1] * R[j, 1]
                              + R_des[i, 2] * R[j, 2])
        log3(Rerr, e[3:])
        for i in range(6):
            e[i] *= weights[i]
            for j in range(n):
                J[i, j] *= weights[i]
        ep2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        er2 = e[3] * e[3] + e[4] * e[4] + e[5] * e[5]
        fine = ep2 < fine_p2 and er2 < fine_r2
        cost = ep2 + w2 * er2
        if fine:
            fine_q[:] = q
            have_fine = True
            fine_p2_, fine_r2_ = ep2, er2
        if cost < best_cost:
            best_q[:] = q
            best_p2, best_r2, best_cost = ep2, er2, cost
        # stalled: steps that no longer reduce the error (the posture may trade some)
        stalled = 0 if cost < 0.998 * prev_cost else stalled + 1
        prev_cost = cost
        if it >= max_iter:
            break
        if not fine and stalled >= (3 if (ep2 <= tol_p2 and er2 <= tol_r2) else 12):
            if budget <= 0.0 or ep2 > tol_p2 or er2 > tol_r2:
                break
            budget, stalled = 0.0, 0     # posture and pose disagree: polish the pose alone
        lam = damping_floor + damping_gain * (ep2 + w2 * er2)
        _jjt(J, all_free, lam, A)
        has_z = False
        if has_posture and budget > 0.0:
            for j in range(n):
                z[j] = posture_gain * (posture[j] - q[j])
            has_z = True
        if avoid_limits and budget > 0.0:
            pushed = False
            for j in range(n):
                if bounded[j] and abs(q[j] - mid[j]) - zone[j] > 0.0:
                    pushed = True
            if pushed:
                if not has_z:
                    z[:] = 0.0
                    has_z = True
                for j in range(n):
                    if bounded[j]:
                        u = q[j] - mid[j]
                        outer = abs(u) - zone[j]
                        if outer > 0.0:
                            z[j] += -limit_gain * math.copysign(1.0, u) * outer / margin[j]
        # the pose correction Jᵀ (J Jᵀ + λ I)⁻¹ e
        cholesky_solve(A, e, L, x)
        for j in range(n):
            v = 0.0
            for i in range(6):
                v += J[i, j] * x[i]
            dq[j] = v
        if has_z:
            # The posture moves q in the null space of J, and also along directions that J
            # barely sees (near a singularity the posture picks the branch), through a stiffer
            # damping than the pose correction's.
            lam_p = lam if lam > posture_damping else posture_damping
            if lam_p != lam:
                for i in range(6):
                    A[i, i] += lam_p - lam
            for i in range(6):
                v = 0.0
                for j in range(n):
                    v += J[i, j] * z[j]
                Jz[i] = v
            cholesky_solve(A, Jz, L, x)
            zmax = 0.0
            for j in range(n):
                v = z[j]
                for i in range(6):
                    v -= J[i, j] * x[i]
                z[j] = v
                zmax = max(zmax, abs(v))
            if zmax > budget:
                for j in range(n):
                    z[j] *= budget / zmax
                zmax = budget
            budget -= zmax
            for j in range(n):
                dq[j] += z[j]
        step = 0.0
        for j in range(n):
            step = max(step, abs(dq[j]))
        if step > max_step:
            for j in range(n):
                dq[j] *= max_step / step
        outside = False
        for j in range(n):
            qn[j] = q[j] + dq[j]
            if qn[j] < lo[j] or qn[j] > hi[j]:
                outside = True
        if outside:
            _clamp_step(q, qn, J, e, z, has_z, lam, lo, hi, A, L)
            step = 0.0
            for j in range(n):
                step = max(step, abs(qn[j] - q[j]))
        if fine and step < step_done:
            break
        q[:] = qn
        it += 1
    if have_fine:
        return fine_q, math.sqrt(fine_p2_), math.sqrt(fine_r2_), it
    return best_q, math.sqrt(best_p2), math.sqrt(best_r2), it


@numba.njit(cache=True, inline="always")   # compiled into solve_chained, its one caller
def solve_pose(placement: Array, axis: Array, prismatic: NDArray[np.bool_],
               column: NDArray[np.int64], tool: Array, lo: Array, hi: Array, weights: Array,
               constants: Array, T_base_target: Array, R_root_base: Array, p_root_base: Array,
               q_seed: Array, posture: Array, has_posture: bool, max_iter: int, pos_tol: float,
               rot_tol: float, posture_step: float, avoid_limits: bool
               ) -> tuple[Array, float, float, int, bool]:
    """:func:`newton` to a pose ``T_base_target`` (7,) (``x, y, z, qx, qy, qz, qw``, the
    quaternion normalised here) in a base frame placed at ``R_root_base``, ``p_root_base`` in
    the root frame, from ``q_seed`` clipped into the limits, pulled toward ``posture`` clipped
    into the limits (none if it is not finite).

    The last value is ``False`` (and nothing solved) when the pose or the seed is not finite or
    the quaternion is zero."""
    n = q_seed.shape[0]
    for i in range(7):
        if not math.isfinite(T_base_target[i]):
            return q_seed.copy(), math.inf, math.inf, 0, False
    x, y, z, w = T_base_target[3], T_base_target[4], T_base_target[5], T_base_target[6]
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if norm < 1e-12:
        return q_seed.copy(), math.inf, math.inf, 0, False
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    R[1, 0], R[1, 1], R[1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    R[2, 0], R[2, 1], R[2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    R_des = R_root_base @ R
    p_des = R_root_base @ T_base_target[:3] + p_root_base
    q0 = np.empty(n)
    for j in range(n):
        if not math.isfinite(q_seed[j]):
            return q_seed.copy(), math.inf, math.inf, 0, False
        q0[j] = min(max(q_seed[j], lo[j]), hi[j])
    pull = np.empty(n)
    if has_posture:
        for j in range(n):
            if not math.isfinite(posture[j]):
                has_posture = False
            pull[j] = min(max(posture[j], lo[j]), hi[j])
    q, pe, re, it = newton(placement, axis, prismatic, column, tool, lo, hi, weights, constants,
                           q0, p_des, R_des, pull, has_posture, max_iter, pos_tol, rot_tol,
                           posture_step, avoid_limits)
    return q, pe, re, it, True



@numba.njit(cache=True)
def solve_chained(placement: Array, axis: Array, prismatic: NDArray[np.bool_],
                  column: NDArray[np.int64], tool: Array, lo: Array, hi: Array, weights: Array,
                  constants: Array, T_base_target: Array, R_root_base: Array, p_root_base: Array,
                  q_seed: Array, posture: Array, max_iter: int, pos_tol: float, rot_tol: float,
                  posture_step: float, avoid_limits: bool
                  ) -> tuple[Array, Array, Array, NDArray[np.int64], int]:
    """:func:`solve_pose` of each of ``T_base_target`` (B, 7) in turn, each from the previous
    one's solution (the first from ``q_seed``), pulled toward its row of ``posture`` (B, n): the
    joints (B, n), residuals and iterations (B,), and how many were solved (B, or the row of
    the first that was not finite: nothing solved from it on)."""
    B, n = T_base_target.shape[0], q_seed.shape[0]
    Q = np.empty((B, n))
    pe = np.empty(B)
    re = np.empty(B)
    it = np.zeros(B, dtype=np.int64)
    q = q_seed
    # bool(True), not the literal True: newton is typed with a plain bool, the variant the direct
    # call (ChainSolver.newton) compiles, rather than a second full compile of its own
    for b in range(B):
        q, pe[b], re[b], it[b], valid = solve_pose(
            placement, axis, prismatic, column, tool, lo, hi, weights, constants,
            T_base_target[b], R_root_base, p_root_base, q, posture[b], bool(True),  # noqa: UP018
            max_iter, pos_tol, rot_tol, posture_step, avoid_limits)
        if not valid:
            return Q, pe, re, it, b
        Q[b] = q
    return Q, pe, re, it, B

def solver_constants(*, fine_pos_m: float, fine_rot_rad: float, step_done_rad: float,
                     max_step_rad: float, damping_floor: float, damping_gain: float,
                     posture_gain: float, rot_weight_m_per_rad: float, posture_damping: float,
                     limit_margin: float, limit_gain: float) -> Array:
    """The constants of :func:`newton` as the one array it takes (named here, in its order)."""
    return np.array([fine_pos_m, fine_rot_rad, step_done_rad, max_step_rad, damping_floor,
                     damping_gain, posture_gain, rot_weight_m_per_rad, posture_damping,
                     limit_margin, limit_gain], dtype=float)


# --- the solver of one chain --------------------------------------------------------------------

@contextmanager
def _compile_notice() -> Iterator[None]:
    """Log one line when numba compiles (not when it loads a cached compilation)."""
    from numba.core import event

    class Notice(event.Listener):
        said = False

        def on_start(self, ev: Any) -> None:
            if not self.said:
                self.said = True
                log.warning("compiling the kinematics solver (once; cached for later runs) ...")

        def on_end(self, ev: Any) -> None:
            pass

    with event.install_listener("numba:compile", Notice()):
        yield


class ChainSolver:
    """FK, Jacobian and the compiled IK solve of one :class:`Chain` with joint limits
    ``lower``/``upper`` (n_dof,) (``-inf``/``inf`` for a continuous joint), the solver
    ``constants`` (:func:`solver_constants`) and per-axis error ``weights`` (6,) (default 1)."""

    _warm = False

    def __init__(self, chain: Chain, lower: Array, upper: Array, constants: Array,
                 weights: Array | None = None) -> None:
        self.chain = chain
        self._geometry = (chain.placement, chain.axis, chain.prismatic, chain.column, chain.tool)
        self._lo = np.ascontiguousarray(lower, dtype=float)
        self._hi = np.ascontiguousarray(upper, dtype=float)
        self._weights = np.ones(6) if weights is None else np.asarray(weights, dtype=float)
        self._constants = np.asarray(constants, dtype=float)
        self._no_posture = np.zeros(chain.n_dof)
        if not ChainSolver._warm:
            # the solves (FK and Jacobian alone, used by tests, compile when first called)
            with _compile_notice():
                self.newton(np.clip(np.zeros(chain.n_dof), self._lo, self._hi), np.zeros(3),
                            np.eye(3), None, 1, 1e-3, 1e-2, 0.0, True)
                self.solve_pose(np.array([0.0, 0, 0, 0, 0, 0, 1]), np.eye(3), np.zeros(3),
                                np.zeros(chain.n_dof), None, 1, 1e-3, 1e-2, 0.0, False)
            ChainSolver._warm = True

    def fk(self, Q: Array) -> tuple[Array, Array]:
        """The frame's rotations (N, 3, 3) and positions (N, 3) in the root frame at ``Q``."""
        return fk(*self._geometry, np.ascontiguousarray(Q, dtype=float))

    def fk_jacobian(self, Q: Array) -> tuple[Array, Array, Array]:
        """As :meth:`fk`, with the frame Jacobians (N, 6, n_dof), LOCAL_WORLD_ALIGNED."""
        return fk_jacobian(*self._geometry, np.ascontiguousarray(Q, dtype=float))

    def solve_pose(self, T_base_target: Array, R_root_base: Array, p_root_base: Array,
                   q_seed: Array, posture: Array | None, max_iter: int, pos_tol: float,
                   rot_tol: float, posture_step: float, avoid_limits: bool
                   ) -> tuple[Array, float, float, int, bool]:
        """:func:`solve_pose` on this chain (``posture`` ``None``: no pull), through
        :func:`solve_chained` of the one target (one compiled entry for both)."""
        no_pull = np.full(self.chain.n_dof, np.nan)   # not finite: no pull
        Q, pe, re, it, solved = self.solve_chained(
            np.reshape(T_base_target, (1, 7)), R_root_base, p_root_base, q_seed,
            (no_pull if posture is None else posture)[None], max_iter, pos_tol, rot_tol,
            posture_step, avoid_limits)
        if not solved:
            return np.array(q_seed, dtype=float), math.inf, math.inf, 0, False
        return Q[0], float(pe[0]), float(re[0]), int(it[0]), True

    def solve_chained(self, T_base_target: Array, R_root_base: Array, p_root_base: Array,
                      q_seed: Array, posture: Array, max_iter: int, pos_tol: float,
                      rot_tol: float, posture_step: float, avoid_limits: bool
                      ) -> tuple[Array, Array, Array, NDArray[np.int64], int]:
        """:func:`solve_chained` on this chain (writable C-ordered copies: one compiled
        variant)."""
        def c(a: Array) -> Array:
            return np.array(a, dtype=float, order="C")

        return solve_chained(*self._geometry, self._lo, self._hi, self._weights,
                             self._constants, c(T_base_target), c(R_root_base), c(p_root_base),
                             c(q_seed), c(posture), int(max_iter), float(pos_tol),
                             float(rot_tol), float(posture_step), bool(avoid_limits))

    def newton(self, q: Array, p_des: Array, R_des: Array, posture: Array | None,
               max_iter: int, pos_tol: float, rot_tol: float, posture_step: float,
               avoid_limits: bool) -> tuple[Array, float, float, int]:
        """:func:`newton` on this chain (``posture`` ``None``: no pull)."""
        placement, axis, prismatic, column, tool = self._geometry
        return newton(placement, axis, prismatic, column, tool, self._lo, self._hi,
                      self._weights, self._constants, q, p_des, R_des,
                      self._no_posture if posture is None else posture, posture is not None,
                      int(max_iter), float(pos_tol), float(rot_tol), float(posture_step),
                      bool(avoid_limits))
