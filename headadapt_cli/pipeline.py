"""Orchestrators behind the commands: file in, file out, one function per command."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from headadapt_cli import __version__
from headadapt_cli.atomic import ADAPT_RUN, claim_output, holds_outputs
from headadapt_cli.clock import DEFAULT_ALIGN, align
from headadapt_cli.errors import PersonContactError, UnreachableError, UsageError
from headadapt_cli.summary import RunClock, RunInputs, RunSummary

if TYPE_CHECKING:
    from headadapt_cli.adapt import AdaptOverrides
    from headadapt_cli.model import HeadTrack
    from headadapt_cli.robot import RobotChoice, RobotSpec


def _abs(path: str | Path) -> str:
    """An absolute path, so the run's inputs can be found from anywhere (e.g. by ``report``)."""
    return str(Path(path).resolve())


@holds_outputs
def build_index_file(demosets: Sequence[str | Path], out: str | Path, beta_m_per_rad: float,
                     knn_k: int, force: bool = False,
                     robot: RobotChoice | RobotSpec | None = None) -> dict:
    """``headadapt index``: read demonstration sets, align by phase, write the index. ``robot``:
    the command line's (``None``: the one the sets record)."""
    from headadapt_cli.index import INDEX, build_index, write_index
    from headadapt_cli.model import read_demoset
    from headadapt_cli.robot import RobotChoice

    if isinstance(robot, RobotChoice):
        robot.check()
    claim_output(out, kind=INDEX, force=force, inputs=demosets)
    demos = [d for path in demosets for d in read_demoset(path, robot)]
    index = build_index(demos, beta_m_per_rad=beta_m_per_rad, knn_k=knn_k)
    write_index(out, index)
    return {"index": str(out), "demonstrations": list(index.names), "arm": index.arm,
            "robot": index.robot.name,
            "tasks": sorted(set(index.tasks)), "phase_points": len(index.phase),
            "durations_s": [round(float(x), 3) for x in index.duration_s],
            "beta_m_per_rad": index.beta_m_per_rad, "k": index.knn_k}


@holds_outputs
def adapt_to_dir(index_path: str | Path, head_track_path: str | Path, outdir: str | Path, *,
                 task: str | None = None, overrides: AdaptOverrides | None = None,
                 urdf: str | None = None, robot: RobotChoice | None = None,
                 force: bool = False, allow_unreachable: bool = False, plots: bool = True,
                 progress: Callable[[float], None] | None = None,
                 truth_path: str | Path | None = None, head_topic: str | None = None,
                 head_source: str | None = None, truth_topic: str | None = None,
                 truth_align: str = DEFAULT_ALIGN, truth_time_offset_s: float = 0.0,
                 person_check: bool = True, person_file: str | Path | None = None,
                 allow_contact: bool = False, baselines: Sequence[str] = (),
                 head_track: HeadTrack | None = None) -> RunSummary:
    """``headadapt adapt``: index + head track -> output directory; returns the summary.

    Raises UnreachableError (after writing nothing) when IK failed on some waypoint, unless
    ``allow_unreachable``; then the outputs are written and the failures are in the summary.
    The truth is put in the head track's clock (:func:`headadapt_cli.clock.align`: as recorded,
    or ``truth_align="start"``, plus ``truth_time_offset_s``); the outputs are stamped in it.
    ``overrides``: what the user chose; β and k default to the index's, the rest to the task
    preset and :class:`~headadapt_cli.adapt.AdaptSettings`. ``robot``: the command line's robot
    options (``urdf`` a shorthand for its ``--urdf``); the index's robot by default, and an index
    built for another robot or URDF is refused.
    The person check (``person_check``; body and limits from ``person_file``, a TOML, else the
    adult default) raises PersonContactError (exit 5, after writing nothing) on the first
    keep-out or near-face speed violation, unless ``allow_contact``: then the outputs are
    written with the violating samples flagged. ``baselines`` (names of
    :data:`headadapt_cli.baselines.BASELINES`) are run on the same index and head track, through
    the same person check (a baseline's violations are counted in its summary, never refused),
    and written into ``outdir/baselines/<name>/``; their unreachable waypoints never stop the
    run. ``head_track``: the track of ``head_track_path`` already read (with ``head_topic`` and
    ``head_source``; the demo hands the one it estimated to the report too), else read here.
    """
    from headadapt_cli.adapt import AdaptOverrides, adapt
    from headadapt_cli.index import read_index
    from headadapt_cli.ingest.track import read_head_track_any
    from headadapt_cli.kinematics import ArmKinematics
    from headadapt_cli.outputs import write_run
    from headadapt_cli.person import load_person
    from headadapt_cli.robot import RobotChoice
    from headadapt_cli.safety import PersonCheck
    from headadapt_cli.tasks import PRESETS, task_params

    outdir = Path(outdir)
    choice = robot if robot is not None else RobotChoice()
    if urdf is not None:
        choice = dataclasses.replace(choice, urdf=Path(urdf))
    choice.check()
    claim_output(outdir, kind=ADAPT_RUN, force=force,
                 inputs=(index_path, head_track_path, truth_path, choice.urdf,
                         choice.robot_file, person_file))
    person = load_person(person_file) if person_check else None
    index = read_index(index_path, choice)
    if task is None:
        known = [t for t in dict.fromkeys(index.tasks) if t in PRESETS]
        task = known[0] if known else "generic"
    chosen = (overrides or AdaptOverrides()).or_defaults(knn_k=index.knn_k,
                                                         beta_m_per_rad=index.beta_m_per_rad)
    params = chosen.task_params(task_params(task))
    if params.knn_k > index.n_demos:
        raise UsageError(f"--k {params.knn_k} exceeds the {index.n_demos} demonstrations")
    settings = chosen.settings(params)
    track = head_track if head_track is not None else \
        read_head_track_any(head_track_path, head_topic=head_topic, head_source=head_source)
    truth, truth_alignment = None, None
    if truth_path is not None:
        raw = read_head_track_any(truth_path, head_topic=truth_topic)
        truth_alignment = align(track.span_ns, f"head track {head_track_path}", raw.span_ns,
                                f"truth {truth_path}", mode=truth_align,
                                offset_s=truth_time_offset_s,
                                offset_option="--truth-time-offset", align_option="--align start")
        truth = raw.in_clock(truth_alignment.shift_ns, track.t_origin_ns)
    kin = ArmKinematics(index.robot, index.arm)
    check = None if person is None else PersonCheck(kin, settings.params, index, person)
    result = adapt(index, track, settings, kin, progress, truth, check)
    summary = RunSummary(
        **{k: v for k, v in result.metrics.items() if k != "schema"},
        version=__version__,
        inputs=RunInputs(index=_abs(index_path), head_track=_abs(head_track_path),
                         truth=None if truth_path is None else _abs(truth_path),
                         head_topic=head_topic, head_source=head_source,
                         truth_topic=truth_topic if truth_path is not None else None,
                         urdf=(_abs(index.robot.urdf_path)
                               if choice.urdf or choice.robot_file or choice.arm_joints
                               else f"example-robot-data {index.robot.name}"),
                         demonstrations=tuple(index.names)),
        arm=index.arm, robot=index.robot.record(), task=task, settings=settings,
        clock=RunClock(head_track_origin_ns=int(track.t_origin_ns),
                       truth_alignment=(None if truth_alignment is None
                                        else truth_alignment.to_dict())))
    failures = summary.metrics["ik_failures"]
    if failures and not allow_unreachable:
        ik = summary.ik
        raise UnreachableError(
            f"{failures} waypoint(s) unreachable within {settings.pos_tol_m * 1e3:g} mm / "
            f"{settings.rot_tol_rad:g} rad (first at t={ik['times_s'][0]:.2f} s, worst residual "
            f"{ik['max_pos_err_mm']:.1f} mm); nothing written (use --allow-unreachable to write "
            "the best effort)", path=head_track_path)
    first = result.person.first if result.person is not None else None
    if first is not None and not allow_contact:
        raise PersonContactError(
            f"{first.kind} violation: {first.describe()}; nothing written (use --allow-contact "
            "to write it with the violating samples flagged)", path=head_track_path)
    written = _baseline_runs(baselines, index, track, settings, kin, truth, summary, check)
    write_run(outdir, result, index, kin, summary, force=force, plots=plots, baselines=written)
    return summary


def _baseline_runs(names: Sequence[str], index, track, settings, kin, truth,
                   summary: RunSummary, person=None) -> tuple:
    """``(name, AdaptResult, RunSummary)`` of each baseline, its summary the method's inputs and
    settings with the baseline's own figures."""
    if not names:
        return ()
    from headadapt_cli.baselines import run_baselines

    out = []
    for run, result in run_baselines(names, index, track, settings, kin, truth, person):
        metrics = {k: v for k, v in result.metrics.items() if k != "schema"}
        out.append((run.name, result, summary.replace(**metrics, baseline=run.settings)))
    return tuple(out)
