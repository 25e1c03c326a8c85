"""Task metrics of the paper's three tasks, measured during the hold (TF ≥ 0.99 and the
demonstration within 1 cm of its closest approach to the head).

Each is computed against a head pose — the ground truth when the caller has one (a simulated
log), otherwise the head pose the run used — and uses the task points of the task parameters
(``task_point_head_m``: eyes, face or mouth in the head frame; ``task_point_ee_m``: book centre,
camera or bottle mouth in the tool frame).

- ``video``: offset of the face centre from the wrist-camera image centre [px, % of width],
  through the ``<side>_hand_camera_link`` frame (z optical axis, x right, y down) and
  :data:`HAND_CAMERA`; target ≤ 5 % of the width.
- ``book``: distance from the eyes to the book centre [m], target 0.35 ± 0.05 m, and the angle
  between the book's normal (tool z, toward the reader) and the reversed gaze axis (−x of the
  head) [deg], target ≤ 10°.
- ``bottle``: distance from the bottle's mouth to the person's mouth [m], target ≤ 0.02 m.

A metric passes when at least ``PASS_FRACTION`` (95 %) of the task's samples meet its target: a
tracker that loses the head for longer than the filter's gap restarts the filter, and the arm
needs a moment to catch up with the new estimate; the largest value is reported beside it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from headadapt_cli.geometry import pose_inv, pose_mul, quat_rotate
from headadapt_cli.sim.kinect import CameraModel

#: Baxter's hand camera at its default 640x400 mode (about 405 px focal length).
HAND_CAMERA = CameraModel(640, 400, 405.0, 405.0, 320.0, 200.0)


def _point(T: np.ndarray, p_local: np.ndarray) -> np.ndarray:
    return T[..., :3] + quat_rotate(T[..., 3:], p_local)


PASS_FRACTION = 0.95


def _summary(values: np.ndarray, ok: np.ndarray, unit: str, target: str) -> dict:
    within = float(np.mean(ok))
    return {"unit": unit, "target": target, "mean": round(float(np.mean(values)), 4),
            "p95": round(float(np.percentile(values, 95)), 4),
            "max": round(float(np.max(values)), 4), "min": round(float(np.min(values)), 4),
            "within_target": round(within, 4), "pass": within >= PASS_FRACTION}


def video_metrics(T_base_head, T_base_ee, T_base_cam, params) -> dict:
    p_face = _point(pose_mul(pose_inv(T_base_cam), T_base_head), params.task_point_head)
    z = p_face[:, 2]
    cam = HAND_CAMERA
    with np.errstate(divide="ignore", invalid="ignore"):
        u = cam.fx * p_face[:, 0] / z + cam.cx
        v = cam.fy * p_face[:, 1] / z + cam.cy
    offset_px = np.where(z > 0, np.hypot(u - cam.cx, v - cam.cy), np.inf)
    pct = 100.0 * offset_px / cam.width
    return {"face_offset_pct_width": _summary(pct, pct <= 5.0, "% of width", "<= 5"),
            "face_offset_px": _summary(offset_px, pct <= 5.0, "px", f"<= {0.05 * cam.width:g}")}


def book_metrics(T_base_head, T_base_ee, T_base_cam, params) -> dict:
    eyes = _point(T_base_head, params.task_point_head)
    centre = _point(T_base_ee, params.task_point_ee)
    dist = np.linalg.norm(centre - eyes, axis=1)
    normal = quat_rotate(T_base_ee[:, 3:], np.array([0.0, 0.0, 1.0]))
    gaze = quat_rotate(T_base_head[:, 3:], np.array([1.0, 0.0, 0.0]))
    angle = np.degrees(np.arccos(np.clip(np.sum(-normal * gaze, axis=1), -1.0, 1.0)))
    return {"eyes_to_book_m": _summary(dist, np.abs(dist - 0.35) <= 0.05, "m", "0.35 ± 0.05"),
            "book_gaze_angle_deg": _summary(angle, angle <= 10.0, "deg", "<= 10")}


def bottle_metrics(T_base_head, T_base_ee, T_base_cam, params) -> dict:
    mouth = _point(T_base_head, params.task_point_head)
    tip = _point(T_base_ee, params.task_point_ee)
    dist = np.linalg.norm(tip - mouth, axis=1)
    return {"bottle_to_mouth_m": _summary(dist, dist <= 0.02, "m", "<= 0.02")}


TASK_METRICS: dict[str, Callable[..., dict]] = {
    "video": video_metrics, "book": book_metrics, "bottle": bottle_metrics}


def task_metrics(task: str, T_base_head: np.ndarray, T_base_ee: np.ndarray,
                 T_base_cam: np.ndarray, in_task: np.ndarray, params, truth: bool) -> dict | None:
    """The metrics of ``task`` over the samples ``in_task`` (None for a task without metrics)."""
    fn = TASK_METRICS.get(task)
    if fn is None:
        return None
    if not np.any(in_task):
        return {"task": task, "pass": False, "reason": "the run never reached TF >= 0.99",
                "head": "truth" if truth else "used"}
    m = fn(T_base_head[in_task], T_base_ee[in_task], T_base_cam[in_task], params)
    return {"task": task, "head": "truth" if truth else "used",
            "pass": all(v["pass"] for v in m.values()), **m}
