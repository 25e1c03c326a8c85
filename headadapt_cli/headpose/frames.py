"""Rotations used by the head-pose forest: the frontal head, line-of-sight frames, rotation vectors.

The forest regresses quantities that do not depend on where the head is in the image:

- ``R_cam_frontal`` (:data:`R_FRONTAL`): a head facing the camera along its optical axis
  (head x → −z_cam, head y (the person's left) → +x_cam, head z (up) → −y_cam).
- ``R_los(d)``: the smallest rotation taking the optical axis ``+z_cam`` onto the unit direction
  ``d``. A head at ``c`` has the *line-of-sight* frontal orientation ``R_los(ĉ)·R_FRONTAL`` and the
  forest learns ``R_rel = (R_los(ĉ)·R_FRONTAL)ᵀ·R_cam_head``, as a rotation vector [rad], a
  representation without wrap-around over the range of head poses (|angle| < π).
- A patch at the 3-D point ``p`` predicts the offset to the head centre in its own line-of-sight
  frame: ``o = R_los(p̂)ᵀ (c − p)`` [m].

Angles for reports: ``yaw, pitch, roll`` [rad] with
``R_FRONTALᵀ·R_cam_head = Rz(yaw)·Ry(pitch)·Rx(roll)``
(yaw > 0 turns to the person's left, pitch > 0 looks down, roll > 0 tilts to the right shoulder).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: ``R_cam_head`` of a head facing the camera along the optical axis.
R_FRONTAL = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


def los_rotate(d: ArrayLike, v: ArrayLike, inverse: bool = False) -> Array:
    """``R_los(d̂)·v`` (or ``R_los(d̂)ᵀ·v`` with ``inverse``) for directions ``d`` and vectors
    ``v``, both ``(..., 3)`` (Rodrigues' formula about ``z × d̂``; ``d`` need not be unit)."""
    d_arr = np.asarray(d, dtype=float)
    v_arr = np.asarray(v, dtype=float)
    du = d_arr / np.linalg.norm(d_arr, axis=-1, keepdims=True)
    # axis·sin = z × d = (−d_y, d_x, 0); cos = d_z
    ax = -du[..., 1]
    ay = du[..., 0]
    if inverse:
        ax, ay = -ax, -ay
    c = du[..., 2]
    vx, vy, vz = v_arr[..., 0], v_arr[..., 1], v_arr[..., 2]
    # a × v with a = (ax, ay, 0)
    cx, cy, cz = ay * vz, -ax * vz, ax * vy - ay * vx
    # a × (a × v)
    ccx, ccy, ccz = ay * cz, -ax * cz, ax * cy - ay * cx
    k = 1.0 / (1.0 + c)
    return np.stack([vx + cx + k * ccx, vy + cy + k * ccy, vz + cz + k * ccz], axis=-1)


def los_matrix(d: ArrayLike) -> Array:
    """``R_los(d̂)`` ``(..., 3, 3)``: columns are the images of the camera axes."""
    d = np.asarray(d, dtype=float)
    # the three axes rotated in one call: row i of the result is the image of axis i
    return np.swapaxes(los_rotate(d[..., None, :], np.eye(3)), -1, -2)


def rotvec_to_matrix(r: ArrayLike) -> Array:
    """Rotation matrices ``(..., 3, 3)`` of rotation vectors ``(..., 3)`` [rad]."""
    r = np.asarray(r, dtype=float)
    th = np.linalg.norm(r, axis=-1)[..., None, None]
    K = np.zeros(r.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -r[..., 2], r[..., 1], -r[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = r[..., 2], -r[..., 1], r[..., 0]
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0, np.sin(ths) / ths)
    b = np.where(small, 0.5, (1.0 - np.cos(ths)) / ths ** 2)
    return np.eye(3) + a * K + b * (K @ K)


def matrix_to_rotvec(R: ArrayLike) -> Array:
    """Rotation vectors ``(..., 3)`` [rad] (angle in [0, π)) of rotation matrices."""
    from headadapt_cli.geometry import matrix_to_quat

    return quat_to_rotvec(matrix_to_quat(R))


def quat_to_rotvec(q: ArrayLike) -> Array:
    """Rotation vectors ``(..., 3)`` of unit quaternions ``(..., 4)`` (x, y, z, w)."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., 3:4] < 0, -q, q)
    s = np.linalg.norm(q[..., :3], axis=-1)
    th = 2.0 * np.arctan2(s, q[..., 3])
    k = np.where(s > 1e-12, th / np.where(s > 1e-12, s, 1.0), 2.0)
    return q[..., :3] * k[..., None]


def rotvec_to_quat(r: ArrayLike) -> Array:
    """Unit quaternions ``(..., 4)`` (x, y, z, w) of rotation vectors ``(..., 3)``."""
    r = np.asarray(r, dtype=float)
    th = np.linalg.norm(r, axis=-1, keepdims=True)
    k = np.where(th > 1e-12, np.sin(th / 2) / np.where(th > 1e-12, th, 1.0), 0.5)
    return np.concatenate([r * k, np.cos(th / 2)], axis=-1)


def relative_rotation(c_cam_m: ArrayLike, R_cam_head: ArrayLike) -> Array:
    """``R_rel = (R_los(ĉ)·R_FRONTAL)ᵀ·R_cam_head`` ``(..., 3, 3)`` for head centres ``c``."""
    R_f = los_matrix(c_cam_m) @ R_FRONTAL
    return np.swapaxes(R_f, -1, -2) @ np.asarray(R_cam_head, dtype=float)


def absolute_rotation(c_cam_m: ArrayLike, R_rel: ArrayLike) -> Array:
    """Inverse of :func:`relative_rotation`: ``R_cam_head = R_los(ĉ)·R_FRONTAL·R_rel``."""
    return los_matrix(c_cam_m) @ R_FRONTAL @ np.asarray(R_rel, dtype=float)


def ypr_from_matrix(R_cam_head: ArrayLike) -> Array:
    """``(yaw, pitch, roll)`` [rad] ``(..., 3)`` of head orientations (module docstring)."""
    R = R_FRONTAL.T @ np.asarray(R_cam_head, dtype=float)
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    return np.stack([yaw, pitch, roll], axis=-1)


def matrix_from_ypr(yaw: ArrayLike, pitch: ArrayLike, roll: ArrayLike) -> Array:
    """``R_cam_head = R_FRONTAL·Rz(yaw)·Ry(pitch)·Rx(roll)`` ``(..., 3, 3)``."""
    y, p, r = (np.asarray(a, dtype=float) for a in (yaw, pitch, roll))
    cy, sy, cp, sp, cr, sr = np.cos(y), np.sin(y), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    R = np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
        np.stack([-sp, cp * sr, cp * cr], -1)], -2)
    return R_FRONTAL @ R
