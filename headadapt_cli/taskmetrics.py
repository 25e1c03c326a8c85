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
from dataclasses import dataclass

import numpy as np

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.geometry import pose_inv, pose_mul, quat_rotate, transform_point

#: Baxter's hand camera at its default 640x400 mode (about 405 px focal length).
HAND_CAMERA = PinholeCamera(fx=405.0, fy=405.0, cx=320.0, cy=200.0, width=640, height=400)


PASS_FRACTION = 0.95


@dataclass(frozen=True)
class TaskSample:
    """One task figure per sample: ``values`` (M,) in ``unit``, ``ok`` (M,) where its target
    (``target``, as text) is met."""

    values: np.ndarray
    ok: np.ndarray
    unit: str
    target: str


def face_in_image(T_base_head: np.ndarray, T_base_cam: np.ndarray,
                  task_point_head_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The face centre in the wrist-camera image: u, v [px] (NaN behind the camera) and its
    depth z [m] in the camera frame, per sample."""
    p_face = transform_point(pose_mul(pose_inv(T_base_cam), T_base_head), task_point_head_m)
    z = p_face[:, 2]
    cam = HAND_CAMERA
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(z > 0, cam.fx * p_face[:, 0] / z + cam.cx, np.nan)
        v = np.where(z > 0, cam.fy * p_face[:, 1] / z + cam.cy, np.nan)
    return u, v, z


def video_samples(T_base_head, T_base_ee, T_base_cam, params) -> dict[str, TaskSample]:
    u, v, z = face_in_image(T_base_head, T_base_cam, params.task_point_head)
    cam = HAND_CAMERA
    offset_px = np.where(z > 0, np.hypot(u - cam.cx, v - cam.cy), np.inf)
    pct = 100.0 * offset_px / cam.width
    ok = pct <= 5.0
    return {"face_offset_pct_width": TaskSample(pct, ok, "% of width", "<= 5"),
            "face_offset_px": TaskSample(offset_px, ok, "px", f"<= {0.05 * cam.width:g}")}


def book_samples(T_base_head, T_base_ee, T_base_cam, params) -> dict[str, TaskSample]:
    eyes = transform_point(T_base_head, params.task_point_head)
    centre = transform_point(T_base_ee, params.task_point_ee)
    dist = np.linalg.norm(centre - eyes, axis=1)
    normal = quat_rotate(T_base_ee[:, 3:], np.array([0.0, 0.0, 1.0]))
    gaze = quat_rotate(T_base_head[:, 3:], np.array([1.0, 0.0, 0.0]))
    angle = np.degrees(np.arccos(np.clip(np.sum(-normal * gaze, axis=1), -1.0, 1.0)))
    return {"eyes_to_book_m": TaskSample(dist, np.abs(dist - 0.35) <= 0.05, "m", "0.35 ± 0.05"),
            "book_gaze_angle_deg": TaskSample(angle, angle <= 10.0, "deg", "<= 10")}


def bottle_samples(T_base_head, T_base_ee, T_base_cam, params) -> dict[str, TaskSample]:
    mouth = transform_point(T_base_head, params.task_point_head)
    tip = transform_point(T_base_ee, params.task_point_ee)
    dist = np.linalg.norm(tip - mouth, axis=1)
    return {"bottle_to_mouth_m": TaskSample(dist, dist <= 0.02, "m", "<= 0.02")}


#: tasks whose figures need the wrist camera's poses (the others get ``None``)
CAMERA_TASKS = frozenset({"video"})

#: task -> its figures per sample (head, tool and wrist-camera poses (M, 7) in ``base``)
TASK_SAMPLES: dict[str, Callable[..., dict[str, TaskSample]]] = {
    "video": video_samples, "book": book_samples, "bottle": bottle_samples}


def task_samples(task: str, T_base_head: np.ndarray, T_base_ee: np.ndarray,
                 T_base_cam: np.ndarray | None, params) -> dict[str, TaskSample] | None:
    """The figures of ``task`` at every sample (None for a task without its own metrics)."""
    fn = TASK_SAMPLES.get(task)
    return None if fn is None else fn(T_base_head, T_base_ee, T_base_cam, params)


def _summary(s: TaskSample) -> dict:
    within = float(np.mean(s.ok))
    v = s.values
    return {"unit": s.unit, "target": s.target, "mean": round(float(np.mean(v)), 4),
            "p95": round(float(np.percentile(v, 95)), 4),
            "max": round(float(np.max(v)), 4), "min": round(float(np.min(v)), 4),
            "within_target": round(within, 4), "pass": within >= PASS_FRACTION}


def task_metrics(task: str, samples: dict[str, TaskSample] | None, in_hold: np.ndarray,
                 truth: bool) -> dict | None:
    """The summary of ``samples`` (from :func:`task_samples`) over the hold ``in_hold``."""
    if samples is None:
        return None
    head = "truth" if truth else "used"
    if not np.any(in_hold):
        return {"task": task, "pass": False, "reason": "the run never reached its hold",
                "head": head}
    m = {name: _summary(TaskSample(s.values[in_hold], s.ok[in_hold], s.unit, s.target))
         for name, s in samples.items()}
    return {"task": task, "head": head, "pass": all(v["pass"] for v in m.values()), **m}
