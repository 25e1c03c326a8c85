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
_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Figure:
    """One figure of a task metric: ``key`` (its name in summary.json), ``unit``, the report's
    ``label`` and axis label ``short``, and its target as numbers: met where ``lo <= value <=
    hi``. ``in_summary`` false: a figure the report plots but the summary does not judge."""

    key: str
    unit: str
    label: str
    short: str
    lo: float = -np.inf
    hi: float = np.inf
    in_summary: bool = True

    @property
    def target_text(self) -> str:
        """The target as summary.json states it: ``'0.35 ± 0.05'`` or ``'<= 5'``."""
        if np.isfinite(self.lo) and np.isfinite(self.hi):
            return f"{(self.lo + self.hi) / 2:g} ± {(self.hi - self.lo) / 2:g}"
        if np.isfinite(self.hi):
            return f"<= {self.hi:g}"
        return f">= {self.lo:g}" if np.isfinite(self.lo) else ""

    @property
    def band(self) -> tuple[float, float] | None:
        """The target band the report shades (a one-sided target starts at 0)."""
        if not (np.isfinite(self.lo) or np.isfinite(self.hi)):
            return None
        return (float(self.lo) if np.isfinite(self.lo) else 0.0, float(self.hi))

    def meets(self, values: np.ndarray) -> np.ndarray:
        return (values >= self.lo) & (values <= self.hi)


@dataclass(frozen=True)
class TaskMetric:
    """How a task is judged: its figures, and ``values(T_base_head, T_base_ee, T_base_cam,
    params)`` giving each figure per sample (poses (M, 7) in ``base``; ``params`` a TaskParams
    for the task points). ``needs_hand_camera``: the values use the wrist camera's poses."""

    figures: tuple[Figure, ...]
    values: Callable[..., dict[str, np.ndarray]]
    needs_hand_camera: bool = False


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


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle [deg] between the rows of ``a`` and ``b`` (N, 3)."""
    cos = np.einsum("ij,ij->i", a, b) / np.maximum(
        np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _video_values(T_base_head, T_base_ee, T_base_cam, params) -> dict[str, np.ndarray]:
    u, v, z = face_in_image(T_base_head, T_base_cam, params.task_point_head)
    cam = HAND_CAMERA
    width_px, _ = cam.size_px()
    offset_px = np.where(z > 0, np.hypot(u - cam.cx, v - cam.cy), np.inf)
    return {"face_offset_pct_width": 100.0 * offset_px / width_px, "face_offset_px": offset_px}


def _book_values(T_base_head, T_base_ee, T_base_cam, params) -> dict[str, np.ndarray]:
    eyes = transform_point(T_base_head, params.task_point_head)
    centre = transform_point(T_base_ee, params.task_point_ee)
    normal = quat_rotate(T_base_ee[:, 3:], _Z)
    gaze = quat_rotate(T_base_head[:, 3:], np.array([1.0, 0.0, 0.0]))
    angle = np.degrees(np.arccos(np.clip(np.sum(-normal * gaze, axis=1), -1.0, 1.0)))
    return {"eyes_to_book_m": np.linalg.norm(centre - eyes, axis=1),
            "book_gaze_angle_deg": angle}


def _bottle_values(T_base_head, T_base_ee, T_base_cam, params) -> dict[str, np.ndarray]:
    mouth = transform_point(T_base_head, params.task_point_head)
    tip = transform_point(T_base_ee, params.task_point_ee)
    return {"bottle_to_mouth_m": np.linalg.norm(tip - mouth, axis=1),
            "bottle_axis_to_mouth_deg": angle_deg(quat_rotate(T_base_ee[:, 3:], _Z),
                                                  mouth - tip)}


#: the video task: the face within 5 % of the image width of the wrist camera's centre
VIDEO = TaskMetric((
    Figure("face_offset_pct_width", "% of width", "face-centre offset from the image centre",
           "offset", hi=5.0),
    Figure("face_offset_px", "px", "face-centre offset from the image centre", "offset",
           hi=0.05 * HAND_CAMERA.size_px()[0]),
), _video_values, needs_hand_camera=True)
#: the book task: the book centre 0.35 ± 0.05 m from the eyes, its normal within 10° of the gaze
BOOK = TaskMetric((
    Figure("eyes_to_book_m", "m", "distance from the eyes to the book centre", "distance",
           lo=0.30, hi=0.40),
    Figure("book_gaze_angle_deg", "deg", "angle between the book normal and the reversed gaze",
           "angle", hi=10.0),
), _book_values)
#: the bottle task: its mouth within 2 cm of the person's mouth
BOTTLE = TaskMetric((
    Figure("bottle_to_mouth_m", "m", "distance from the bottle's mouth to the person's mouth",
           "distance", hi=0.02),
    Figure("bottle_axis_to_mouth_deg", "deg",
           "angle between the bottle axis (tool z) and the line to the mouth", "angle",
           in_summary=False),
), _bottle_values)


def task_samples(metric: TaskMetric | None, T_base_head: np.ndarray, T_base_ee: np.ndarray,
                 T_base_cam: np.ndarray | None, params, *,
                 summary_only: bool = True) -> dict[str, TaskSample] | None:
    """The figures of ``metric`` at every sample (None for a task without its own metric);
    ``summary_only`` false adds the figures only the report plots."""
    if metric is None:
        return None
    values = metric.values(T_base_head, T_base_ee, T_base_cam, params)
    return {f.key: TaskSample(values[f.key], f.meets(values[f.key]), f.unit, f.target_text)
            for f in metric.figures if f.in_summary or not summary_only}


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
