"""The report's figures of one run (and the comparison of several), as matplotlib Figures.

:data:`FIGURES` lists them in page order: key (file name), title and builder. Builders take a
:class:`~headadapt_cli.report.run.RunData` and the :class:`FigureOptions` and return a
``matplotlib.figure.Figure`` drawn with the Agg canvas (no pyplot, no global state).
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from headadapt_cli.report import plots
from headadapt_cli.report.metrics import KEEP_OUT_RADIUS_M

DPI = 100


@dataclass(frozen=True)
class FigureOptions:
    """``keep_out_radius_m``: radius [m] of the keep-out sphere drawn around the head;
    ``svg``: each figure also as SVG (besides the PNG)."""

    keep_out_radius_m: float = KEEP_OUT_RADIUS_M
    svg: bool = True


@dataclass(frozen=True)
class FigureKind:
    key: str
    title: str
    caption: str
    build: Callable


def new_figure(width_in: float, height_in: float):
    """A Figure on an Agg canvas with constrained layout."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def render(fig, svg: bool = True) -> tuple[bytes, bytes | None]:
    """The figure as PNG and SVG bytes (the layout is computed once, for both); without
    ``svg`` the PNG alone (``None`` for the SVG)."""
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=DPI, metadata={"Software": None})
    if not svg:
        return png.getvalue(), None
    out = io.BytesIO()
    fig.set_layout_engine("none")   # keep the layout the PNG was drawn with
    fig.savefig(out, format="svg", metadata={"Date": None, "Creator": None})
    return png.getvalue(), out.getvalue()


# --- helpers --------------------------------------------------------------------------------------

def _closest_approach(run) -> tuple[int, np.ndarray]:
    tb = run.table
    ee = tb[["ee_x", "ee_y", "ee_z"]].to_numpy()
    head = tb[["head_x", "head_y", "head_z"]].to_numpy()
    i = int(np.argmin(np.linalg.norm(ee - head, axis=1)))
    return i, head[i]


def demo_posture(run) -> np.ndarray | None:
    """(M, 7) the demonstrated arm posture at each sample's phase, blended with the selection
    weights as ``adapt`` does for its IK posture; ``None`` without the index."""
    if run.demo_q_arm_rad is None:
        return None
    phase = run.table["phase"].to_numpy()
    Q = run.demo_q_arm_rad                               # (N, P, 7)
    per_demo = np.stack([np.column_stack([np.interp(phase, run.demo_phase, Q[n, :, j])
                                          for j in range(Q.shape[2])])
                         for n in range(Q.shape[0])])   # (N, M, 7)
    W = plots.demo_weights(run.table, run.demo_names)    # (M, N)
    return np.einsum("mn,nmj->mj", W, per_demo)


def _note(fig, text: str) -> None:
    fig.supxlabel(text, fontsize=7, color="0.35")


def _bottom_xlabel_only(axes) -> None:
    """Of axes stacked with a shared time axis, keep the x label on the bottom row only."""
    axes = np.atleast_2d(np.asarray(axes, dtype=object).T).T   # (rows, cols)
    for ax in axes[:-1].ravel():
        ax.set_xlabel("")


# --- per-run figures ------------------------------------------------------------------------------

def fig_paths(run, opt: FigureOptions):
    """3-D view and top/side/front projections: demonstrations, adapted target and achieved
    paths, head poses as small axes, the keep-out sphere at the closest approach."""
    fig = new_figure(12, 10)
    i, centre = _closest_approach(run)
    keep = (centre, opt.keep_out_radius_m)
    ax3 = fig.add_subplot(2, 2, 1, projection="3d")
    plots.plot_path_3d(ax3, run.table, run.demo_T_base_ee, keep,
                       demo_T_base_head=run.demo_T_base_head)
    ax3.set_title("3-D view (base frame)")
    views = (("x", "y", "top view (x–y)"), ("x", "z", "side view (x–z)"),
             ("y", "z", "front view (y–z)"))
    for n, (a, b, title) in enumerate(views):
        ax = fig.add_subplot(2, 2, n + 2)
        plots.plot_path_projection(ax, run.table, (a, b), run.demo_T_base_ee, keep,
                                   legend=n == 0, demo_T_base_head=run.demo_T_base_head)
        ax.set_title(title)
    body = _body_at(run, i)
    if body is not None:
        plots.plot_body_3d(ax3, body)
    t = run.table["t_s"].iloc[i]
    d = float(np.linalg.norm(run.table[["ee_x", "ee_y", "ee_z"]].to_numpy()[i] - centre))
    fig.suptitle(f"End-effector paths and head — closest approach {d * 100:.1f} cm at "
                 f"t = {t:.2f} s (keep-out sphere drawn there)")
    if run.demo_T_base_ee is None:
        _note(fig, "demonstration paths not shown (index file not available)")
    return fig


def _person_section(run) -> dict:
    person = run.summary.person or {}
    return person if person.get("checked") else {}


def _body_at(run, i: int):
    """The person's body volumes at output sample ``i`` (a person.BodyPose), when checked."""
    import dataclasses

    from headadapt_cli.person import BodyDimensions, body_pose

    section = _person_section(run)
    if not section:
        return None
    known = {f.name for f in dataclasses.fields(BodyDimensions)}
    given: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v
                             for k, v in (section.get("body") or {}).items() if k in known}
    head = run.table[[f"head_{f}" for f in ("x", "y", "z", "qx", "qy", "qz", "qw")]].to_numpy()
    return body_pose(BodyDimensions(**given), head[i:i + 1])


def fig_person(run, opt: FigureOptions):
    """Distance to each body part over time against the keep-out margin (contact-zone samples
    shaded), and the tool's speed near the face against its cap."""
    from headadapt_cli.person import PARTS

    fig = new_figure(12, 6)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    tb = run.table
    section = _person_section(run)
    if not section or "person_head_m" not in tb:
        ax1.text(0.5, 0.5, "person check off for this run", ha="center", transform=ax1.transAxes)
        return fig
    lim = section["limits"]
    t = tb["t_s"].to_numpy()
    for part in PARTS:
        ax1.plot(t, np.minimum(tb[f"person_{part}_m"].to_numpy(), 1.0), label=part)
    ax1.axhline(lim["keep_out_margin_m"], color="red", ls="--", lw=1, label="keep-out margin")
    ax1.axhline(lim["near_face_radius_m"], color="0.5", ls=":", lw=1, label="near-face radius")
    contact = tb["person_contact"].to_numpy()
    if contact.any():
        ax1.fill_between(t, 0, 1, where=contact, color="green", alpha=0.1,
                         transform=ax1.get_xaxis_transform(), label="contact zone in use")
    ax1.set_ylabel("distance [m]")
    ax1.set_ylim(min(0.0, float(np.nanmin(tb[[f"person_{p}_m" for p in PARTS]].to_numpy()))),
                 0.6)
    ax1.legend(fontsize=7, ncol=4, loc="upper right")
    near = tb["near_face"].to_numpy()
    speed = tb["tool_speed_mps"].to_numpy()
    ax2.plot(t, np.where(near, speed, np.nan), label="tool speed near the face")
    ax2.plot(t, np.where(near, tb["closing_speed_mps"].to_numpy(), np.nan), lw=0.8,
             label="closing speed")
    ax2.plot(t, np.where(near, np.nan, speed), color="0.7", lw=0.8, label="elsewhere")
    ax2.axhline(lim["near_face_speed_mps"], color="red", ls="--", lw=1, label="cap")
    ax2.set_ylabel("speed [m/s]")
    ax2.set_xlabel("t [s]")
    ax2.legend(fontsize=7, ncol=4, loc="upper right")
    first = section.get("first_violation")
    fig.suptitle("Person: distance per body part and speed near the face"
                 + (f" — first violation: {first}" if first else " — no violation"))
    return fig


def fig_head_track(run, opt: FigureOptions):
    """The head track per axis: position x, y, z [m] and yaw/pitch/roll [deg], raw against
    filtered against the pose the run used."""
    from scipy.spatial.transform import Rotation

    fig = new_figure(12, 8)
    axes = fig.subplots(3, 2, sharex=True)
    tb = run.table
    t_used = tb["t_s"].to_numpy()
    used = plots._col(tb, "head")
    ht = run.head_track

    def ypr(T: np.ndarray) -> np.ndarray:
        out = np.full((len(T), 3), np.nan)
        ok = np.isfinite(T).all(axis=1)
        if ok.any():
            out[ok] = np.degrees(np.unwrap(Rotation.from_quat(T[ok, 3:]).as_euler("ZYX"),
                                           axis=0))
        return out

    used_ang = ypr(used)
    raw_ang = ypr(ht.T_base_head) if ht is not None else None
    filt_ang = ypr(ht.T_base_head_filtered) if ht is not None else None
    missing = ht.t_s[~np.isfinite(ht.T_base_head).all(axis=1)] if ht is not None else None
    end = float(ht.t_s[-1]) if ht is not None else None
    for k, name in enumerate(("x", "y", "z")):
        plots.plot_head_track_axis(
            axes[k, 0], f"head {name}", "m",
            (ht.t_s, ht.T_base_head[:, k]) if ht is not None else None,
            (ht.t_filtered_s, ht.T_base_head_filtered[:, k]) if ht is not None else None,
            (t_used, used[:, k]), missing, end, min_span=0.01)
    for k, name in enumerate(("yaw", "pitch", "roll")):
        plots.plot_head_track_axis(
            axes[k, 1], f"head {name}", "deg",
            (ht.t_s, raw_ang[:, k]) if ht is not None and raw_ang is not None else None,
            (ht.t_filtered_s, filt_ang[:, k]) if ht is not None and filt_ang is not None
            else None,
            (t_used, used_ang[:, k]), missing, end, min_span=1.0)
    axes[0, 0].legend(loc="best", fontsize=7)
    _bottom_xlabel_only(axes)
    fig.suptitle("Head track in base: raw, filtered (EMA) and used by the run"
                 + ("" if ht is not None else " — raw track not available"))
    return fig


def fig_error_tf(run, opt: FigureOptions):
    """Head-relative error at the task point and TF along the run."""
    fig = new_figure(12, 6.5)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    plots.plot_error(ax1, run.table)
    ax1.set_title("Head-relative error of the achieved pose at the task point")
    plots.plot_tf(ax2, run.table)
    ax2.set_title("Translation factor TF (1: follow the head fully) and its distance d")
    _bottom_xlabel_only([ax1, ax2])
    return fig


def fig_selection(run, opt: FigureOptions):
    """The demonstration selected at each step and, for k > 1, the blend weights."""
    k = len(run.selected_columns)
    names = run.demo_names or run.summary.inputs.demonstrations
    seen = tuple(dict.fromkeys(run.table[[c for c, _ in run.selected_columns]]
                               .to_numpy().ravel()))
    names = tuple(names) + tuple(n for n in seen if n not in names)
    fig = new_figure(12, 3.2 + (3.0 if k > 1 else 0))
    axes = np.atleast_1d(fig.subplots(2 if k > 1 else 1, 1, sharex=True))
    plots.plot_selection(axes[0], run.table, names)
    axes[0].set_title(f"Selected demonstration (eq. 2), k = {k}")
    if k > 1:
        plots.plot_weights(axes[1], run.table, names)
        axes[1].set_title(f"Blend weights of the {k} nearest demonstrations")
    _bottom_xlabel_only(axes)
    return fig


def fig_phase(run, opt: FigureOptions):
    """Phase against time; where the execution slowed or paused for the head."""
    fig = new_figure(12, 4)
    ax = fig.subplots()
    m = run.metrics
    plots.plot_phase(ax, run.table, m.get("duration_demo_s"))
    ax.set_title(f"Progress along the demonstration — held/slowed {m.get('phase_hold_s', 0):g} s,"
                 f" lagging {m.get('lagging_s', 0):g} s, completed: "
                 f"{'yes' if m.get('completed') else 'no'}")
    return fig


def fig_joints(run, opt: FigureOptions):
    """Every joint of the active arm: position against its limits, velocity against its limit."""
    names = run.arm_joints
    fig = new_figure(12, 1.7 * len(names) + 0.8)
    axes = fig.subplots(len(names), 2, sharex=True, squeeze=False)
    tb = run.table
    t = tb["t_s"].to_numpy()
    lim = run.limits
    pos = {n: i for i, n in enumerate(lim.joint_names)} if lim is not None else {}
    q_demo = demo_posture(run)
    frac = run.params.speed_fraction
    for r, name in enumerate(names):
        j = pos.get(name)
        plots.plot_joint_position(
            axes[r, 0], t, tb[f"q_{name}"].to_numpy(), name,
            lim.lower_rad[j] if j is not None else None,
            lim.upper_rad[j] if j is not None else None,
            (t, q_demo[:, r]) if q_demo is not None else None)
        plots.plot_joint_speed(axes[r, 1], t, tb[f"qd_{name}"].to_numpy(), name,
                               lim.velocity_limit_rad_s[j] if j is not None else None, frac)
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=3)
    axes[0, 1].legend(loc="upper left", fontsize=7, ncol=2)
    axes[0, 0].set_title("position [rad] (beyond the limits shaded)")
    axes[0, 1].set_title("velocity [rad/s] (± limit dashed, planning fraction dotted)")
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    fig.suptitle(f"{run.arm.capitalize()} arm joints"
                 + ("" if lim is not None else " — joint limits not available"))
    return fig


def fig_ik(run, opt: FigureOptions):
    """IK residuals per control step, unreachable waypoints marked."""
    s = run.summary.settings
    fig = new_figure(12, 5.5)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    tol_m, tol_rad = (s.pos_tol_m, s.rot_tol_rad) if s is not None else (None, None)
    plots.plot_ik_residual(ax1, run.table, "ik_pos_err_mm", "mm",
                           tol_m * 1e3 if tol_m is not None else None)
    ax1.set_title("IK position residual per control step")
    plots.plot_ik_residual(ax2, run.table, "ik_rot_err_deg", "deg",
                           round(float(np.degrees(tol_rad)), 3) if tol_rad is not None else None)
    ax2.set_title("IK rotation residual per control step")
    _bottom_xlabel_only([ax1, ax2])
    fig.suptitle(f"Inverse kinematics — {run.metrics.get('ik_failures', 0)} unreachable "
                 "waypoint(s)")
    return fig


def fig_task(run, opt: FigureOptions):
    """The task metric through the run (see :mod:`headadapt_cli.report.task`); for ``video``
    also the face centre's path in the wrist-camera image."""
    from headadapt_cli.report.task import face_in_image, task_head, task_hold, task_series

    series = task_series(run)
    head, head_kind = task_head(run)
    img = face_in_image(run, head)
    hold = task_hold(run.table)
    fig = new_figure(12, 2.6 * len(series) + 0.8 + (4.5 if img is not None else 0))
    if img is not None:
        grid = fig.add_gridspec(len(series) + 1, 1, height_ratios=[1.7] + [1] * len(series))
        plots.plot_image_path(fig.add_subplot(grid[0]), img.u_px, img.v_px, img.width_px,
                              img.height_px, (img.cx_px, img.cy_px), img.target_radius_px, hold,
                              img.t_s)
        axes = [fig.add_subplot(grid[i + 1]) for i in range(len(series))]
        fig.axes[0].set_title("Face centre in the wrist-camera image")
    else:
        axes = list(np.atleast_1d(fig.subplots(len(series), 1, sharex=True)))
    for ax, s in zip(axes, series, strict=True):
        plots.plot_series(ax, s.t_s, s.values, s.short, s.unit, hold, s.target)
        kind = {"geometry": "geometry", "task": "task metric"}.get(s.source, s.source)
        ax.set_title(f"{s.label} ({kind})")
    _bottom_xlabel_only(axes)
    against = "the true head" if head_kind == "truth" else "the head the run used"
    tm = run.summary.task_metrics or {}
    verdict = ("" if "pass" not in tm else
               f" — targets {'met' if tm['pass'] else 'not met'} (summary.json)")
    fig.suptitle(f"Task '{run.task}' through the run, against {against}{verdict}")
    if all(s.source == "geometry" for s in series):
        _note(fig, "geometry of the achieved and head poses and the task points of the settings "
                   "(this task has no metric of its own)")
    return fig


FIGURES: tuple[FigureKind, ...] = (
    FigureKind("paths", "End-effector paths and head poses",
               "3-D view and projections: demonstrations (grey), adapted target (blue, dashed), "
               "achieved (orange), head centre (green) with its axes (x nose red, y green, "
               "z blue), keep-out sphere (red).", fig_paths),
    FigureKind("head_track", "Head track: raw and filtered",
               "Each head-pose component: raw samples, the EMA the run filtered them with, and "
               "the pose used; missing samples ticked red.", fig_head_track),
    FigureKind("error_tf", "Head-relative error and TF",
               "Task-point and rotation error of the achieved pose relative to the head, and "
               "the translation factor with the distance it is taken from.", fig_error_tf),
    FigureKind("selection", "Selected demonstration",
               "The nearest demonstration at each step; for k > 1 the blend weights.",
               fig_selection),
    FigureKind("phase", "Phase and holds",
               "Progress along the demonstration; shaded where it was held or slowed for the "
               "head, or lagged at the speed limits.", fig_phase),
    FigureKind("joints", "Joints against limits",
               "Position against the URDF limits (demonstrated posture grey) and velocity "
               "against the velocity limit.", fig_joints),
    FigureKind("ik", "IK residuals",
               "Position and rotation residual per control step; unreachable waypoints as red "
               "crosses.", fig_ik),
    FigureKind("person", "Distance to the person and speed near the face",
               "Least distance of the arm's links and the held object to each body part "
               "(outside the contact zone) against the keep-out margin, and the tool's speed "
               "near the face against its cap.", fig_person),
    FigureKind("task", "Task metric",
               "Distance and angle from the tool's task point to the head's through the run.",
               fig_task),
)


# --- several runs ----------------------------------------------------------------------------

def fig_compare(runs, opt: FigureOptions):
    """Runs overlaid: head-relative error, phase, and the achieved path (top view)."""
    fig = new_figure(14, 8)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.4, 1))
    ax1, ax2 = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[1, 0])
    ax3 = fig.add_subplot(grid[:, 1])
    for run in runs:
        tb = run.table
        t = tb["t_s"].to_numpy()
        ax1.plot(t, tb["error_mm"], lw=1.2, label=run.label)
        ax2.plot(t, tb["phase"], lw=1.4, label=run.label)
        ax3.plot(tb["ee_x"], tb["ee_y"], lw=1.4, label=f"{run.label} achieved")
        ax3.plot(tb["head_x"], tb["head_y"], lw=1.5, ls=":", color=ax3.lines[-1].get_color(),
                 label=f"{run.label} head")
    ax1.set_ylabel("task-point error [mm]")
    ax1.set_xlabel("time [s]")
    ax1.set_title("Head-relative error at the task point")
    ax2.set_ylabel("phase [0–1]")
    ax2.set_xlabel("time [s]")
    ax2.set_title("Phase")
    ax3.set_xlabel("x in base [m]")
    ax3.set_ylabel("y in base [m]")
    ax3.set_aspect("equal", adjustable="datalim")
    ax3.set_title("Achieved end-effector path and head centre (top view)")
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    fig.suptitle(f"{len(runs)} runs compared")
    return fig
