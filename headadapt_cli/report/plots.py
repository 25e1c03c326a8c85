"""Plot functions of one run. Each takes a matplotlib ``ax`` and the run's table, and returns ax.

``run`` is the ``trajectory.parquet`` table (pandas DataFrame) written by ``adapt``.
"""

from __future__ import annotations

import numpy as np


def plot_ee_path(ax, run, every: int = 25):
    """Top view (x–y in ``base``) of the target and achieved end-effector paths and head poses."""
    ax.plot(run["target_x"], run["target_y"], "--", color="tab:blue", lw=1, label="target")
    ax.plot(run["ee_x"], run["ee_y"], color="tab:orange", lw=1.5, label="achieved")
    hx, hy = run["head_x"].to_numpy(), run["head_y"].to_numpy()
    from headadapt_cli.geometry import quat_rotate

    q = run[["head_qx", "head_qy", "head_qz", "head_qw"]].to_numpy()
    fwd = quat_rotate(q, np.array([0.1, 0.0, 0.0]))
    sl = slice(None, None, every)
    ax.quiver(hx[sl], hy[sl], fwd[sl, 0], fwd[sl, 1], angles="xy", scale_units="xy", scale=1,
              color="tab:green", width=0.004, label="head (nose direction)")
    ax.plot(hx, hy, ".", color="tab:green", ms=2)
    ax.set_xlabel("x in base [m]")
    ax.set_ylabel("y in base [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("End-effector path and head poses (top view)")
    return ax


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
