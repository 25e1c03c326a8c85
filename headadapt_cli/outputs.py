"""Writers of an adapted run: joints.csv, trajectory.parquet, trajectory.mcap, summary.json, PNGs.

``write_run`` fills a directory that appears complete or not at all (``atomic.atomic_dir``).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from headadapt_cli.atomic import ADAPT_RUN, atomic_dir
from headadapt_cli.model import ARM_JOINTS, POSE_FIELDS
from headadapt_cli.robot import RobotSpec, baxter_robot
from headadapt_cli.summary import RunSummary

log = logging.getLogger(__name__)

#: Baxter SDK joint CSV header (joint_recorder.py / joint_trajectory_file_playback.py)
SDK_CSV_COLUMNS = ("time", *ARM_JOINTS["left"], "left_gripper", *ARM_JOINTS["right"],
                   "right_gripper")


def sdk_joint_table(t_s: np.ndarray, q_all_rad: np.ndarray, gripper_pct: np.ndarray,
                    robot: RobotSpec | None = None):
    """The joint CSV as a DataFrame: time [s], angles [rad], grippers [0–100] in
    :attr:`RobotSpec.joint_csv_columns` (default Baxter: the SDK's layout, ``SDK_CSV_COLUMNS``;
    a single-arm robot: ``time,<joint names>,gripper``)."""
    import pandas as pd

    robot = baxter_robot() if robot is None else robot
    cols = {"time": t_s}
    for i, (arm, g) in enumerate(zip(robot.arms, robot.gripper_columns, strict=True)):
        cols.update(dict(zip(arm.joint_names, q_all_rad[:, robot.arm_slice(arm.name)].T)))
        cols[g] = gripper_pct[:, i]
    return pd.DataFrame(cols, columns=list(robot.joint_csv_columns))


def trajectory_table(result, index):
    """Per output sample: time, joints, target/achieved/head poses, selection, phase, TF, flags."""
    import pandas as pd

    plan, timed, smp = result.plan, result.timed, result.samples
    robot = index.robot
    k = timed.knot
    cols: dict[str, object] = {"t_s": timed.t_s, "t_plan_s": plan.t_s[k],
                               "t_track_s": smp.t_track_s}
    cols.update({f"q_{n}": c for n, c in zip(robot.all_joint_names, result.q_all_rad.T)})
    names = robot.arm(result.arm).joint_names
    cols.update({f"qd_{n}": c for n, c in zip(names, timed.qd_rad_s.T)})
    for prefix, T in (("target", smp.T_base_ee_target), ("ee", result.T_base_ee_achieved),
                      ("head", smp.T_base_head)):
        cols.update({f"{prefix}_{f}": c for f, c in zip(POSE_FIELDS, T.T)})
    cols.update(dict(zip(robot.gripper_columns, result.gripper_pct.T)))
    cols["phase"] = plan.phase[k]
    cols["tf"] = plan.tf[k]
    cols["d_m"] = plan.d_m[k]
    for j in range(plan.selected.shape[1]):
        cols[f"demo_{j}"] = [index.names[i] for i in plan.selected[k, j]]
        cols[f"weight_{j}"] = plan.weights[k, j]
    cols["error_mm"] = smp.error_m * 1e3
    cols["error_deg"] = np.degrees(smp.error_rad)
    cols["ik_pos_err_mm"] = plan.ik_pos_err_m[k] * 1e3
    cols["ik_rot_err_deg"] = np.degrees(plan.ik_rot_err_rad[k])
    cols["in_hold"] = smp.in_hold
    cols["flags"] = plan.flags[k]
    if result.person is not None:
        cols.update(result.person.columns())
        cols["flags"] = plan.flags[k] | result.person.sample_flags()
    return pd.DataFrame(cols)


def write_plots(out: Path, table, kin) -> list[str]:
    """The run's PNG figures; returns their file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from headadapt_cli.report import plots

    figures = {
        "ee_path.png": lambda ax: plots.plot_ee_path(ax, table),
        "joints.png": lambda ax: plots.plot_joints(ax, table, kin.joint_names, kin.lower_rad,
                                                   kin.upper_rad),
        "head_relative_error.png": lambda ax: plots.plot_head_relative_error(ax, table),
    }
    for name, draw in figures.items():
        fig, ax = plt.subplots(figsize=(8, 5), dpi=100)
        draw(ax)
        fig.tight_layout()
        fig.savefig(out / name)
        plt.close(fig)
    return list(figures)


def finite_json(obj: object) -> object:
    """``obj`` with every non-finite float (NaN, ±inf) replaced by ``None``, so that it is valid
    JSON (which has no NaN); dicts, lists and tuples are walked, numpy scalars made Python."""
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def dumps_json(obj: object, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`finite_json` ``(obj)``: always valid JSON, ``null`` for NaN."""
    return json.dumps(finite_json(obj), allow_nan=False, **kwargs)


def write_json(path: Path, obj: dict) -> None:
    """``obj`` as valid JSON (non-finite numbers as ``null``) at ``path``."""
    path.write_text(dumps_json(obj, indent=2, sort_keys=False) + "\n")


#: the folder of a run directory that holds one run directory per baseline
BASELINES_DIR = "baselines"


def _write_run_files(out: Path, result, index, kin, summary: RunSummary, plots: bool) -> None:
    """The files of one run (the method's, or a baseline's) into the directory ``out``."""
    from headadapt_cli.trajectory_mcap import write_trajectory_mcap

    sdk_joint_table(result.timed.t_s, result.q_all_rad, result.gripper_pct,
                    index.robot).to_csv(out / "joints.csv", index=False, float_format="%.6f")
    table = trajectory_table(result, index)
    table.to_parquet(out / "trajectory.parquet", index=False)
    write_trajectory_mcap(out / "trajectory.mcap", result, table, index.robot)
    if plots:
        summary = summary.replace(plots=tuple(write_plots(out, table, kin)))
    write_json(out / "summary.json", summary.to_json())


def write_run(outdir: str | Path, result, index, kin, summary: RunSummary, force: bool = False,
              plots: bool = True, baselines: tuple = ()) -> Path:
    """Write every output of an adapted run into ``outdir`` (complete or not at all), each of
    ``baselines`` (``(name, AdaptResult, RunSummary)``) into ``outdir/baselines/<name>/`` with
    the same files but the PNGs (the report draws the baselines beside the method), inside the
    same claim and rename."""
    outdir = Path(outdir)
    with atomic_dir(outdir, force=force, kind=ADAPT_RUN) as tmp:
        _write_run_files(tmp, result, index, kin, summary, plots)
        for name, b_result, b_summary in baselines:
            sub = tmp / BASELINES_DIR / name
            sub.mkdir(parents=True)
            _write_run_files(sub, b_result, index, kin, b_summary, plots=False)
        written = sorted(p.name for p in tmp.iterdir())
    log.info("wrote %s: %s", outdir, ", ".join(written))
    return outdir
