"""Eqs. 3–10 of the paper as METHOD.md fixes them: rigid transfer, translation factor, blend.

All poses in the robot ``base`` frame, arrays ``(..., 7)``.
"""

from __future__ import annotations

import numpy as np

from headadapt_cli.geometry import (
    join_last,
    norm_last,
    pose_inv,
    pose_mul,
    quat_slerp,
    transform_point,
)


def rigid_transfer(T_base_ee: np.ndarray, T_base_head_demo: np.ndarray,
                   T_base_head_now: np.ndarray) -> np.ndarray:
    """``T_rigid = T_base_head' · (T_base_head)⁻¹ · T_base_ee``: the demo pose, head-relative."""
    return pose_mul(T_base_head_now, head_relative(T_base_ee, T_base_head_demo))


def head_relative(T_base_ee: np.ndarray, T_base_head: np.ndarray) -> np.ndarray:
    """``T_head_ee = (T_base_head)⁻¹ · T_base_ee``: the demo pose in the head's frame."""
    return pose_mul(pose_inv(T_base_head), T_base_ee)


def translation_factor(d_m: np.ndarray, slope_per_m: float, midpoint_m: float) -> np.ndarray:
    """Eq. 8: ``TF(d) = 1 / (1 + exp(k (d − d̂)))``, 1 near the head, 0 far from it."""
    z = np.clip(slope_per_m * (np.asarray(d_m, dtype=float) - midpoint_m), -700.0, 700.0)
    return 1.0 / (1.0 + np.exp(z))


def blend(T_base_ee: np.ndarray, T_rigid: np.ndarray, tf: np.ndarray) -> np.ndarray:
    """Eqs. 9–10: ``p = p(e) + TF·(p' − p(e))``, ``R = slerp(R(e), R', TF)``."""
    tf = np.asarray(tf, dtype=float)
    p = T_base_ee[..., :3] + tf[..., None] * (T_rigid[..., :3] - T_base_ee[..., :3])
    return join_last(p, quat_slerp(T_base_ee[..., 3:], T_rigid[..., 3:], tf))


def task_distance(T_base_ee: np.ndarray, T_base_head: np.ndarray, task_point_ee_m: np.ndarray,
                  task_point_head_m: np.ndarray) -> np.ndarray:
    """Distance [m] between the tool's task point and the head's task point (for eq. 8)."""
    p_ee = transform_point(T_base_ee, task_point_ee_m)
    p_head = transform_point(T_base_head, task_point_head_m)
    return norm_last(p_ee - p_head)


def adapt_waypoint(T_base_ee: np.ndarray, T_base_head_demo: np.ndarray,
                   T_base_head_now: np.ndarray, slope_per_m: float, midpoint_m: float,
                   task_point_ee_m: np.ndarray, task_point_head_m: np.ndarray,
                   T_head_ee_demo: np.ndarray | None = None):
    """The adapted target of demo waypoints ``T_base_ee`` for the current head; returns
    (target (..., 7), TF (...), d (...) [m] measured in the demonstration). ``T_head_ee_demo``:
    :func:`head_relative` of the waypoints, if the caller has it."""
    d = task_distance(T_base_ee, T_base_head_demo, task_point_ee_m, task_point_head_m)
    tf = translation_factor(d, slope_per_m, midpoint_m)
    if T_head_ee_demo is None:
        T_head_ee_demo = head_relative(T_base_ee, T_base_head_demo)
    target = blend(T_base_ee, pose_mul(T_base_head_now, T_head_ee_demo), tf)
    return target, tf, d
