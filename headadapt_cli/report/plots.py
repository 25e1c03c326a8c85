"""Plot functions of one run. Each takes a matplotlib ``ax`` and the run's data, and returns ax.

``run`` is the ``trajectory.parquet`` table (pandas DataFrame) written by ``adapt``: one row per
output sample, poses in the robot ``base`` frame. Colours are the same in every figure: target
blue (dashed), achieved orange, head green, demonstrations grey, unreachable red.
"""

from __future__ import annotations

import numpy as np

from headadapt_cli.geometry import quat_rotate, quat_to_matrix

C_TARGET, C_ACHIEVED, C_HEAD, C_DEMO, C_BAD = "tab:blue", "tab:orange", "tab:green", "0.55", "red"
C_HOLD, C_LAG, C_STALE = "tab:orange", "tab:red", "0.6"
C_NEAR = "tab:purple"          # samples near the head (TF ≥ 0.99), shaded faintly
AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")   # head x (nose), y (left), z (up)
_DIM = {"x": 0, "y": 1, "z": 2}


def _col(run, prefix: str) -> np.ndarray:
    """(M, 7) pose columns ``<prefix>_x .. <prefix>_qw`` of the table."""
    return run[[f"{prefix}_{f}" for f in ("x", "y", "z", "qx", "qy", "qz", "qw")]].to_numpy()


def sample_indices(n: int, count: int) -> np.ndarray:
    """``count`` indices spread evenly over ``range(n)``, first and last included."""
    return np.unique(np.linspace(0, n - 1, max(2, min(count, n))).round().astype(int))


def shade(ax, t_s: np.ndarray, mask: np.ndarray, color: str, label: str | None = None,
          alpha: float = 0.25):
    """Shade the full height of ``ax`` where ``mask`` holds (one collection, any number of runs)."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return None
    return ax.fill_between(t_s, 0, 1, where=mask, step="post", color=color, alpha=alpha, lw=0,
                           transform=ax.get_xaxis_transform(), label=label)


# --- paths and heads --------------------------------------------------------------------------

def plot_head_axes(ax, T_base_head: np.ndarray, dims: tuple[str, ...] = ("x", "y"),
                   length_m: float = 0.05, label: str | None = "head axes (x nose, y, z)"):
    """Small axes (x red, y green, z blue) of each head pose (K, 7), projected on ``dims``
    (two of x, y, z for a 2-D ``ax``; three for a 3-D one)."""
    from matplotlib.collections import LineCollection

    T = np.atleast_2d(T_base_head)
    R = quat_to_matrix(T[:, 3:])                      # (K, 3, 3), columns = head axes in base
    idx = [_DIM[d] for d in dims]
    p = T[:, idx]
    for a, colour in enumerate(AXIS_COLOURS):
        tip = p + length_m * R[:, idx, a]
        segs = np.stack([p, tip], axis=1)
        lab = label if a == 0 else None
        if len(dims) == 3:
            from mpl_toolkits.mplot3d.art3d import Line3DCollection

            ax.add_collection3d(Line3DCollection(segs, colors=colour, linewidths=1.5, label=lab))
        else:
            # matplotlib types segments as a Sequence; an (N, 2, d) array is accepted
            ax.add_collection(LineCollection(segs, colors=colour, linewidths=1.5,  # type: ignore[arg-type]
                                             label=lab))
    return ax


def plot_keep_out(ax, centre_m: np.ndarray, radius_m: float, dims: tuple[str, ...] = ("x", "y"),
                  label: str | None = None):
    """The keep-out sphere of ``radius_m`` around ``centre_m`` (3,): a circle in a projection,
    a wire sphere in 3-D."""
    idx = [_DIM[d] for d in dims]
    c = np.asarray(centre_m, dtype=float)
    if len(dims) == 3:
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 19), np.linspace(0, np.pi, 10))
        xyz = [c[0] + radius_m * np.cos(u) * np.sin(v), c[1] + radius_m * np.sin(u) * np.sin(v),
               c[2] + radius_m * np.cos(v)]
        ax.plot_wireframe(*xyz, color=C_BAD, lw=0.4, alpha=0.35, label=label)
    else:
        from matplotlib.patches import Circle

        ax.add_patch(Circle((c[idx[0]], c[idx[1]]), radius_m, facecolor=C_BAD, alpha=0.12,
                            edgecolor=C_BAD, lw=1, ls="--", label=label))
    return ax


def plot_path_projection(ax, run, dims: tuple[str, str] = ("x", "y"),
                         demo_T_base_ee: np.ndarray | None = None,
                         keep_out: tuple[np.ndarray, float] | None = None, n_heads: int = 12,
                         legend: bool = True, demo_T_base_head: np.ndarray | None = None):
    """Demonstrated, target and achieved end-effector paths, head path and head axes, projected
    on two base axes ``dims`` [m]; ``demo_T_base_ee`` and ``demo_T_base_head`` (N, P, 7) (the
    demonstrations' heads as grey crosses at their mean position); ``keep_out`` (centre,
    radius)."""
    i, j = (_DIM[d] for d in dims)
    if demo_T_base_ee is not None:
        for n, path in enumerate(demo_T_base_ee):
            ax.plot(path[:, i], path[:, j], color=C_DEMO, lw=0.8,
                    label=f"demonstrations ({len(demo_T_base_ee)})" if n == 0 else None)
    if demo_T_base_head is not None:
        c = demo_T_base_head[..., :3].mean(axis=1)
        ax.plot(c[:, i], c[:, j], "+", color=C_DEMO, ms=8, mew=1.5, label="demonstrated heads")
    tgt, ee, head = _col(run, "target"), _col(run, "ee"), _col(run, "head")
    ax.plot(tgt[:, i], tgt[:, j], "--", color=C_TARGET, lw=1, label="adapted target")
    ax.plot(ee[:, i], ee[:, j], color=C_ACHIEVED, lw=1.5, label="achieved (FK)")
    ax.plot(head[:, i], head[:, j], color=C_HEAD, lw=1, alpha=0.7, label="head centre")
    plot_head_axes(ax, head[sample_indices(len(head), n_heads)], dims)
    if keep_out is not None:
        plot_keep_out(ax, keep_out[0], keep_out[1], dims,
                      label=f"keep-out r = {keep_out[1]:.2f} m")
    ax.set_xlabel(f"{dims[0]} in base [m]")
    ax.set_ylabel(f"{dims[1]} in base [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.grid(alpha=0.3)
    if legend:
        ax.legend(loc="best", fontsize=7)
    return ax


def plot_path_3d(ax, run, demo_T_base_ee: np.ndarray | None = None,
                 keep_out: tuple[np.ndarray, float] | None = None, n_heads: int = 12,
                 demo_T_base_head: np.ndarray | None = None):
    """The same as :func:`plot_path_projection` in 3-D (``ax`` of projection ``"3d"``)."""
    if demo_T_base_ee is not None:
        for n, path in enumerate(demo_T_base_ee):
            ax.plot(path[:, 0], path[:, 1], path[:, 2], color=C_DEMO, lw=0.8,
                    label="demonstrations" if n == 0 else None)
    if demo_T_base_head is not None:
        c = demo_T_base_head[..., :3].mean(axis=1)
        ax.plot(c[:, 0], c[:, 1], c[:, 2], "+", color=C_DEMO, ms=8, mew=1.5)
    tgt, ee, head = _col(run, "target"), _col(run, "ee"), _col(run, "head")
    ax.plot(tgt[:, 0], tgt[:, 1], tgt[:, 2], "--", color=C_TARGET, lw=1, label="adapted target")
    ax.plot(ee[:, 0], ee[:, 1], ee[:, 2], color=C_ACHIEVED, lw=1.5, label="achieved (FK)")
    ax.plot(head[:, 0], head[:, 1], head[:, 2], color=C_HEAD, lw=1, label="head centre")
    plot_head_axes(ax, head[sample_indices(len(head), n_heads)], ("x", "y", "z"), label=None)
    if keep_out is not None:
        plot_keep_out(ax, keep_out[0], keep_out[1], ("x", "y", "z"))
    pts = [ee[:, :3], head[:, :3]] + ([demo_T_base_ee[..., :3].reshape(-1, 3)]
                                      if demo_T_base_ee is not None else [])
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    if keep_out is not None:
        lo = np.minimum(lo, keep_out[0] - keep_out[1])
        hi = np.maximum(hi, keep_out[0] + keep_out[1])
    mid, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.05)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left", fontsize=7)
    return ax


def plot_ee_path(ax, run, every: int = 25):
    """Top view (x–y in ``base``) of the target and achieved end-effector paths and head poses."""
    tgt, ee, head = _col(run, "target"), _col(run, "ee"), _col(run, "head")
    ax.plot(tgt[:, 0], tgt[:, 1], "--", color=C_TARGET, lw=1, label="target")
    ax.plot(ee[:, 0], ee[:, 1], color=C_ACHIEVED, lw=1.5, label="achieved")
    fwd = quat_rotate(head[:, 3:], np.array([0.1, 0.0, 0.0]))
    sl = slice(None, None, max(1, every))
    ax.quiver(head[sl, 0], head[sl, 1], fwd[sl, 0], fwd[sl, 1], angles="xy", scale_units="xy",
              scale=1, color=C_HEAD, width=0.004, label="head (nose direction)")
    ax.plot(head[:, 0], head[:, 1], ".", color=C_HEAD, ms=2)
    ax.set_xlabel("x in base [m]")
    ax.set_ylabel("y in base [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("End-effector path and head poses (top view)")
    return ax


# --- head track -------------------------------------------------------------------------------

def plot_head_track_axis(ax, label: str, unit: str, raw: tuple[np.ndarray, np.ndarray] | None,
                         filtered: tuple[np.ndarray, np.ndarray] | None,
                         used: tuple[np.ndarray, np.ndarray], missing_t_s: np.ndarray | None = None,
                         track_end_s: float | None = None, min_span: float = 0.0):
    """One head-pose component against time [s]: raw samples (dots), the EMA filter (line),
    the pose the run used (dashed); missing samples as ticks at the bottom; the time after the
    track ended (last pose held) shaded. Each series is ``(t_s, values)``. The value axis spans
    at least ``min_span`` (so that a constant component does not show rounding noise)."""
    if raw is not None:
        ax.plot(*raw, ".", color="0.45", ms=2.5, label="raw")
    if filtered is not None:
        ax.plot(*filtered, color=C_HEAD, lw=1.4, label="filtered (EMA)")
    ax.plot(*used, "--", color="tab:purple", lw=1, label="used by the run")
    if missing_t_s is not None and len(missing_t_s):
        ax.plot(missing_t_s, np.zeros_like(missing_t_s), "|", color=C_BAD, ms=8,
                transform=ax.get_xaxis_transform(), label=f"missing ({len(missing_t_s)})")
    if track_end_s is not None and used[0][-1] > track_end_s:
        ax.axvspan(track_end_s, used[0][-1], color=C_STALE, alpha=0.2, lw=0,
                   label="after track end (held)")
    vals = np.concatenate([np.asarray(s[1], dtype=float) for s in (raw, filtered, used)
                           if s is not None])
    vals = vals[np.isfinite(vals)]
    if vals.size and min_span > 0:
        lo, hi = float(vals.min()), float(vals.max())
        if hi - lo < min_span:
            mid = (lo + hi) / 2
            ax.set_ylim(mid - min_span / 2, mid + min_span / 2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{label} [{unit}]")
    ax.grid(alpha=0.3)
    return ax


# --- errors, TF -------------------------------------------------------------------------------

def plot_head_relative_error(ax, run):
    """Head-relative error at the task point [mm] and TF against time."""
    t = run["t_s"].to_numpy()
    ax.plot(t, run["error_mm"], color="tab:red", label="task-point error [mm]")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("head-relative error [mm]")
    ax2 = ax.twinx()
    ax2.plot(t, run["tf"], color="tab:gray", lw=1, ls="--", label="TF")
    ax2.set_ylabel("translation factor TF")
    ax2.set_ylim(-0.05, 1.05)
    ax.set_title("Head-relative error and translation factor")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="upper left", fontsize=8)
    return ax


def plot_error(ax, run, tf_task: float = 0.99):
    """Head-relative task-point error [mm] (left axis) and rotation error [deg] (right axis);
    the samples near the head (TF ≥ ``tf_task``) shaded."""
    t = run["t_s"].to_numpy()
    shade(ax, t, run["tf"].to_numpy() >= tf_task, C_NEAR, f"near head (TF ≥ {tf_task:g})",
          alpha=0.07)
    ax.plot(t, run["error_mm"], color="tab:red", lw=1.3, label="task-point error [mm]")
    ax.set_ylabel("task-point error [mm]")
    ax.set_xlabel("time [s]")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(t, run["error_deg"], color="tab:purple", lw=1, ls="--", label="rotation error [deg]")
    ax2.set_ylabel("rotation error [deg]")
    return twin_legend(ax, ax2, "upper right")


def twin_legend(ax, ax2, loc: str):
    """One legend on ``ax`` for the lines of ``ax`` and its twin ``ax2``; returns ax."""
    (h1, l1), (h2, l2) = ax.get_legend_handles_labels(), ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc=loc, fontsize=7)
    return ax


def plot_tf(ax, run):
    """Translation factor TF (left) and the task-point distance d [m] it is taken from (right)."""
    t = run["t_s"].to_numpy()
    ax.plot(t, run["tf"], color="tab:gray", lw=1.5, label="TF")
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel("translation factor TF")
    ax.set_xlabel("time [s]")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(t, run["d_m"], color="tab:cyan", lw=1, ls="--", label="d [m]")
    ax2.set_ylabel("distance d [m]")
    twin_legend(ax, ax2, "lower right")
    return ax


# --- selection, phase ------------------------------------------------------------------------

def demo_weights(run, names: tuple[str, ...]) -> np.ndarray:
    """(M, N) weight of each demonstration ``names[n]`` at each sample (0 where not selected)."""
    W = np.zeros((len(run), len(names)))
    pos = {n: i for i, n in enumerate(names)}
    j = 0
    while f"demo_{j}" in run.columns:
        ids = run[f"demo_{j}"].map(pos).to_numpy()
        W[np.arange(len(run)), ids] += run[f"weight_{j}"].to_numpy()
        j += 1
    return W


def plot_selection(ax, run, names: tuple[str, ...]):
    """The nearest demonstration (``demo_0``) at each sample, switches marked."""
    t = run["t_s"].to_numpy()
    pos = {n: i for i, n in enumerate(names)}
    y = run["demo_0"].map(pos).to_numpy()
    ax.step(t, y, where="post", color="tab:blue", lw=1.5, label="nearest demonstration")
    sw = np.flatnonzero(np.diff(y)) + 1
    if sw.size:
        ax.plot(t[sw], y[sw], "o", color=C_BAD, ms=4, label=f"switch ({sw.size})")
    ax.set_yticks(range(len(names)), names)
    ax.set_ylim(-0.5, len(names) - 0.5)
    ax.set_ylabel("demonstration")
    ax.set_xlabel("time [s]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=7)
    return ax


def plot_weights(ax, run, names: tuple[str, ...]):
    """Stacked blend weights of the demonstrations against time (k > 1)."""
    t = run["t_s"].to_numpy()
    W = demo_weights(run, names)
    ax.stackplot(t, W.T, labels=names, alpha=0.8)
    ax.set_ylim(0, 1.0)
    ax.set_ylabel("blend weight")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize=7, ncol=min(4, len(names)))
    return ax


def plot_phase(ax, run, duration_demo_s: float | None):
    """Phase against time; phase holds (slowed for the head) and lagging shaded; the
    demonstration's pace (phase = t / duration) dashed."""
    from headadapt_cli.plan import FLAG_HEAD_STALE, FLAG_LAGGING, FLAG_PHASE_HOLD

    t = run["t_s"].to_numpy()
    flags = run["flags"].to_numpy()
    shade(ax, t, flags & FLAG_PHASE_HOLD, C_HOLD, "phase held / slowed", alpha=0.25)
    shade(ax, t, flags & FLAG_LAGGING, C_LAG, "lagging (at speed limits)", alpha=0.35)
    shade(ax, t, flags & FLAG_HEAD_STALE, C_STALE, "head sample stale", alpha=0.15)
    ax.plot(t, run["phase"], color="tab:blue", lw=1.8, label="phase (adapted)")
    if duration_demo_s:
        td = np.array([0.0, duration_demo_s])
        ax.plot(td, td / duration_demo_s, "--", color="k", lw=1, label="demonstration pace")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("phase [0–1]")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=7)
    return ax


# --- joints -----------------------------------------------------------------------------------

def plot_joints(ax, run, joint_names, lower, upper):
    """Each joint's position [rad] against time with its limits as dotted lines."""
    t = run["t_s"].to_numpy()
    for k, name in enumerate(joint_names):
        (line,) = ax.plot(t, run[f"q_{name}"], lw=1.2, label=name)
        ax.hlines([lower[k], upper[k]], t[0], t[-1], colors=line.get_color(), linestyles=":",
                  lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("joint position [rad]")
    ax.legend(loc="upper right", fontsize=7, ncol=4)
    ax.set_title("Joints and their limits (dotted)")
    return ax


def plot_joint_position(ax, t_s: np.ndarray, q_rad: np.ndarray, name: str,
                        lower_rad: float | None = None, upper_rad: float | None = None,
                        demo: tuple[np.ndarray, np.ndarray] | None = None):
    """One joint's position [rad] against time [s]; beyond its limits shaded red; the
    demonstrated posture at the same phase, ``demo`` = (t_s, q_rad), grey."""
    if demo is not None:
        ax.plot(*demo, color=C_DEMO, lw=1, label="demonstrated")
    ax.plot(t_s, q_rad, color="tab:blue", lw=1.3, label="adapted")
    if lower_rad is not None and upper_rad is not None:
        span = upper_rad - lower_rad
        lo = min(lower_rad, float(np.min(q_rad))) - 0.05 * span
        hi = max(upper_rad, float(np.max(q_rad))) + 0.05 * span
        ax.axhspan(lo, lower_rad, color=C_BAD, alpha=0.15, lw=0)
        ax.axhspan(upper_rad, hi, color=C_BAD, alpha=0.15, lw=0)
        ax.axhline(lower_rad, color=C_BAD, lw=0.8, ls="--", label="limits")
        ax.axhline(upper_rad, color=C_BAD, lw=0.8, ls="--")
        ax.set_ylim(lo, hi)
    ax.set_ylabel(f"{name} [rad]")
    ax.grid(alpha=0.3)
    return ax


def plot_joint_speed(ax, t_s: np.ndarray, qd_rad_s: np.ndarray, name: str,
                     limit_rad_s: float | None = None, fraction: float | None = None):
    """One joint's velocity [rad/s] against time [s], its ± limit dashed red, the planning
    fraction of it dotted."""
    ax.plot(t_s, qd_rad_s, color="tab:blue", lw=1.2, label="velocity")
    if limit_rad_s is not None:
        ax.axhline(limit_rad_s, color=C_BAD, lw=0.8, ls="--", label="limit")
        ax.axhline(-limit_rad_s, color=C_BAD, lw=0.8, ls="--")
        if fraction is not None and fraction < 1:
            for s in (1, -1):
                ax.axhline(s * fraction * limit_rad_s, color=C_BAD, lw=0.6, ls=":")
        ax.set_ylim(-1.1 * limit_rad_s, 1.1 * limit_rad_s)
        peak = float(np.max(np.abs(qd_rad_s))) / limit_rad_s
        ax.text(0.99, 0.95, f"max {peak * 100:.0f} % of limit", transform=ax.transAxes,
                ha="right", va="top", fontsize=7)
    ax.set_ylabel(f"{name} [rad/s]")
    ax.grid(alpha=0.3)
    return ax


# --- IK ---------------------------------------------------------------------------------------

def knot_rows(run) -> np.ndarray:
    """Indices of the first output sample of each control step (where ``t_plan_s`` changes)."""
    tp = run["t_plan_s"].to_numpy()
    return np.flatnonzero(np.diff(tp, prepend=tp[0] - 1.0) != 0)


def plot_ik_residual(ax, run, column: str, unit: str, tol: float | None):
    """IK residual ``column`` per control step, log scale, tolerance dashed, unreachable steps
    marked with red crosses."""
    from headadapt_cli.plan import FLAG_UNREACHABLE

    rows = knot_rows(run)
    t = run["t_s"].to_numpy()[rows]
    e = run[column].to_numpy()[rows]
    floor = 1e-6
    ax.semilogy(t, np.maximum(e, floor), color="tab:blue", lw=1, label="residual")
    bad = (run["flags"].to_numpy()[rows] & FLAG_UNREACHABLE) != 0
    if bad.any():
        ax.semilogy(t[bad], np.maximum(e[bad], floor), "x", color=C_BAD, ms=6, mew=1.5,
                    label=f"unreachable ({int(bad.sum())})")
    if tol is not None:
        ax.axhline(tol, color=C_BAD, ls="--", lw=0.8, label=f"tolerance {tol:g} {unit}")
    ax.set_ylabel(f"residual [{unit}]")
    ax.set_xlabel("time [s]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=7)
    return ax


# --- task ---------------------------------------------------------------------------------------

def plot_image_path(ax, u_px: np.ndarray, v_px: np.ndarray, width_px: int, height_px: int,
                    centre_px: tuple[float, float], target_radius_px: float,
                    hold: np.ndarray | None = None, t_s: np.ndarray | None = None):
    """A point's path in a camera image [px] (u right, v down), coloured by time where
    ``hold`` (during the task) and grey elsewhere; the image border, centre and target circle."""
    from matplotlib.patches import Circle, Rectangle

    ax.add_patch(Rectangle((0, 0), width_px, height_px, fill=False, color="k", lw=1,
                           label="image border"))
    ax.add_patch(Circle(centre_px, target_radius_px, fill=False, color="tab:green", lw=1.5,
                        ls="--", label=f"target ({target_radius_px:.0f} px)"))
    ax.plot(*centre_px, "+", color="k", ms=10)
    ax.plot(u_px, v_px, color=C_DEMO, lw=0.8, label="face centre (whole run)")
    if hold is not None and np.any(hold):
        sc = ax.scatter(u_px[hold], v_px[hold], c=t_s[hold] if t_s is not None else None, s=4,
                        cmap="viridis", label="during the hold (colour: time)")
        ax.figure.colorbar(sc, ax=ax, label="time [s]", shrink=0.8)
    ax.set_xlim(-0.05 * width_px, 1.05 * width_px)
    ax.set_ylim(1.05 * height_px, -0.05 * height_px)      # image rows grow downward
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.legend(loc="upper right", fontsize=7)
    return ax


def plot_series(ax, t_s: np.ndarray, values: np.ndarray, label: str, unit: str,
                hold: np.ndarray | None = None, target: tuple[float, float] | None = None):
    """One task figure against time: the hold (the samples the task metrics are taken over)
    shaded, a target band green."""
    if hold is not None:
        shade(ax, t_s, hold, C_NEAR, "hold (task metrics)", alpha=0.1)
    if target is not None:
        ax.axhspan(*target, color="tab:green", alpha=0.2, lw=0, label="target")
    ax.plot(t_s, values, color="tab:blue", lw=1.3, label=label)
    ax.set_ylabel(f"{label} [{unit}]" if unit else label)
    ax.set_xlabel("time [s]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=7)
    return ax


def plot_body_3d(ax, body) -> None:
    """The person's body volumes (a person.BodyPose of one sample) on a 3-D axis: the head
    ellipsoid as a wireframe, the neck, shoulders and torso as their capsules' axes."""
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(0, np.pi, 9))
    unit = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    pts = (unit * body.head_semi_axes_m) @ body.head_R[0].T + body.head_p_m[0]
    ax.plot_wireframe(pts[..., 0], pts[..., 1], pts[..., 2], color="tab:red", lw=0.4,
                      alpha=0.5)
    for k in range(body.capsule_a_m.shape[1]):
        a, b = body.capsule_a_m[0, k], body.capsule_b_m[0, k]
        ax.plot(*np.column_stack([a, b]), color="tab:red", alpha=0.35,
                lw=2 + 60 * body.capsule_radius_m[k], solid_capstyle="round",
                label="body volumes" if k == 0 else None)
