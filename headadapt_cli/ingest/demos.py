"""Demonstrations of one log: the arm's streams (a log's or a Baxter joint CSV's), the head
(the log's own, or a ``--head-track`` aligned to the log's clock), then, on header stamps:

- the demonstrating arm is the one given, or (``auto``) the one that moves most (joint path
  ≥ ``MOTION_RATIO`` times the other's), else the one whose tool stays closer to the head;
- one clock at ``rate_hz`` over the time both the head and the arm were recorded; joints and
  gripper interpolated linearly, poses by lerp + slerp; ``T_base_ee`` from ``endpoint_state``
  or, when absent, forward kinematics of the joints (where both exist their disagreement is
  reported);
- the head filtered with the EMA of METHOD.md (``alpha``), restarted after a detection gap
  longer than ``max_gap_s``; samples inside such a gap are interpolated between the filtered
  values at its edges and reported;
- ``split``: ``gripper`` cuts one demonstration per grasp (closing to opening of the arm's
  gripper, padded by ``split_pad_s``), or ``A:B,C:D`` time ranges [s from the first stamp].

A head track given as a file is used in its own clock, as the joint stamps are
(:mod:`headadapt_cli.clock`): the two are aligned on their overlap, and ranges that do not
overlap are an error naming both files, unless ``head_time_offset_s`` states the offset or
``align="start"`` lines up the starts. The arm chosen and why, the alignment and the gaps
found are logged at INFO.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.clock import Alignment, align
from headadapt_cli.errors import InputError, UsageError
from headadapt_cli.geometry import ema_filter, normalize_poses, pose_distance, resample_poses
from headadapt_cli.ingest.options import IngestOptions, parse_ranges
from headadapt_cli.ingest.source import (
    ARM_ROLES,
    LogData,
    clean_head,
    default_task,
    log_stem,
    read_log,
)
from headadapt_cli.logs.head import HeadSamples
from headadapt_cli.logs.series import Series, clean
from headadapt_cli.model import Demonstration, HeadTrack
from headadapt_cli.robot import RobotSpec, baxter_robot

log = logging.getLogger(__name__)

MOTION_RATIO = 1.5
#: end-effector disagreement (endpoint_state vs forward kinematics) worth a warning
EE_WARN_M, EE_WARN_RAD = 0.005, np.deg2rad(2.0)
NS = 1_000_000_000


@dataclass(frozen=True)
class ArmStreams:
    """The robot side of one log: joints (N, J) in ``robot.all_joint_names`` order [rad],
    endpoint poses per arm (N, 7), gripper per arm (N, 1) [%], all on stamps [ns]."""

    joints: Series | None
    endpoint: dict[str, Series | None]
    gripper: dict[str, Series | None]
    robot: RobotSpec = dataclasses.field(default_factory=baxter_robot)

    def has_joints(self, arm: str) -> bool:
        return self.joints is not None and int(np.count_nonzero(
            np.isfinite(self.joints.values[:, self.robot.arm_slice(arm)]).all(axis=1))) >= 2

    def has_arm(self, arm: str) -> bool:
        ep = self.endpoint.get(arm)
        return self.has_joints(arm) or (ep is not None and len(ep) >= 2)

@dataclass(frozen=True)
class LogReport:
    """What ingesting one log did: its demonstrations, choices, counts and warnings."""

    path: str
    container: str
    demos: list[str]
    arm: str = ""
    arm_reason: str = ""
    head_source: str = ""
    head_topic: str | None = None
    head_frames: list[str] = field(default_factory=list)
    ee_source: str = ""
    ee_disagreement: dict[str, float] | None = None
    topics: dict[str, str | None] = field(default_factory=dict)
    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    gaps: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    salvage: dict[str, Any] | None = None
    head_track: str | None = None
    head_alignment: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def demos_from_log(path: str | Path, options: IngestOptions, *,
                   head_track: HeadTrack | None = None, name: str | None = None,
                   progress: Callable[[float], None] | None = None
                   ) -> tuple[list[Demonstration], LogReport]:
    """Demonstrations of one log (any container or a Baxter joint CSV) and its report."""
    from headadapt_cli.logs import CSV_KIND, detect_kind

    path, kind = detect_kind(path)
    warnings: list[str] = []
    counts: dict[str, Any] = {}
    salvage = None
    alignment: Alignment | None = None
    if kind == CSV_KIND:
        if head_track is None:
            raise UsageError("a Baxter joint CSV has no head pose: give --head-track FILE",
                             path=path)
        arm = _csv_streams(path, options.robot_spec)
        alignment = _align_track(head_track, arm, path, options)
        head = _track_samples(head_track, alignment)
        topics: dict[str, str | None] = {"joints": "(joint CSV)"}
    else:
        data = read_log(path, options, head=head_track is None, arm=True, progress=progress)
        s = data.streams
        arm = ArmStreams(s.joints, s.endpoint, _grippers(s, options.robot_spec),
                         options.robot_spec)
        if not any(x is not None and len(x) for x in (arm.joints, *arm.endpoint.values())):
            raise InputError(_no_arm_message(data), path=path)
        if head_track is None:
            assert data.head is not None  # read with head=True
            head = data.head
        else:
            alignment = _align_track(head_track, arm, path, options)
            head = _track_samples(head_track, alignment)
        counts.update(s.counts)
        if s.joint_layouts:
            counts["joint_layouts"] = {str(k): v for k, v in s.joint_layouts.items()}
        warnings += data.skipped + s.stats.warnings()
        salvage = dataclasses.asdict(s.stats.salvage) if s.stats.salvage else None
        kind, topics = data.kind, data.topics
    counts["head"] = dict(head.counts)
    demos, info = build_demonstrations(name or log_stem(path), options.task or default_task(path),
                                       str(path), arm, head, options)
    report = LogReport(
        path=str(path), container=kind, demos=[d.name for d in demos], arm=info["arm"],
        arm_reason=info["arm_reason"], head_source=head.source, head_topic=head.topic,
        head_frames=list(head.frames), ee_source=info["ee_source"],
        ee_disagreement=info["ee_disagreement"], topics=topics, counts=counts,
        gaps=info["gaps"], warnings=warnings + info["warnings"], salvage=salvage,
        head_track=None if head_track is None else head_track.source,
        head_alignment=None if alignment is None else alignment.to_dict())
    return demos, report

def _no_arm_message(data: LogData) -> str:
    """Why a log gave no joint state and no endpoint_state: absent, or nothing decoded."""
    stats = data.streams.stats
    roles = [r for r in ARM_ROLES if data.topics.get(r)]
    failed = [f"{data.topics[r]}: {stats.undecodable[data.topics[r]]} message(s) did not decode"
              for r in roles if stats.undecodable.get(data.topics[r])]
    if failed:
        return "no usable joint state or endpoint_state (" + "; ".join(failed) + ")"
    have = ", ".join(str(data.topics[r]) for r in roles) or "no arm topic"
    return f"no joint state and no endpoint_state message ({have})"

def _arm_span(arm: ArmStreams) -> tuple[int, int, str]:
    """(first, last) stamp [ns] of the arm's joint and endpoint streams, and their topic."""
    series = [s for s in (arm.joints, *arm.endpoint.values()) if s is not None and len(s)]
    if not series:
        raise InputError("no joint state and no endpoint_state message")
    return (int(min(s.t_ns[0] for s in series)), int(max(s.t_ns[-1] for s in series)),
            series[0].topic)

def _align_track(track: HeadTrack, arm: ArmStreams, path: Path,
                 options: IngestOptions) -> Alignment:
    """The head track's times in the log's clock (see the module docstring)."""
    start, end, topic = _arm_span(arm)
    name = f"{path} ({topic})" if topic and not topic.startswith("(") else str(path)
    alignment = align((start, end), name, track.span_ns, f"head track {track.source}",
                      mode=options.align, offset_s=options.head_time_offset_s,
                      offset_option="--head-time-offset", align_option="--align start",
                      min_overlap_ns=int(NS / options.rate_hz))
    log.info("%s: head track %s shifted by %+.3f s (--align %s, --head-time-offset %g s); "
             "overlap %.3f-%.3f s", path, track.source, alignment.shift_ns / NS, alignment.mode,
             alignment.offset_s, alignment.overlap_start_ns / NS, alignment.overlap_end_ns / NS)
    return alignment

def _grippers(streams, robot: RobotSpec) -> dict[str, Series | None]:
    """Gripper [%] per arm: EndEffectorState, else the finger (gripper) joints."""
    out = {}
    for i, arm in enumerate(robot.arm_names):
        g = streams.gripper.get(arm)
        if g is None and streams.fingers is not None:
            ok = np.isfinite(streams.fingers.values[:, i])
            if ok.any():
                g = Series(streams.fingers.topic + " (fingers)", streams.fingers.t_ns[ok],
                           streams.fingers.values[ok, i:i + 1], {})
        out[arm] = g
    return out

def _csv_streams(path: Path, robot: RobotSpec) -> ArmStreams:
    from headadapt_cli.logs.baxter_csv import read_joint_csv

    data = read_joint_csv(path, robot)
    t_ns = np.round(data.t_s * NS).astype(np.int64)
    joints = clean("(joint CSV)", t_ns, data.q_rad)
    gripper = {}
    for i, (arm, col) in enumerate(zip(robot.arm_names, robot.gripper_columns, strict=True)):
        ok = np.isfinite(data.gripper_pct[:, i])
        gripper[arm] = (clean(f"(joint CSV) {col}", t_ns[ok], data.gripper_pct[ok, i])
                        if ok.any() else None)
    return ArmStreams(joints, {a: None for a in robot.arm_names}, gripper, robot)

def _track_samples(track: HeadTrack, alignment: Alignment) -> HeadSamples:
    t_ns = track.t_clock_ns + alignment.shift_ns
    return HeadSamples(t_ns, np.asarray(track.T_base_head, dtype=float), "head-track", None,
                       (), dict(track.counts))

def _rel_s(t_ns: int, origin_ns: int) -> float:
    return (int(t_ns) - int(origin_ns)) * 1e-9

def _valid(series: Series | None, cols: slice | None = None) -> Series | None:
    """``series`` without rows that are NaN (in ``cols``), or ``None`` if fewer than 2 remain."""
    if series is None:
        return None
    v = series.values if cols is None else series.values[:, cols]
    ok = np.isfinite(v).all(axis=1)
    if np.count_nonzero(ok) < 2:
        return None
    return Series(series.topic, series.t_ns[ok], v[ok], series.counts)

def _valid_values(series: Series | None, cols: slice | None = None) -> NDArray:
    """The values of :func:`_valid` ``(series, cols)``, for a series already found to have them."""
    valid = _valid(series, cols)
    assert valid is not None  # checked by ArmStreams.has_joints / has_arm
    return valid.values


def _interp(series: Series | None, t_grid: NDArray[np.int64], width: int) -> NDArray:
    """Columns of ``series`` linearly interpolated at ``t_grid`` (held at the ends); NaN columns
    where the series has no value."""
    out = np.full((len(t_grid), width), np.nan)
    if series is None:
        return out
    base = t_grid[0]
    x = (t_grid - base).astype(float)
    xs = (series.t_ns - base).astype(float)
    for k in range(width):
        ok = np.isfinite(series.values[:, k])
        if ok.any():
            out[:, k] = np.interp(x, xs[ok], series.values[ok, k])
    return out

def _poses_at(series: Series, t_ns: NDArray[np.int64]) -> NDArray:
    """Poses of ``series`` (valid rows) at ``t_ns`` by lerp + slerp, held at the ends."""
    base = series.t_ns[0]
    T, _ = normalize_poses(series.values)
    ok = np.isfinite(T).all(axis=1)
    return resample_poses((series.t_ns[ok] - base) * 1e-9, T[ok], (t_ns - base) * 1e-9)

def _fk(robot: RobotSpec, arm: str, q_arm: NDArray) -> NDArray:
    from headadapt_cli.kinematics import ArmKinematics

    return ArmKinematics(robot, arm).fk_batch(q_arm)

def _tool_positions(arm: ArmStreams, side: str, options: IngestOptions) -> NDArray:
    """(N, 3) the tool positions of ``side``: its endpoint_state, else FK of its joints."""
    ep = _valid(arm.endpoint.get(side))
    if ep is not None:
        return ep.values[:, :3]
    return _fk(arm.robot, side, _valid_values(arm.joints, arm.robot.arm_slice(side)))[:, :3]


def _path_length(values: NDArray) -> float:
    return float(np.linalg.norm(np.diff(values, axis=0), axis=1).sum()) if len(values) > 1 else 0.0

def _unwrapped(arm: ArmStreams, side: str) -> ArmStreams:
    """``arm`` with the continuous joints of ``side`` unwrapped (a log may wrap them at ±π)."""
    from headadapt_cli.kinematics import ArmKinematics

    if arm.joints is None:
        return arm
    kin = ArmKinematics(arm.robot, side)
    if not kin.continuous.any():
        return arm
    sl = arm.robot.arm_slice(side)
    values = arm.joints.values.copy()
    values[:, sl] = kin.unwrap(values[:, sl])
    log.debug("continuous joint(s) %s unwrapped", ", ".join(
        n for n, c in zip(kin.joint_names, kin.continuous) if c))
    return dataclasses.replace(arm, joints=Series(arm.joints.topic, arm.joints.t_ns, values,
                                                  arm.joints.counts))


def _choose_arm(arm: ArmStreams, head: Series, options: IngestOptions,
                path: str) -> tuple[str, str]:
    if options.arm != "auto":
        if not arm.has_arm(options.arm):
            raise InputError(f"--arm {options.arm}: the log has no joint states or "
                             f"endpoint_state of the {options.arm} arm", path=path)
        return options.arm, "given"
    arms = arm.robot.arm_names
    present = [a for a in arms if arm.has_arm(a)]
    if not present:
        raise InputError("no joint states or endpoint_state of "
                         + ("the arm's joints " + ", ".join(arm.robot.all_joint_names)
                            if arm.robot.single_arm else "either arm"), path=path)
    if len(present) == 1:
        return present[0], ("the robot's arm" if arm.robot.single_arm
                            else "the only arm recorded")
    if all(arm.has_joints(a) for a in arms):
        motion = {a: _path_length(_valid_values(arm.joints, arm.robot.arm_slice(a)))
                  for a in arms}
        unit = "rad of joint travel"
    else:  # tool travel: from endpoint_state, or forward kinematics where an arm has none
        motion = {a: _path_length(_tool_positions(arm, a, options)) for a in arms}
        unit = "m of tool travel"
    hi, lo = sorted(arms, key=lambda a: -motion[a])
    if motion[hi] > 0 and motion[hi] >= MOTION_RATIO * motion[lo]:
        return hi, f"moves most ({motion[hi]:.2f} vs {motion[lo]:.2f} {unit})"
    dist = {a: _mean_head_distance(arm, a, head, options) for a in arms}
    near, far = sorted(arms, key=lambda a: dist[a])
    return near, (f"both arms move alike ({motion[hi]:.2f} vs {motion[lo]:.2f} {unit}); closer "
                  f"to the head ({dist[near]:.2f} vs {dist[far]:.2f} m)")

def _mean_head_distance(arm: ArmStreams, side: str, head: Series,
                        options: IngestOptions) -> float:
    """Mean distance [m] between the tool of ``side`` and the head, at up to 200 head times."""
    t = head.t_ns[np.linspace(0, len(head) - 1, min(200, len(head))).astype(int)]
    ep = _valid(arm.endpoint.get(side))
    if ep is not None:
        T_ee = _poses_at(ep, t)
    else:
        sl = arm.robot.arm_slice(side)
        q = _valid(arm.joints, sl)
        T_ee = _fk(arm.robot, side, _interp(q, t, sl.stop - sl.start))
    return float(np.linalg.norm(T_ee[:, :3] - _poses_at(head, t)[:, :3], axis=1).mean())

def _gap_list(name: str, t_ns: NDArray[np.int64], origin: int, max_gap_s: float) -> list[dict]:
    dt = np.diff(t_ns) * 1e-9
    idx = np.flatnonzero(dt > max_gap_s)
    return [{"stream": name, "start_s": round(_rel_s(t_ns[i], origin), 6),
             "length_s": round(float(dt[i]), 6)} for i in idx]

def _head_gaps(t_src: NDArray[np.int64], t_grid: NDArray[np.int64], max_gap_s: float) -> NDArray:
    """Grid samples that fall strictly inside a gap of the head detections > ``max_gap_s``."""
    i = np.clip(np.searchsorted(t_src, t_grid, side="right") - 1, 0, len(t_src) - 2)
    span = (t_src[i + 1] - t_src[i]) * 1e-9
    inside = (t_grid > t_src[i]) & (t_grid < t_src[i + 1])
    return inside & (span > max_gap_s)

def _filter_head(t_s: NDArray, T: NDArray, in_gap: NDArray, options: IngestOptions) -> NDArray:
    """EMA (eq. 1) restarted after gaps; samples inside a gap interpolated between the filtered
    values at its edges (demonstrations carry a complete head)."""
    T = T.copy()
    T[in_gap] = np.nan
    F = ema_filter(t_s, T, options.alpha, options.max_gap_s)
    ok = np.isfinite(F).all(axis=1)
    if not ok.any():
        return F
    if not ok.all():
        F = resample_poses(t_s[ok], F[ok], t_s)
    return F

def _gripper_segments(g: NDArray, warnings: list[str]) -> list[tuple[int, int]]:
    """Index ranges where the gripper is closed (hysteresis at 35 % / 65 % of its range)."""
    ok = np.isfinite(g)
    if not ok.any():
        raise UsageError("--split gripper: the demonstrating arm has no gripper state")
    lo_v, hi_v = float(np.nanmin(g)), float(np.nanmax(g))
    if hi_v - lo_v < 20.0:
        warnings.append(f"--split gripper: the gripper moves only {hi_v - lo_v:.1f} %; kept as "
                        "one demonstration")
        return [(0, len(g))]
    lo, hi = lo_v + 0.35 * (hi_v - lo_v), lo_v + 0.65 * (hi_v - lo_v)
    g = np.where(ok, g, np.interp(np.arange(len(g)), np.flatnonzero(ok), g[ok]))
    closed = g[0] < lo
    start = 0  # where the open segment began (read only while closed)
    out = []
    for i, v in enumerate(g):
        if not closed and v < lo:
            closed, start = True, i
        elif closed and v > hi:
            closed = False
            out.append((start, i + 1))
    if closed:
        out.append((start, len(g)))
    return out

def _segments(options: IngestOptions, t_rel_s: NDArray, g_arm: NDArray,
              warnings: list[str]) -> list[tuple[int, int]]:
    """Index ranges [i0, i1) of the demonstrations on the clock."""
    n = len(t_rel_s)
    if options.split is None:
        return [(0, n)]
    if options.split == "gripper":
        pad = int(round(options.split_pad_s * options.rate_hz))
        raw = [(max(0, a - pad), min(n, b + pad)) for a, b in _gripper_segments(g_arm, warnings)]
    else:
        raw = []
        for lo, hi in parse_ranges(options.split):
            idx = np.flatnonzero((t_rel_s >= lo - 1e-9) & (t_rel_s <= hi + 1e-9))
            if len(idx) == 0:
                warnings.append(f"--split {lo:g}:{hi:g}: no sample in that range "
                                f"(the log spans {t_rel_s[0]:.3f}-{t_rel_s[-1]:.3f} s)")
                continue
            raw.append((int(idx[0]), int(idx[-1]) + 1))
    out = []
    for a, b in raw:
        duration = (b - 1 - a) / options.rate_hz
        if b - a < 2 or duration < options.min_duration_s:
            warnings.append(f"split piece at {t_rel_s[a]:.3f} s lasts {max(duration, 0):.3f} s "
                            f"(< {options.min_duration_s:g} s): dropped")
            continue
        out.append((a, b))
    if not out:
        raise InputError(f"--split {options.split}: no demonstration left")
    return out

def build_demonstrations(name: str, task: str, source: str, arm: ArmStreams, head: HeadSamples,
                         options: IngestOptions) -> tuple[list[Demonstration], dict[str, Any]]:
    """Demonstrations on one clock from the streams of one log (see the module docstring)."""
    warnings: list[str] = []
    path = Path(source)
    head_t, head_T, _ = clean_head(head, path)
    ok = np.isfinite(head_T).all(axis=1)
    hv = Series(head.topic or head.source, head_t[ok], head_T[ok], {})
    side, reason = _choose_arm(arm, hv, options, source)
    log.info("%s: %s arm (%s)", source, side, reason)
    robot = arm.robot
    arm = _unwrapped(arm, side)
    joints = _valid(arm.joints, robot.arm_slice(side))
    if joints is None:
        raise InputError(f"no joint states of the {side} arm (the demonstration needs its "
                         "joints)", path=path)
    ep = _valid(arm.endpoint.get(side))
    ref = ep if ep is not None else joints
    origin = min(int(hv.t_ns[0]), int(ref.t_ns[0]), int(joints.t_ns[0]))
    t0, t1 = max(hv.t_ns[0], ref.t_ns[0]), min(hv.t_ns[-1], ref.t_ns[-1])
    step_ns = NS / options.rate_hz
    if t1 - t0 < step_ns:
        raise InputError(
            f"head ({hv.topic}) spans {_rel_s(hv.t_ns[0], origin):.3f}-"
            f"{_rel_s(hv.t_ns[-1], origin):.3f} s and arm ({ref.topic}) "
            f"{_rel_s(ref.t_ns[0], origin):.3f}-{_rel_s(ref.t_ns[-1], origin):.3f} s: they do "
            "not overlap in time", path=path, topic=hv.topic, time_s=_rel_s(t0, origin))
    n = int(np.floor((t1 - t0) / step_ns)) + 1
    t_grid = t0 + np.round(np.arange(n) * step_ns).astype(np.int64)
    q = _interp(arm.joints, t_grid, len(robot.all_joint_names))
    grip = np.column_stack([_interp(arm.gripper.get(a), t_grid, 1) for a in robot.arm_names])
    q_side = q[:, robot.arm_slice(side)]
    if ep is None:
        T_ee, ee_source = _fk(robot, side, q_side), "forward kinematics"
        disagreement = None
    else:
        T_ee, ee_source = _poses_at(ep, t_grid), ep.topic
        fk = _fk(robot, side, q_side)
        dp, dr = pose_distance(T_ee, fk)
        disagreement = {"median_m": float(np.median(dp)), "max_m": float(dp.max()),
                        "median_rad": float(np.median(dr)), "max_rad": float(dr.max())}
        if disagreement["median_m"] > EE_WARN_M or disagreement["median_rad"] > EE_WARN_RAD:
            warnings.append(f"{ep.topic} and forward kinematics of the joints disagree by "
                            f"{1000 * disagreement['median_m']:.1f} mm / "
                            f"{np.rad2deg(disagreement['median_rad']):.1f} deg (median): "
                            "check --urdf")
    log.info("%s: end-effector poses from %s", source, ee_source)
    in_gap = _head_gaps(hv.t_ns, t_grid, options.max_gap_s)
    H = _poses_at(hv, t_grid)
    gaps = _gap_list(hv.topic, hv.t_ns, origin, options.max_gap_s)
    gaps += _gap_list(joints.topic, joints.t_ns, origin, options.max_gap_s)
    if ep is not None:
        gaps += _gap_list(ep.topic, ep.t_ns, origin, options.max_gap_s)
    if in_gap.any():
        warnings.append(f"head: {int(in_gap.sum())} sample(s) inside detection gaps longer than "
                        f"{options.max_gap_s:g} s were interpolated; the filter restarts after "
                        "each gap")
    for g in gaps:
        if g["stream"] != hv.topic:
            warnings.append(f"{g['stream']}: no sample for {g['length_s']:.3f} s at "
                            f"{g['start_s']:.3f} s (interpolated)")
    for g in gaps:
        log.info("%s: gap of %.3f s in %s at %.3f s (longer than --max-gap %g s)", source,
                 g["length_s"], g["stream"], g["start_s"], options.max_gap_s)
    t_rel = (t_grid - origin) * 1e-9
    segments = _segments(options, t_rel, grip[:, robot.arm_index(side)], warnings)
    demos = []
    for k, (a, b) in enumerate(segments):
        t_s = (t_grid[a:b] - t_grid[a]) * 1e-9
        demo_name = name if len(segments) == 1 else f"{name}_{k + 1:02d}"
        demos.append(Demonstration(
            name=demo_name, task=task, source=source, arm=side, t_s=t_s,
            T_base_head=_filter_head(t_s, H[a:b], in_gap[a:b], options),
            T_base_ee=T_ee[a:b], q_rad=q[a:b], gripper_pct=grip[a:b], robot=robot))
    info = {"arm": side, "arm_reason": reason, "ee_source": ee_source,
            "ee_disagreement": disagreement, "gaps": gaps, "warnings": warnings,
            "start_s": _rel_s(t0, origin)}
    return demos, info

