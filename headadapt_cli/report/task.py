"""The task metric through the run: what the task figure of the report plots.

Per task, the figures its :class:`~headadapt_cli.tasks.TaskSpec` defines (the definitions the
summary's ``task_metrics`` over the hold — :func:`task_hold` — come from, with their numeric
targets shaded), here sample by sample; for a task that needs the hand camera also the face
centre's path in the wrist-camera image. A task without its own metric shows the distance
between the tool's and the head's task points [cm] and the angle between the tool's z axis and
the line joining them [deg].

The head is the ground truth when the run had one (``inputs.truth``), else the head the run
used. **Hook**: every ``trajectory.parquet`` column named ``task_<name>_<unit>`` (e.g.
``task_face_offset_px``) is plotted as well, as is, so per-sample figures a later ``adapt``
writes need no change here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from headadapt_cli.geometry import quat_rotate, transform_point
from headadapt_cli.taskmetrics import angle_deg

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


def task_hold(table) -> np.ndarray:
    """(M,) the samples the task metrics are taken over, as ``adapt`` chose them (``in_hold``;
    for older runs :func:`headadapt_cli.metrics.hold_mask` of TF and d)."""
    from headadapt_cli.metrics import hold_mask

    if "in_hold" in table.columns:
        return table["in_hold"].to_numpy(dtype=bool)
    return hold_mask(table["tf"].to_numpy(), table["d_m"].to_numpy())


def plan_time_s(table) -> np.ndarray:
    """The control-clock (head track) time [s] of each output sample (``t_track_s``; for runs
    written before that column, interpolated between the control steps)."""
    from headadapt_cli.report.plots import knot_rows

    if "t_track_s" in table.columns:
        return table["t_track_s"].to_numpy()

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
    p_tool, p_head = transform_point(ee, task_point_ee_m), transform_point(head, task_point_head_m)
    line = p_head - p_tool
    z_tool = quat_rotate(ee[:, 3:], _Z)
    return [TaskSeries("distance from the tool's task point to the head's", "cm", t,
                       np.linalg.norm(line, axis=1) * 100.0, "geometry", "distance"),
            TaskSeries("angle between the tool's z axis and the line to the head's task point",
                       "deg", t, angle_deg(z_tool, line), "geometry", "angle")]


def face_in_image(run, T_base_head: np.ndarray) -> ImagePath | None:
    """The face centre projected into the wrist camera (tasks that need the hand camera), or
    None for the others and without FK."""
    from headadapt_cli import taskmetrics

    spec = run.summary.spec
    if run.T_base_cam is None or spec is None or not spec.needs_hand_camera:
        return None
    assert spec.metric is not None  # a task that needs the hand camera has its metric
    cam = taskmetrics.HAND_CAMERA
    u, v, _ = taskmetrics.face_in_image(T_base_head, run.T_base_cam,
                                        run.params.task_point_head)
    radius_px = next(f.hi for f in spec.metric.figures if f.unit == "px")
    width_px, height_px = cam.size_px()
    return ImagePath(run.table["t_s"].to_numpy(), u, v, width_px, height_px, cam.cx, cam.cy,
                     radius_px)


def engine_series(run, T_base_head: np.ndarray) -> list[TaskSeries]:
    """The task's figures per sample, as its TaskSpec defines them (the definitions the
    summary's ``task_metrics`` come from, and the figures only the report plots)."""
    from headadapt_cli.taskmetrics import task_samples

    spec = run.summary.spec
    if spec is None or spec.metric is None or (spec.needs_hand_camera and run.T_base_cam is None):
        return []
    ee = _poses(run.table, "ee")
    samples = task_samples(spec.metric, T_base_head, ee, run.T_base_cam, run.params,
                           summary_only=False)
    assert samples is not None  # the task has a metric (checked above)
    t = run.table["t_s"].to_numpy()
    out = []
    for f in spec.metric.figures:
        s = samples[f.key]
        values = np.where(np.isfinite(s.values), s.values, np.nan)  # behind the camera: a gap
        out.append(TaskSeries(f.label, f.unit, t, values, "task", f.short,
                              f.key if f.in_summary else "", f.band))
    return out


def task_series(run) -> list[TaskSeries]:
    """The task figures of ``run`` (a RunData): its task columns, then its task's series (the
    geometric ones for a task without its own, or a video run without the wrist camera)."""
    head, _ = task_head(run)
    own = engine_series(run, head)
    p = run.params
    if not own:
        own = geometric_series(run.table, p.task_point_ee, p.task_point_head, head)
    return column_series(run.table) + own
