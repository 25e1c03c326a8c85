"""One ``adapt`` output directory, loaded for reporting: its table, summary and inputs.

The run directory must hold ``summary.json`` (schema ``headadapt.summary/1``) and
``trajectory.parquet``. The inputs the summary names — the index (demonstration paths), the raw
head track, the ground-truth head track (simulated logs), the URDF (joint limits, wrist camera)
— are read when they are still there; when one is gone or unreadable the report goes on without
it and :attr:`RunData.missing` says what is not shown.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from headadapt_cli.errors import HeadadaptError, InputError, SchemaError
from headadapt_cli.summary import RunSummary

if TYPE_CHECKING:
    import pandas as pd

    from headadapt_cli.model import HeadTrack
    from headadapt_cli.tasks import TaskParams

#: summary.json's inputs.urdf for a preset's own URDF: ``example-robot-data <robot>``
DEFAULT_URDF_PREFIX = "example-robot-data "
DEFAULT_URDF_NAME = DEFAULT_URDF_PREFIX + "baxter"
_REQUIRED_COLUMNS = ("t_s", "phase", "tf", "error_mm", "error_deg", "flags", "demo_0", "weight_0",
                     "ee_x", "target_x", "head_x")


@dataclass(frozen=True)
class JointLimits:
    """The active arm's joint names and limits: positions [rad], speeds [rad/s], shapes (7,)."""

    joint_names: tuple[str, ...]
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    velocity_limit_rad_s: np.ndarray


@dataclass(frozen=True)
class RawHeadTrack:
    """The head track the run was adapted to, as read, and its EMA as the run filtered it.

    ``t_s`` (N,) [s]; ``T_base_head`` (N, 7), NaN rows where the head was missing;
    ``t_filtered_s`` (M,) the valid sample times and ``T_base_head_filtered`` (M, 7) eq. 1 there.
    """

    source: str
    t_s: np.ndarray
    T_base_head: np.ndarray
    t_filtered_s: np.ndarray
    T_base_head_filtered: np.ndarray


@dataclass(frozen=True)
class RunData:
    """Everything the report shows of one run.

    ``table``: trajectory.parquet (pandas DataFrame, one row per output sample, frame ``base``);
    ``summary``: summary.json; ``demo_names``/``demo_T_base_ee`` (N, P, 7)/``demo_T_base_head``
    (N, P, 7)/``demo_q_arm_rad`` (N, P, 7)/``demo_phase`` (P,) from the index, or ``None``;
    ``head_track`` and ``truth_track`` (the true head, when the run had one) or ``None``;
    ``limits`` or ``None``; ``T_base_cam`` (M, 7) the wrist camera at each sample (FK of the
    table's joints; ``video`` runs only) or ``None``; ``missing``: one sentence per input that
    could not be used.
    """

    path: Path
    label: str
    summary: RunSummary
    table: pd.DataFrame
    demo_names: tuple[str, ...] | None
    demo_phase: np.ndarray | None
    demo_T_base_ee: np.ndarray | None  # noqa: N815 (frames in the name)
    demo_T_base_head: np.ndarray | None  # noqa: N815
    demo_q_arm_rad: np.ndarray | None
    head_track: RawHeadTrack | None
    truth_track: RawHeadTrack | None
    limits: JointLimits | None
    T_base_cam: np.ndarray | None  # noqa: N815
    missing: tuple[str, ...]

    @property
    def metrics(self) -> dict:
        """The flat figures of summary.json (``metrics``)."""
        return self.summary.metrics

    @property
    def arm(self) -> str:
        return self.summary.arm

    @property
    def task(self) -> str:
        return self.summary.task

    @property
    def params(self) -> TaskParams:
        """The task parameters the run used (settings.params of summary.json)."""
        return self.summary.params

    @property
    def arm_joints(self) -> tuple[str, ...]:
        """The active arm's joint names, from the table's ``qd_*`` columns."""
        return tuple(c[3:] for c in self.table.columns if c.startswith("qd_"))

    @property
    def selected_columns(self) -> list[tuple[str, str]]:
        """``(demo_j, weight_j)`` column pairs, j = 0 .. k−1."""
        k = 0
        while f"demo_{k}" in self.table.columns:
            k += 1
        return [(f"demo_{j}", f"weight_{j}") for j in range(k)]


def _resolve(name: str | None, run_dir: Path) -> Path | None:
    """``name`` as given (absolute or relative to the working directory), else beside the run."""
    if not name:
        return None
    p = Path(name)
    if p.exists() or p.is_absolute():
        return p
    for base in (run_dir, run_dir.parent):
        if (base / p).exists():
            return base / p
    return p


def read_summary(run_dir: Path) -> RunSummary:
    path = run_dir / "summary.json"
    if not path.is_file():
        raise InputError("not an adapt output directory (no summary.json)", path=run_dir)
    try:
        obj = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise SchemaError(f"unreadable summary.json ({err})", path=path) from err
    return RunSummary.from_json(obj, source=path)


def read_table(run_dir: Path):
    import pandas as pd

    path = run_dir / "trajectory.parquet"
    if not path.is_file():
        raise InputError("not an adapt output directory (no trajectory.parquet)", path=run_dir)
    try:
        table = pd.read_parquet(path)
    except Exception as err:  # pyarrow raises several types for a damaged file
        raise SchemaError(f"unreadable trajectory table ({type(err).__name__}: {err})",
                          path=path) from err
    lacking = [c for c in _REQUIRED_COLUMNS if c not in table.columns]
    if lacking:
        raise SchemaError(f"trajectory table lacks column(s) {', '.join(lacking)}", path=path)
    if len(table) < 2:
        raise SchemaError("trajectory table has fewer than 2 samples", path=path)
    return table


def _load_index(summary: RunSummary, run_dir: Path, arm: str, missing: list[str]):
    from headadapt_cli.index import read_index

    path = _resolve(summary.inputs.index, run_dir)
    if path is None:
        missing.append("demonstration paths not shown: summary.json names no index file")
        return None
    if not path.is_file():
        missing.append(f"demonstration paths not shown: index file {path} is missing")
        return None
    try:
        index = read_index(path, _run_robot(summary, run_dir))
    except HeadadaptError as err:
        missing.append(f"demonstration paths not shown: {err}")
        return None
    expected = list(summary.inputs.demonstrations) or None
    if expected is not None and list(index.names) != list(expected):
        missing.append(f"demonstration paths not shown: index file {path} now holds other "
                       "demonstrations than the run used")
        return None
    return index.names, index.phase, index.T_base_ee, index.T_base_head, \
        index.q_rad[..., index.robot.arm_slice(arm)]


def _load_head_track(summary: RunSummary, run_dir: Path, missing: list[str],
                     key: str = "head_track",
                     what: str = "raw head track", required: bool = True,
                     given: HeadTrack | None = None) -> RawHeadTrack | None:
    from headadapt_cli.adapt import AdaptSettings
    from headadapt_cli.headtrack import HeadSampler
    from headadapt_cli.ingest.track import read_head_track_any

    inputs = summary.inputs
    path = _resolve(getattr(inputs, key), run_dir)
    if path is None and not required:
        return None
    if path is None or not path.exists():
        missing.append(f"{what} not shown: "
                       + (f"file {path} is missing" if path else "summary.json names none"))
        return None
    # a log is read with the options the run used, where summary.json records them
    options = ({"head_topic": inputs.head_topic, "head_source": inputs.head_source}
               if key == "head_track" else {"head_topic": inputs.truth_topic})
    options = {k: v for k, v in options.items() if v}
    try:
        track = given if given is not None else read_head_track_any(path, **options)
    except HeadadaptError as err:
        missing.append(f"{what} not shown: {err}")
        return None
    clock = summary.clock
    if key != "head_track" and clock.truth_alignment:
        # the truth in the clock of the run's head track, as adapt put it there
        shift_ns = int(clock.truth_alignment["shift_ns"])
        track = track.in_clock(shift_ns, clock.head_track_origin_ns)
    settings = summary.settings or AdaptSettings(params=summary.params)
    sampler = HeadSampler.from_track(track, settings.alpha, settings.max_gap_s)
    return RawHeadTrack(source=str(path), t_s=track.t_s, T_base_head=track.T_base_head,
                        t_filtered_s=sampler.t_s, T_base_head_filtered=sampler.T_base_head_filtered)


def _run_robot(summary: RunSummary, run_dir: Path):
    """The robot the run used (a RobotSpec): its preset, with the URDF file the run named."""
    from headadapt_cli.robot import DEFAULT_ROBOT, preset_robot

    name = str((summary.robot or {}).get("name", DEFAULT_ROBOT))
    spec = preset_robot(name)
    urdf = summary.inputs.urdf or DEFAULT_URDF_NAME
    path = None if urdf.startswith(DEFAULT_URDF_PREFIX) else _resolve(urdf, run_dir)
    return spec if path is None else spec.with_urdf(path)


def _load_kinematics(summary: RunSummary, run_dir: Path, arm: str, table, missing: list[str]
                     ) -> tuple[JointLimits | None, np.ndarray | None]:
    from headadapt_cli.kinematics import ArmKinematics

    try:
        kin = ArmKinematics(_run_robot(summary, run_dir), arm)
    except HeadadaptError as err:
        missing.append(f"joint limits and wrist camera not shown: {err}")
        return None, None
    limits = JointLimits(tuple(kin.joint_names), np.array(kin.lower_rad),
                         np.array(kin.upper_rad), np.array(kin.velocity_limit_rad_s))
    T_base_cam = None
    if summary.spec is not None and summary.spec.needs_hand_camera:
        try:
            q = table[[f"q_{n}" for n in kin.joint_names]].to_numpy()
            T_base_cam = kin.hand_camera_poses(q, summary.params.task_point_ee)
        except HeadadaptError as err:
            missing.append(f"wrist-camera image not shown: {err}")
    return limits, T_base_cam


def load_run(run_dir: str | Path, label: str | None = None,
             head_track: HeadTrack | None = None) -> RunData:
    """Read one ``adapt`` output directory (see the module docstring); ``head_track``: the raw
    head track the run was adapted to, as adapt read it (not read again: the depth estimator's
    track costs as much as the run)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError("no such run directory", path=run_dir)
    summary = read_summary(run_dir)
    table = read_table(run_dir)
    arm = summary.arm
    missing: list[str] = []
    demos = _load_index(summary, run_dir, arm, missing)
    head = _load_head_track(summary, run_dir, missing, given=head_track)
    truth = _load_head_track(summary, run_dir, missing, "truth", "ground-truth head track",
                             required=False)
    limits, T_base_cam = _load_kinematics(summary, run_dir, arm, table, missing)
    names, phase, ee, heads, q = demos if demos is not None else (None,) * 5
    return RunData(path=run_dir, label=label or run_dir.resolve().name, summary=summary,
                   table=table, demo_names=names, demo_phase=phase, demo_T_base_ee=ee,
                   demo_T_base_head=heads, demo_q_arm_rad=q, head_track=head,
                   truth_track=truth, limits=limits, T_base_cam=T_base_cam,
                   missing=tuple(missing))


def run_labels(paths: list[Path], tasks: list[str] | None = None) -> list[str]:
    """Short, distinct labels for the runs: directory names; where a name repeats and the runs'
    ``tasks`` are given, every label is ``<task>/<name>`` (``book/moving``); numbered where
    they still repeat."""
    names = [Path(p).resolve().name or str(p) for p in paths]
    if tasks is not None and len(set(names)) < len(names):
        names = [f"{t}/{n}" for t, n in zip(tasks, names, strict=True)]
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if names.count(n) == 1 else f"{n}#{seen[n]}")
    return out
