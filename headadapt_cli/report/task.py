"""The task metric through the run: what the task figure of the report plots.

Per task, with the definitions of :mod:`headadapt_cli.taskmetrics` (whose summary over the
hold — :func:`task_hold` — is in summary.json), here sample by sample:

* ``video``: the face centre (``task_point_head_m``) in the wrist-camera image
  (``<side>_hand_camera_link``, :data:`~headadapt_cli.taskmetrics.HAND_CAMERA`) and its offset
  from the image centre [% of width, px]; target ≤ 5 % of the width.
* ``book``: distance from the eyes to the book centre [m] (target 0.35 ± 0.05 m) and the angle
  between the book's normal (tool z) and the reversed gaze axis (−x of the head) [deg] (≤ 10°).
* ``bottle``: distance from the bottle's mouth to the person's mouth [m] (≤ 0.02 m), and the
  angle between the tool's z axis and the line to the mouth [deg].
* any other task: distance between the tool's and the head's task points [cm] and the angle
  between the tool's z axis and the line joining them [deg].

The head is the ground truth when the run had one (``inputs.truth``), else the head the run
used. **Hook**: every ``trajectory.parquet`` column named ``task_<name>_<unit>`` (e.g.
``task_face_offset_px``) is plotted as well, as is, so per-sample figures a later ``adapt``
writes need no change here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from headadapt_cli.geometry import pose_inv, pose_mul, quat_rotate

TASK_COLUMN_PREFIX = "task_"
_UNITS = {"m": "m", "mm": "mm", "cm": "cm", "deg": "deg", "px": "px", "pct": "%", "s": "s"}
_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class TaskSeries:
    """One task figure along the run: ``values`` (M,) at ``t_s`` (M,) [s], in ``unit``;
    ``key`` the summary.json task_metrics name where there is one; ``target`` (lo, hi)."""

    label: str
    unit: str
    t_s: np.ndarray
    values: np.ndarray
    source: str
    short: str = ""     # axis label; the label when empty
    key: str = ""
    target: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not self.short:
            object.__setattr__(self, "short", self.label)


@dataclass(frozen=True)
class ImagePath:
    """The face centre in the wrist-camera image: ``u_px``, ``v_px`` (M,), NaN behind the camera;
    the image size and the target radius [px] around the image centre."""

    t_s: np.ndarray
    u_px: np.ndarray
    v_px: np.ndarray
    width_px: int
    height_px: int
    cx_px: float
    cy_px: float
    target_radius_px: float


def _poses(table, prefix: str) -> np.ndarray:
    return table[[f"{prefix}_{f}" for f in ("x", "y", "z", "qx", "qy", "qz", "qw")]].to_numpy()


def _point(T: np.ndarray, p_local) -> np.ndarray:
    return T[:, :3] + quat_rotate(T[:, 3:], np.asarray(p_local, dtype=float))


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.einsum("ij,ij->i", a, b) / np.maximum(
        np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def task_hold(table) -> np.ndarray:
    """(M,) the samples the task metrics are taken over, as ``adapt`` chose them: TF ≥
    ``metrics.TASK_TF`` and the demonstration's task distance ``d`` within
    ``metrics.HOLD_MARGIN_M`` of its closest approach."""
    from headadapt_cli.metrics import HOLD_MARGIN_M, TASK_TF

    d = table["d_m"].to_numpy()
    return (table["tf"].to_numpy() >= TASK_TF) & (d <= d.min() + HOLD_MARGIN_M)


def plan_time_s(table) -> np.ndarray:
    """The control-clock (head track) time [s] of each output sample, from the knots."""
    from headadapt_cli.report.plots import knot_rows

    rows = knot_rows(table)
    return np.interp(table["t_s"].to_numpy(), table["t_s"].to_numpy()[rows],
                     table["t_plan_s"].to_numpy()[rows])


def task_head(run) -> tuple[np.ndarray, str]:
    """(M, 7) the head pose the task is measured against, and ``"truth"`` or ``"used"``."""
    from headadapt_cli.geometry import resample_poses

    tr = run.truth_track
    if tr is not None:
        ok = np.isfinite(tr.T_base_head).all(axis=1)
        if ok.sum() >= 2:
            return resample_poses(tr.t_s[ok], tr.T_base_head[ok], plan_time_s(run.table)), "truth"
    return _poses(run.table, "head"), "used"


def column_series(table) -> list[TaskSeries]:
    """The ``task_*`` columns of the table (the hook; see the module docstring)."""
    out = []
    t = table["t_s"].to_numpy()
    for col in table.columns:
        if not col.startswith(TASK_COLUMN_PREFIX):
            continue
        stem, _, suffix = col[len(TASK_COLUMN_PREFIX):].rpartition("_")
        unit = _UNITS.get(suffix, "")
        label = (stem if unit else col[len(TASK_COLUMN_PREFIX):]).replace("_", " ")
        out.append(TaskSeries(label, unit, t, table[col].to_numpy(dtype=float),
                              "trajectory.parquet"))
    return out


def geometric_series(table, task_point_ee_m, task_point_head_m,
                     T_base_head: np.ndarray | None = None) -> list[TaskSeries]:
    """Distance [cm] and pointing angle [deg] between the task points (module docstring)."""
    t = table["t_s"].to_numpy()
    ee = _poses(table, "ee")
    head = _poses(table, "head") if T_base_head is None else T_base_head
    p_tool, p_head = _point(ee, task_point_ee_m), _point(head, task_point_head_m)
    line = p_head - p_tool
    z_tool = quat_rotate(ee[:, 3:], _Z)
    return [TaskSeries("distance from the tool's task point to the head's", "cm", t,
                       np.linalg.norm(line, axis=1) * 100.0, "geometry", "distance"),
            TaskSeries("angle between the tool's z axis and the line to the head's task point",
                       "deg", t, _angle_deg(z_tool, line), "geometry", "angle")]


def face_in_image(run, T_base_head: np.ndarray) -> ImagePath | None:
    """The face centre projected into the wrist camera (``video``), or None without FK."""
    from headadapt_cli.taskmetrics import HAND_CAMERA

    if run.T_base_cam is None:
        return None
    cam = HAND_CAMERA
    p = _point(pose_mul(pose_inv(run.T_base_cam), T_base_head),
               run.params.get("task_point_head_m", (0.0, 0.0, 0.0)))
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(z > 0, cam.fx * p[:, 0] / z + cam.cx, np.nan)
        v = np.where(z > 0, cam.fy * p[:, 1] / z + cam.cy, np.nan)
    return ImagePath(run.table["t_s"].to_numpy(), u, v, cam.width, cam.height, cam.cx, cam.cy,
                     0.05 * cam.width)


def video_series(run, T_base_head: np.ndarray) -> list[TaskSeries]:
    img = face_in_image(run, T_base_head)
    if img is None:
        return []
    off = np.hypot(img.u_px - img.cx_px, img.v_px - img.cy_px)
    # behind the camera (NaN): a gap in the plot; the summary counts it as an infinite offset
    return [TaskSeries("face-centre offset from the image centre", "% of width", img.t_s,
                       100.0 * off / img.width_px, "task", "offset", "face_offset_pct_width",
                       (0.0, 5.0)),
            TaskSeries("face-centre offset from the image centre", "px", img.t_s, off, "task",
                       "offset", "face_offset_px", (0.0, img.target_radius_px))]


def book_series(run, T_base_head: np.ndarray) -> list[TaskSeries]:
    tb, p = run.table, run.params
    ee = _poses(tb, "ee")
    eyes = _point(T_base_head, p.get("task_point_head_m", (0.0, 0.0, 0.0)))
    centre = _point(ee, p.get("task_point_ee_m", (0.0, 0.0, 0.0)))
    normal = quat_rotate(ee[:, 3:], _Z)
    gaze = quat_rotate(T_base_head[:, 3:], np.array([1.0, 0.0, 0.0]))
    t = tb["t_s"].to_numpy()
    return [TaskSeries("distance from the eyes to the book centre", "m", t,
                       np.linalg.norm(centre - eyes, axis=1), "task", "distance",
                       "eyes_to_book_m", (0.30, 0.40)),
            TaskSeries("angle between the book normal and the reversed gaze", "deg", t,
                       _angle_deg(normal, -gaze), "task", "angle", "book_gaze_angle_deg",
                       (0.0, 10.0))]


def bottle_series(run, T_base_head: np.ndarray) -> list[TaskSeries]:
    tb, p = run.table, run.params
    ee = _poses(tb, "ee")
    mouth = _point(T_base_head, p.get("task_point_head_m", (0.0, 0.0, 0.0)))
    tip = _point(ee, p.get("task_point_ee_m", (0.0, 0.0, 0.0)))
    t = tb["t_s"].to_numpy()
    return [TaskSeries("distance from the bottle's mouth to the person's mouth", "m", t,
                       np.linalg.norm(tip - mouth, axis=1), "task", "distance",
                       "bottle_to_mouth_m", (0.0, 0.02)),
            TaskSeries("angle between the bottle axis (tool z) and the line to the mouth", "deg",
                       t, _angle_deg(quat_rotate(ee[:, 3:], _Z), mouth - tip), "task", "angle")]


#: task name -> per-sample series of that task's metric
TASK_SERIES = {"video": video_series, "book": book_series, "bottle": bottle_series}


def task_series(run) -> list[TaskSeries]:
    """The task figures of ``run`` (a RunData): its task columns, then its task's series (the
    geometric ones for a task without its own, or a video run without the wrist camera)."""
    head, _ = task_head(run)
    own = TASK_SERIES.get(run.task, lambda r, h: [])(run, head)
    p = run.params
    if not own:
        own = geometric_series(run.table, p.get("task_point_ee_m", (0.0, 0.0, 0.0)),
                               p.get("task_point_head_m", (0.0, 0.0, 0.0)), head)
    return column_series(run.table) + own
