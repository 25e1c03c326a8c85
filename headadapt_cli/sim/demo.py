"""The whole pipeline on simulated sample logs (``headadapt demo``, run by ``make demo``).

For each task folder of the samples (``demos/`` and ``tracks/`` logs and a ``manifest.json``,
see sample_logs/README.md): ingest the demonstrations (on the manifest's robot), build the index,
adapt to every test track (task metrics against the track's ground truth; the run folders
without their own PNG figures; the baselines beside the method on one track per task, the
``moving`` one), then one report over every run, with every run's figures (PNG only).
Everything lands under the output folder; outputs are replaced only where headadapt wrote them.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from headadapt_cli.errors import InputError
from headadapt_cli.robot import DEFAULT_ROBOT
from headadapt_cli.sim.session import TRACKER_TOPIC, TRUTH_TOPIC

if TYPE_CHECKING:
    from headadapt_cli.model import HeadTrack
    from headadapt_cli.report.build import DrawnRun
    from headadapt_cli.report.figures import FigureOptions

log = logging.getLogger(__name__)

#: the track of each task the baselines run on (a task without it: its first track); the
#: baselines tell most where the person moves, and each costs about an adapt run
BASELINE_TRACK = "moving"


@dataclass(frozen=True)
class DemoRun:
    """One adapted run of the demo: its task, track and robot, durations [s], task-point error
    [mm], IK failures and the task metric's verdict (``None``: the task has none); the mean
    task-point error over the hold [mm], and each baseline's ``(name, hold error [mm], task
    verdict)`` on the same track; the person check's flagged samples."""

    task: str
    track: str
    robot: str
    run_dir: str
    duration_s: float
    demo_s: float
    task_error_mm: float | None
    ik_failures: int
    task_pass: bool | None
    hold_error_mm: float | None = None
    baselines: tuple[tuple[str, float | None, bool | None], ...] = ()
    #: output samples the person check flagged (keep-out or near-face speed)
    person_violations: int = 0


@dataclass(frozen=True)
class DemoResult:
    runs: list[DemoRun]
    report: str
    elapsed_s: float


def head_options(manifest: dict) -> dict:
    """How to read the head from a sample's logs: the tracker topic, or the depth frames."""
    if manifest.get("tracker_topic", True):
        return {"head_topic": TRACKER_TOPIC}
    return {"head_source": "depth"}


def robot_options(manifest: dict) -> dict:
    """Which robot recorded a sample's logs: the manifest's ``robot`` (absent: Baxter's)."""
    robot = manifest.get("robot", DEFAULT_ROBOT)
    return {} if robot == DEFAULT_ROBOT else {"robot": robot}


@dataclass(frozen=True)
class DemoTask:
    """One task folder of the samples as the demo runs it: its ``label`` (the folder's name),
    the manifest's task and robot, how to read the head, its demonstration logs, its test
    tracks and their names, the track the baselines run on, and its output folder."""

    label: str
    folder: Path
    out: Path
    task: str
    robot: str
    head: dict
    demos: tuple[Path, ...]
    tracks: tuple[Path, ...]
    names: tuple[str, ...]
    beside: str

    @classmethod
    def read(cls, folder: Path, out: Path) -> DemoTask:
        manifest = json.loads((folder / "manifest.json").read_text())

        def logs(sub: str) -> tuple[Path, ...]:
            return tuple(sorted(p for p in (folder / sub).iterdir()
                                if p.suffix in (".bag", ".mcap")))

        tracks = logs("tracks")
        names = tuple(track.stem.split("-track-")[-1] for track in tracks)
        return cls(folder.name, folder, out, manifest["task"],
                   manifest.get("robot", DEFAULT_ROBOT), head_options(manifest), logs("demos"),
                   tracks, names, BASELINE_TRACK if BASELINE_TRACK in names else names[0])

    @property
    def depth(self) -> bool:
        """The head comes from the depth estimator (no head-pose topic)."""
        return "head_source" in self.head

    def run_dir(self, name: str) -> Path:
        return self.out / "runs" / name


@dataclass(frozen=True)
class DemoRunJob:
    """One adapt run of the demo: its task, track (``name``), the report's label for it, and
    whether the baselines run beside it."""

    task: DemoTask
    track: Path
    name: str
    label: str
    with_baselines: bool

    @property
    def cost(self) -> int:
        """Its relative cost, to start the longest first: an adapt run and its figures, each
        baseline about one more."""
        return 1 + 2 * self.with_baselines


def ingest_task(task: DemoTask, say: Callable[[str], None]) -> None:
    """Ingest the demonstrations of one task folder (on the manifest's robot) and index them."""
    from headadapt_cli.ingest.driver import ingest
    from headadapt_cli.ingest.options import load_options
    from headadapt_cli.pipeline import build_index_file

    robot = robot_options({"robot": task.robot})
    task.out.mkdir(parents=True, exist_ok=True)
    say(f"[{task.label}] ingest {len(task.demos)} demonstration(s) "
        f"({'depth head-pose estimator' if task.depth else 'tracker topic'})")
    ingest(task.demos, task.out / "demos.parquet",
           load_options(task=task.task, **task.head, **robot), force=True)
    build_index_file([task.out / "demos.parquet"], task.out / "demos.index", 0.1, 1, force=True)


def read_track(job: DemoRunJob) -> HeadTrack:
    """The head track of a run, as adapt reads it (the depth estimator's: as costly as the
    run, and needing none of the kernels the run compiles)."""
    from headadapt_cli.ingest.track import read_head_track_any

    return read_head_track_any(job.track, **job.task.head)


def adapt_run(job: DemoRunJob, say: Callable[[str], None],
              figures: FigureOptions | None = None,
              track: HeadTrack | None = None) -> tuple[DemoRun, DrawnRun | None]:
    """Adapt one track of an ingested task (the baselines beside it where ``with_baselines``);
    its row, and with ``figures`` the run loaded and its report figures drawn. ``track``: its
    head track already read (:func:`read_track`; read here when ``None``), handed to the
    report too."""
    from headadapt_cli.baselines import available_baselines, baseline_summaries
    from headadapt_cli.pipeline import adapt_to_dir
    from headadapt_cli.report.build import draw_run

    task, run_dir = job.task, job.task.run_dir(job.name)
    baselines = available_baselines() if job.with_baselines else ()
    say(f"[{task.label}] adapt to track '{job.name}'"
        + (f" (baselines {', '.join(baselines)} beside it)" if baselines else ""))
    # the head track read once, for the run and its figures (the depth estimator's is costly)
    track = read_track(job) if track is None else track
    # unreachable waypoints (a head leaving the demonstrated range) and the person check's
    # violations are written, flagged and counted; the run's figures are the report's
    summary = adapt_to_dir(task.out / "demos.index", job.track, run_dir, task=task.task,
                           truth_path=job.track, truth_topic=TRUTH_TOPIC, force=True,
                           allow_unreachable=True, allow_contact=True, plots=False,
                           baselines=baselines, head_track=track, **task.head)
    m = summary.metrics
    tm = summary.task_metrics or {}
    others = tuple((b, s.metrics.get("hold_error_mm"), (s.task_metrics or {}).get("pass"))
                   for b, s in baseline_summaries(run_dir).items())
    row = DemoRun(task.task, job.name, task.robot, str(run_dir), m["duration_adapted_s"],
                  m["duration_demo_s"], m["task_error_mm"], m["ik_failures"], tm.get("pass"),
                  m.get("hold_error_mm"), others,
                  int(m.get("keep_out_violations", 0))
                  + int(m.get("near_face_speed_violations", 0)))
    if figures is None:
        return row, None
    t0, cpu0 = time.perf_counter(), time.process_time()
    drawn = draw_run(run_dir, job.label, figures, track)
    log.info("[%s] track '%s' drawn for the report: %.1f s (%.1f s CPU)", task.label, job.name,
             time.perf_counter() - t0, time.process_time() - cpu0)
    return row, drawn


def warm_ik(task: DemoTask) -> None:
    """Compile the IK kernels (or load them from numba's cache) before any run, on the arm of
    ``task``'s robot (:meth:`~headadapt_cli.kinematics.ArmKinematics.warm_up`)."""
    from headadapt_cli.kinematics import ArmKinematics
    from headadapt_cli.robot import preset_robot

    ArmKinematics(preset_robot(task.robot)).warm_up()


def warm_person_check(task: DemoTask) -> None:
    """Compile the person check's kernels (or load them from numba's cache) before any run, on
    an ingested task: the control loop's question over the first steps of its first
    demonstration and the check of all its samples, as a run asks them (the default person)."""
    import numpy as np

    from headadapt_cli.index import read_index
    from headadapt_cli.kinematics import ArmKinematics
    from headadapt_cli.person import Person
    from headadapt_cli.safety import PersonCheck
    from headadapt_cli.tasks import task_params

    index = read_index(task.out / "demos.index")
    check = PersonCheck(ArmKinematics(index.robot, index.arm), task_params(task.task), index,
                        Person())
    Q = np.array(index.q_arm_rad[0], dtype=float)
    T = np.array(index.T_base_head[0], dtype=float)
    check.steps_clear(Q[:2], T[:2])
    check.check(np.asarray(index.phase, dtype=float) * float(index.duration_s[0]), Q, T)


def _timed(what: str, fn: Callable[..., Any], *args: Any) -> tuple[Any, list[str]]:
    """``fn(*args, say)`` in a worker process: its result and the lines it would have said,
    the last one its wall and CPU time."""
    said: list[str] = []
    t0, cpu0 = time.perf_counter(), time.process_time()
    out = fn(*args, said.append)
    said.append(f"{what}: {time.perf_counter() - t0:.1f} s ({time.process_time() - cpu0:.1f} s "
                "CPU)")
    return out, said


def _ingest_job(task: DemoTask) -> tuple[None, list[str]]:
    return _timed(f"[{task.label}] ingested", ingest_task, task)


def _warm_job(part: str, task: DemoTask) -> tuple[None, list[str]]:
    """A warm-up (:data:`WARM_UPS`); its lines go to the log (``-v``), not to the output."""
    what, fn = WARM_UPS[part]
    return _timed(f"[{task.label}] {what} compiled or loaded from the cache",
                  lambda t, say: fn(t), task)


#: the warm-ups, each ``(the kernels it compiles, its function)``: the IK kernels (needing no
#: ingest) and the person check's (needing an ingested task), each about half of what a run
#: compiles (60–70 s of CPU on a cold cache)
WARM_UPS: dict[str, tuple[str, Callable[[DemoTask], None]]] = {
    "ik": ("IK kernels", warm_ik), "person": ("person check kernels", warm_person_check)}


def _track_job(job: DemoRunJob) -> tuple[HeadTrack, list[str]]:
    return _timed(f"[{job.task.label}] head track '{job.name}' read",
                  lambda j, say: read_track(j), job)


def _run_job(job: DemoRunJob, figures: FigureOptions, track: HeadTrack | None
             ) -> tuple[tuple[DemoRun, DrawnRun | None], list[str]]:
    return _timed(f"[{job.task.label}] track '{job.name}' adapted and drawn",
                  lambda j, say: adapt_run(j, say, figures, track), job)


def plan_runs(tasks: list[DemoTask]) -> list[DemoRunJob]:
    """Every run of ``tasks`` in task order, each with the label the report gives it."""
    from headadapt_cli.report.build import report_labels

    pairs = [(t, track, name) for t in tasks for track, name in zip(t.tracks, t.names,
                                                                    strict=True)]
    labels = report_labels([t.run_dir(name) for t, _, name in pairs], [t.task for t, _, _ in pairs])
    return [DemoRunJob(t, track, name, label, name == t.beside)
            for (t, track, name), label in zip(pairs, labels, strict=True)]


def _run_all(tasks: list[DemoTask], say: Callable[[str], None], jobs: int | None,
             figures: FigureOptions) -> tuple[list[DemoRun], list[DrawnRun]]:
    """The rows of every run, in task and track order, and each run drawn for the report: one
    after the other, or in ``jobs`` processes (each job's lines said as it finishes).

    In processes, jobs of four kinds: a warm-up (:data:`WARM_UPS`), the ingest of a task, the
    depth estimator's head track of a run, and a run (adapted, then drawn by the same process as
    soon as it is done). The compiled kernels (IK, the person check) compile on their first use
    on a machine, cached for later runs: one process compiles the IK kernels from the start,
    another the person check's once the first task (the smallest of those with the cheapest
    run) is ingested, so that the two halves compile at once and no run compiles any of them
    again. The other jobs meanwhile need none of them: the other tasks' ingest (the depth
    estimator's kernels are its own), then the depth estimator's head tracks (once their task
    is ingested: its kernels then cached); the runs start once both warm-ups are done, the
    longest first."""
    runs = plan_runs(tasks)
    jobs = min(jobs or os.cpu_count() or 1, len(runs))
    if jobs <= 1:
        drawn: list[DrawnRun] = []
        rows = []
        for task in tasks:
            ingest_task(task, say)
            for job in (j for j in runs if j.task is task):
                row, d = adapt_run(job, say, figures)
                rows.append(row)
                if d is not None:
                    drawn.append(d)
        return rows, drawn
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

    def size(task: DemoTask) -> int:
        return sum(f.stat().st_size for f in task.folder.rglob("*") if f.is_file())

    # first the task with the cheapest run (its demonstrations warm the person check; the
    # smallest such task), then the largest ones
    lead = min(tasks, key=lambda t: (min(j.cost for j in runs if j.task is t), size(t)))
    to_ingest = [lead] + [t for t in sorted(tasks, key=size, reverse=True) if t is not lead]
    ingested: list[DemoTask] = []
    to_read = [j for j in runs if j.task.depth]
    tracks: dict[str, HeadTrack] = {}     # by run label
    waiting = list(runs)
    to_warm = list(WARM_UPS)
    log.info("the IK and person check kernels compiled (or loaded) by two warm-ups, on %s, "
             "before any run", lead.label)
    results: dict[str, tuple[DemoRun, DrawnRun | None]] = {}   # by label
    running: dict[Future, tuple[str, Any]] = {}
    kind: str
    what: Any      # a warm-up's name, a DemoTask to ingest, a DemoRunJob to run or to read
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        while to_warm or to_ingest or to_read or waiting or running:
            while len(running) < jobs:
                warmed = not to_warm and all(k != "warm" for k, _ in running.values())
                ready = [j for j in waiting if j.task in ingested
                         and (not j.task.depth or j.label in tracks)]
                readable = [j for j in to_read if j.task in ingested]
                if to_warm and (to_warm[0] == "ik" or lead in ingested):
                    kind, what = "warm", to_warm.pop(0)
                elif to_ingest:
                    kind, what = "ingest", to_ingest.pop(0)
                elif readable:
                    kind, what = "track", readable[0]
                    to_read.remove(what)
                elif ready and warmed:
                    kind, what = "run", max(ready, key=lambda j: j.cost)
                else:
                    break
                log.info("start: %s %s", kind, what if kind == "warm" else what.label)
                future: Future[tuple[Any, list[str]]]
                if kind == "run":
                    waiting.remove(what)
                    future = pool.submit(_run_job, what, figures, tracks.get(what.label))
                elif kind == "track":
                    future = pool.submit(_track_job, what)
                elif kind == "warm":
                    future = pool.submit(_warm_job, what, lead)
                else:
                    future = pool.submit(_ingest_job, what)
                running[future] = (kind, what)
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                kind, what = running.pop(future)
                out: Any
                out, said = future.result()
                for line in said:
                    (log.info if kind == "warm" else say)(line)
                if kind == "run":
                    results[what.label] = out
                elif kind == "track":
                    tracks[what.label] = out
                elif kind == "ingest":
                    ingested.append(what)
    rows = [results[j.label][0] for j in runs]
    return rows, [d for j in runs if (d := results[j.label][1]) is not None]


def run_demo(src: str | Path, out: str | Path,
             say: Callable[[str], None] = log.info, jobs: int | None = None) -> DemoResult:
    """Every task folder of ``src`` through the pipeline into ``out`` (``jobs`` processes,
    default one per core), then one report."""
    from headadapt_cli.report.build import write_report
    from headadapt_cli.report.figures import FigureOptions

    src, out = Path(src), Path(out)
    folders = sorted(p for p in src.iterdir() if (p / "manifest.json").exists()) \
        if src.is_dir() else []
    if not folders:
        raise InputError("no task folders with manifest.json (see sample_logs/README.md)",
                         path=src)
    t0 = time.perf_counter()
    tasks = [DemoTask.read(f, out / f.name) for f in folders]
    for task in tasks:
        log.info("[%s] baselines on track '%s' only", task.label, task.beside)
    # PNG only: the page embeds the PNGs
    figures = FigureOptions(svg=False)
    rows, drawn = _run_all(tasks, say, jobs, figures)
    say(f"report over {len(rows)} run(s)")
    write_report([r.run_dir for r in rows], out / "report", force=True, jobs=jobs,
                 svg=figures.svg, drawn=drawn)
    return DemoResult(rows, str(out / "report" / "index.html"), time.perf_counter() - t0)
