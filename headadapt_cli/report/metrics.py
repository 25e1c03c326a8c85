"""The report's metrics: summary.json's figures plus a few derived from the run table.

Every metric has a name (used by ``--fail-on``), a unit and a one-line meaning (:data:`METRICS`).
Values are floats, ints, bools or ``None`` (not measured in that run, e.g. ``final_error_mm``
when TF never reached 0.99). Figures that summary.json gains later appear under their own names.
The task's own figures (``summary.task_metrics``, e.g. ``face_offset_pct_width`` for
``video``, ``eyes_to_book_m`` and ``book_gaze_angle_deg`` for ``book``, ``bottle_to_mouth_m``
for ``bottle``, each with statistics over the hold — mean, p95, max, min, within_target, pass)
appear as ``task_<figure>_<stat>`` through :func:`task_metrics_from_summary`, the one place
that reads them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from headadapt_cli.summary import RunSummary

#: default radius [m] of the keep-out sphere around the head centre
KEEP_OUT_RADIUS_M = 0.15


@dataclass(frozen=True)
class MetricSpec:
    """A metric's name, unit (``""`` for counts and flags) and meaning."""

    name: str
    unit: str
    description: str


METRICS: tuple[MetricSpec, ...] = (
    MetricSpec("duration_demo_s", "s", "mean duration of the demonstrations"),
    MetricSpec("duration_adapted_s", "s", "duration of the adapted trajectory"),
    MetricSpec("duration_ratio", "", "duration_adapted_s / duration_demo_s"),
    MetricSpec("final_error_mm", "mm",
               "head-relative task-point error at the last sample near the head"),
    MetricSpec("final_error_deg", "deg", "head-relative rotation error at that sample"),
    MetricSpec("task_error_mm", "mm", "maximum task-point error near the head (TF >= 0.99)"),
    MetricSpec("task_error_deg", "deg", "maximum rotation error near the head (TF >= 0.99)"),
    MetricSpec("task_time_s", "s", "time spent near the head (TF >= 0.99)"),
    MetricSpec("hold_time_s", "s", "time in the hold, where the task metrics are taken"),
    MetricSpec("hold_error_mm", "mm", "mean task-point error over the hold"),
    MetricSpec("run_error_median_mm", "mm", "median task-point error over the whole run"),
    MetricSpec("run_error_max_mm", "mm", "maximum task-point error over the whole run"),
    MetricSpec("run_error_max_deg", "deg", "maximum rotation error over the whole run"),
    MetricSpec("min_ee_head_distance_m", "m", "smallest end-effector to head-centre distance"),
    MetricSpec("keep_out_s", "s", "time the end effector spent inside the keep-out sphere"),
    MetricSpec("min_person_distance_m", "m",
               "least distance of a link or the held object to the person's body, outside "
               "the task's contact zone (adapt's person check)"),
    MetricSpec("keep_out_violations", "",
               "output samples inside the person's keep-out margin (contact zone excepted)"),
    MetricSpec("person_keep_out_s", "s", "time inside the person's keep-out margin"),
    MetricSpec("near_face_max_speed_mps", "m/s",
               "largest tool speed within the near-face radius of the head"),
    MetricSpec("near_face_speed_violations", "",
               "output samples near the face faster than the speed cap"),
    MetricSpec("max_joint_speed_fraction", "", "largest joint speed / its URDF velocity limit"),
    MetricSpec("max_joint_accel_fraction", "", "largest joint acceleration / its limit"),
    MetricSpec("min_joint_limit_margin_rad", "rad",
               "closest approach to a joint position limit (< 0: beyond)"),
    MetricSpec("ik_failures", "", "waypoints IK could not reach within tolerance"),
    MetricSpec("ik_max_pos_err_mm", "mm", "largest IK position residual"),
    MetricSpec("ik_max_rot_err_deg", "deg", "largest IK rotation residual"),
    MetricSpec("selection_switches", "", "changes of the nearest demonstration"),
    MetricSpec("phase_hold_s", "s", "time the phase advanced slower than the demonstration"),
    MetricSpec("lagging_s", "s", "time the arm lagged behind the head at its speed limits"),
    MetricSpec("head_held_after_track_s", "s", "time past the head track's end (last pose held)"),
    MetricSpec("head_missing_samples", "", "head-track samples that were missing (NaN, zero q)"),
    MetricSpec("completed", "", "the phase reached 1 (true/false)"),
    MetricSpec("task_pass", "", "the task's own targets were met (book, video, bottle)"),
)
METRIC_NAMES = tuple(m.name for m in METRICS)
_SPEC = {m.name: m for m in METRICS}

Value = float | int | bool | None


_STATS = {"mean": "mean", "max": "maximum", "min": "minimum", "p95": "95th percentile"}


def spec(name: str, extra: dict[str, MetricSpec] | None = None) -> MetricSpec:
    """The spec of ``name`` (from :data:`METRICS`, then ``extra``, e.g. the task metrics' specs);
    others get a unit guessed from the name's suffix."""
    if name in _SPEC:
        return _SPEC[name]
    if extra and name in extra:
        return extra[name]
    unit = next((u for suffix, u in (("_mm", "mm"), ("_deg", "deg"), ("_s", "s"), ("_m", "m"),
                                     ("_rad", "rad"), ("_pct", "%"), ("_px", "px"))
                 if name.endswith(suffix)), "")
    return MetricSpec(name, unit, "from summary.json")


def _scalar(x: object) -> Value:
    if isinstance(x, bool) or x is None:
        return x
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if np.isfinite(x) else None
    return None


def _task_figures(summary: RunSummary) -> dict[str, dict]:
    raw = summary.task_metrics
    if not isinstance(raw, dict):
        return {}
    return {k: v for k, v in raw.items() if isinstance(v, dict)}


def task_metrics_from_summary(summary: RunSummary) -> dict[str, Value]:
    """The task's own figures from ``summary.task_metrics``: ``task_<figure>_<stat>`` for
    every number or flag of each figure (``mean``, ``max``, ``min``, ``pass``), and ``task_pass``
    (the whole task) when the flat metrics lack it. Strings (unit, target, reason) are left to
    :func:`task_metric_specs`."""
    raw = summary.task_metrics
    out: dict[str, Value] = {}
    if not isinstance(raw, dict):
        return out
    if "pass" in raw and "task_pass" not in summary.metrics:
        out["task_pass"] = _scalar(raw["pass"])
    for fig, stats in _task_figures(summary).items():
        for stat, val in stats.items():
            if isinstance(val, bool | int | float) or val is None:
                out[f"task_{fig}_{stat}"] = _scalar(val)
    return out


def task_metric_specs(summary: RunSummary) -> dict[str, MetricSpec]:
    """Unit and meaning of each ``task_<figure>_<stat>`` of :func:`task_metrics_from_summary`."""
    out = {}
    head = (summary.task_metrics or {}).get("head")
    against = ({"truth": " (true head)", "used": " (head the run used)"}.get(head, "")
               if isinstance(head, str) else "")
    for fig, stats in _task_figures(summary).items():
        unit, target = str(stats.get("unit", "")), stats.get("target")
        tgt = f", target {target}" if target else ""
        for stat in stats:
            name = f"task_{fig}_{stat}"
            if stat == "pass":
                out[name] = MetricSpec(name, "", f"{fig} met its target{tgt}{against}")
            elif stat == "within_target":
                out[name] = MetricSpec(name, "", f"fraction of the hold with {fig} within its "
                                                 f"target{tgt}")
            elif stat in _STATS:
                out[name] = MetricSpec(name, unit, f"{_STATS[stat]} of {fig} over the hold"
                                                   f"{tgt}{against}")
    return out


def _time_weights(t_s: np.ndarray) -> np.ndarray:
    """Each sample's share of the run [s] (the step to the next sample; 0 for the last)."""
    return np.append(np.diff(t_s), 0.0)


def derived_metrics(run, keep_out_radius_m: float = KEEP_OUT_RADIUS_M) -> dict[str, Value]:
    """The report's own figures of ``run`` (a :class:`~headadapt_cli.report.run.RunData`)."""
    tb, m = run.table, run.metrics
    t = tb["t_s"].to_numpy()
    ee = tb[["ee_x", "ee_y", "ee_z"]].to_numpy()
    head = tb[["head_x", "head_y", "head_z"]].to_numpy()
    inside = np.linalg.norm(ee - head, axis=1) < keep_out_radius_m
    out: dict[str, Value] = {
        "duration_ratio": (round(m["duration_adapted_s"] / m["duration_demo_s"], 6)
                           if m.get("duration_adapted_s") and m.get("duration_demo_s") else None),
        "keep_out_s": round(float(_time_weights(t)[inside].sum()), 6),
        "ik_max_pos_err_mm": _scalar(run.summary.ik.get("max_pos_err_mm")),
        "ik_max_rot_err_deg": _scalar(run.summary.ik.get("max_rot_err_deg")),
        "head_missing_samples": _scalar(run.summary.head_track.get("missing")),
        "min_joint_limit_margin_rad": None,
    }
    if run.limits is not None:
        q = tb[[f"q_{n}" for n in run.limits.joint_names]].to_numpy()
        margin = np.minimum(q - run.limits.lower_rad, run.limits.upper_rad - q)
        out["min_joint_limit_margin_rad"] = round(float(margin.min()), 6)
    return out


def run_metrics(run, keep_out_radius_m: float = KEEP_OUT_RADIUS_M) -> dict[str, Value]:
    """All metrics of one run: :data:`METRICS` in their order (``task_pass`` only for a task
    with targets of its own), then any other flat figure of summary.json's ``metrics``, then the
    task's own ``task_*`` figures."""
    summary_flat = {k: _scalar(v) for k, v in run.metrics.items()}
    values = {**summary_flat, **derived_metrics(run, keep_out_radius_m),
              **task_metrics_from_summary(run.summary)}
    ordered = {name: values.get(name) for name in METRIC_NAMES
               if name in values or name != "task_pass"}
    ordered.update({k: v for k, v in values.items() if k not in ordered})
    return ordered


def format_value(name: str, value: Value, extra: dict[str, MetricSpec] | None = None) -> str:
    """``value`` for the page: n/a, yes/no, integers as such, else 4 significant digits."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    unit = spec(name, extra).unit
    return f"{value:.4g}" + (f" {unit}" if unit else "")
