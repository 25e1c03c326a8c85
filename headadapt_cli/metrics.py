"""What is measured on an adapted run: head-relative error, speeds, IK failures, selection.

Head-relative error at the task point: the tool's task point expressed in the head frame, achieved
(FK of the output joints, relative to the head pose used at that step) against demonstrated (the
selected demonstration's ``T_head_ee`` at the same phase), in mm, and the geodesic angle between
the two ``T_head_ee`` rotations, in degrees. Where TF < 1 the difference is by design; the *task*
figures are taken where TF ≥ ``TASK_TF`` (the arm is meant to follow the head fully there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from headadapt_cli.geometry import (
    norm_last,
    pose_inv,
    pose_mul,
    rotation_distance,
    transform_point,
)

TASK_TF = 0.99
#: the task metrics are taken during the hold: TF ≥ TASK_TF and the demonstration's task
#: distance within this much (or 5 % of it, if more) of its closest approach [m]
HOLD_MARGIN_M = 0.01
SUMMARY_SCHEMA = "headadapt.summary/1"


def head_relative_error(T_base_head: np.ndarray, T_base_ee: np.ndarray, T_head_ee_demo: np.ndarray,
                        task_point_ee_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Task-point error [m] and rotation error [rad] of ``T_base_ee`` relative to the head."""
    T_head_ee = pose_mul(pose_inv(T_base_head), T_base_ee)
    p = transform_point(T_head_ee, task_point_ee_m)
    p_demo = transform_point(T_head_ee_demo, task_point_ee_m)
    return (norm_last(p - p_demo),
            rotation_distance(T_head_ee[..., 3:], T_head_ee_demo[..., 3:]))


def _f(x) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), 6)


def hold_mask(tf: np.ndarray, d_demo_m: np.ndarray) -> np.ndarray:
    """The hold, where the task metrics are taken: TF ≥ ``TASK_TF`` and the demonstration's task
    distance within ``HOLD_MARGIN_M`` (or 5 % of it, if more) of its closest approach."""
    d_min = float(np.min(d_demo_m))
    return (tf >= TASK_TF) & (d_demo_m <= d_min + max(HOLD_MARGIN_M, 0.05 * d_min))


def plan_times(plan, timed) -> np.ndarray:
    """The control-clock time [s] of each output sample (the head track's clock)."""
    j = np.minimum(timed.knot + 1, len(plan.t_s) - 1)
    return plan.t_s[timed.knot] + timed.knot_u * (plan.t_s[j] - plan.t_s[timed.knot])


@dataclass(frozen=True)
class RunSamples:
    """The plan at every output sample: head used, demonstrated ``T_head_ee`` and target (M, 7)
    (interpolated between control steps), head-relative task-point error [m] and rotation error
    [rad] (M,), head-track time ``t_track_s`` (M,) and the hold mask ``in_hold`` (M,)."""

    T_base_head: np.ndarray
    T_head_ee_demo: np.ndarray
    T_base_ee_target: np.ndarray
    error_m: np.ndarray
    error_rad: np.ndarray
    t_track_s: np.ndarray
    in_hold: np.ndarray


def run_samples(plan, timed, T_base_ee_achieved, task_point_ee_m) -> RunSamples:
    """Everything per output sample that the metrics and the trajectory table share."""
    k = timed.knot
    T_base_head, T_head_ee_demo, T_target = plan.sample(k, timed.knot_u)
    err_m, err_rad = head_relative_error(T_base_head, T_base_ee_achieved, T_head_ee_demo,
                                         task_point_ee_m)
    return RunSamples(T_base_head, T_head_ee_demo, T_target, err_m, err_rad,
                      plan_times(plan, timed), hold_mask(plan.tf[k], plan.d_m[k]))


def run_metrics(index, track, plan, timed, T_base_ee_achieved, kin, settings, samples,
                truth=None) -> dict:
    """The summary of one run (a JSON-ready dict; flat figures under ``metrics``).

    ``truth`` (a HeadTrack of the true head pose, e.g. from a simulated log) is used for the task
    metrics when given; otherwise they use the head pose the run used.
    """
    from headadapt_cli.geometry import resample_poses
    from headadapt_cli.plan import FLAG_LAGGING, FLAG_NAMES, FLAG_PHASE_HOLD, FLAG_UNREACHABLE
    from headadapt_cli.taskmetrics import task_metrics, task_samples
    from headadapt_cli.tasks import TASKS

    p = settings.params
    knot = timed.knot
    T_base_head, err_m, err_rad = samples.T_base_head, samples.error_m, samples.error_rad
    tf = plan.tf[knot]
    in_task = tf >= TASK_TF
    task_idx = np.flatnonzero(in_task)
    dt_out = np.diff(timed.t_s, prepend=timed.t_s[0])
    speed_frac = np.abs(timed.qd_rad_s) / kin.velocity_limit_rad_s
    h = np.diff(timed.t_s)[:, None]
    vel_fd = np.diff(timed.q_rad, axis=0) / h
    acc = np.diff(vel_fd, axis=0) / h[1:]
    dist_head = norm_last(T_base_ee_achieved[:, :3] - T_base_head[:, :3])
    bad = np.flatnonzero(plan.flags & FLAG_UNREACHABLE)
    first = plan.selected[:, 0]
    switches = int(np.count_nonzero(np.diff(first)))
    run_s = float(timed.t_s[-1])
    ctrl_end = float(plan.t_s[-1])
    flag_counts = {name: int(np.count_nonzero(plan.flags & bit))
                   for bit, name in FLAG_NAMES.items()}
    dt_ctrl = 1.0 / settings.control_rate_hz
    metrics = {
        "final_error_mm": _f(err_m[task_idx[-1]] * 1e3) if task_idx.size else None,
        "final_error_deg": _f(np.degrees(err_rad[task_idx[-1]])) if task_idx.size else None,
        "task_error_mm": _f(err_m[in_task].max() * 1e3) if task_idx.size else None,
        "task_error_deg": _f(np.degrees(err_rad[in_task].max())) if task_idx.size else None,
        "run_error_median_mm": _f(np.median(err_m) * 1e3),
        "run_error_max_mm": _f(err_m.max() * 1e3),
        "run_error_max_deg": _f(np.degrees(err_rad.max())),
        "task_time_s": _f(np.sum(dt_out[in_task])),
        "min_ee_head_distance_m": _f(dist_head.min()),
        "max_joint_speed_fraction": _f(speed_frac.max()),
        "max_joint_accel_fraction": _f(np.max(np.abs(acc) / kin.accel_limit_rad_s2(
            p.accel_limit_rad_s2))) if len(acc) else 0.0,
        "ik_failures": int(bad.size),
        "selection_switches": switches,
        "duration_demo_s": _f(np.mean(index.duration_s)),
        "duration_adapted_s": _f(run_s),
        "phase_hold_s": _f(np.count_nonzero(plan.flags & FLAG_PHASE_HOLD) * dt_ctrl),
        "lagging_s": _f(np.count_nonzero(plan.flags & FLAG_LAGGING) * dt_ctrl),
        "head_held_after_track_s": _f(max(0.0, ctrl_end - float(track.t_s[-1]))),
        "completed": bool(plan.completed),
    }
    if truth is not None:
        ok = truth.valid
        T_head_task = resample_poses(truth.t_s[ok], truth.T_base_head[ok], samples.t_track_s)
    else:
        T_head_task = T_base_head
    spec = TASKS.get(p.name)
    metric = spec.metric if spec is not None else None
    T_base_cam = (kin.hand_camera_poses(timed.q_rad, p.task_point_ee)
                  if metric is not None and metric.needs_hand_camera else None)
    hold = samples.in_hold
    ik_extra = (_orientation_not_held(samples.T_base_ee_target, T_base_ee_achieved,
                                      settings.rot_tol_rad)
                if kin.underactuated else {})
    samples = task_samples(metric, T_head_task, T_base_ee_achieved, T_base_cam, p)
    tm = task_metrics(p.name, samples, hold, truth is not None)
    metrics["hold_time_s"] = _f(np.sum(dt_out[hold]))
    metrics["hold_error_mm"] = _f(np.mean(err_m[hold]) * 1e3) if np.any(hold) else None
    if tm is not None:
        metrics["task_pass"] = tm["pass"]
    return {
        "schema": SUMMARY_SCHEMA,
        "metrics": metrics,
        "task_metrics": tm,
        "head_track": {"source": track.source, "duration_s": _f(track.t_s[-1]),
                       **{k: int(v) for k, v in track.counts.items()}},
        "ik": {"failures": int(bad.size),
               "times_s": [round(float(t), 3) for t in plan.t_s[bad][:50]],
               "max_pos_err_mm": _f(plan.ik_pos_err_m.max() * 1e3),
               "max_rot_err_deg": _f(np.degrees(plan.ik_rot_err_rad.max())),
               "residuals_mm": [round(float(e) * 1e3, 3) for e in plan.ik_pos_err_m[bad][:50]],
               **ik_extra},
        "joint_speed_max_fraction": {
            name: _f(f) for name, f in zip(kin.joint_names, speed_frac.max(axis=0))},
        "waypoints": {"count": int(len(plan.t_s)), "inserted": int(plan.inserted.sum()),
                      **flag_counts},
        "timing": {"stretch_s": _f(timed.stretch_s), "samples": int(len(timed.t_s))},
    }


def _orientation_not_held(T_target: np.ndarray, T_achieved: np.ndarray,
                          rot_tol_rad: float) -> dict:
    """For an arm of fewer than 6 joints (position held, orientation fitted): the largest
    rotation residual about each tool axis [deg] and the axes where it exceeds ``rot_tol_rad``."""
    from scipy.spatial.transform import Rotation

    r = (Rotation.from_quat(T_achieved[:, 3:]).inv()
         * Rotation.from_quat(T_target[:, 3:])).as_rotvec()          # tool axes
    worst = np.abs(r).max(axis=0) if len(r) else np.zeros(3)
    axes = [a for a, w in zip("xyz", worst) if w > rot_tol_rad]
    return {"orientation_held": not axes, "axes_not_held": axes,
            "max_rot_err_deg_about": {a: _f(np.degrees(w)) for a, w in zip("xyz", worst)}}
