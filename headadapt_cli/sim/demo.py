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

from headadapt_cli.errors import InputError
from headadapt_cli.robot import DEFAULT_ROBOT
from headadapt_cli.sim.session import TRACKER_TOPIC, TRUTH_TOPIC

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


def run_task(task_dir: Path, out: Path, say: Callable[[str], None]) -> list[DemoRun]:
    """Ingest, index and adapt one task folder; returns one row per run."""
    from headadapt_cli.baselines import available_baselines, baseline_summaries
    from headadapt_cli.ingest.driver import ingest
    from headadapt_cli.ingest.options import load_options
    from headadapt_cli.pipeline import adapt_to_dir, build_index_file

    manifest = json.loads((task_dir / "manifest.json").read_text())
    task = manifest["task"]
    head = head_options(manifest)
    robot = robot_options(manifest)
    label = task_dir.name
    demos = sorted(p for p in (task_dir / "demos").iterdir() if p.suffix in (".bag", ".mcap"))
    tracks = sorted(p for p in (task_dir / "tracks").iterdir() if p.suffix in (".bag", ".mcap"))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    say(f"[{label}] ingest {len(demos)} demonstration(s) "
        f"({'depth head-pose estimator' if 'head_source' in head else 'tracker topic'})")
    ingest(demos, out / "demos.parquet", load_options(task=task, **head, **robot), force=True)
    build_index_file([out / "demos.parquet"], out / "demos.index", 0.1, 1, force=True)
    rows = []
    baselines = available_baselines()
    names = [track.stem.split("-track-")[-1] for track in tracks]
    beside = BASELINE_TRACK if BASELINE_TRACK in names else names[0]
    log.info("[%s] baselines (%s) on track '%s' only", label, ", ".join(baselines), beside)
    for track, name in zip(tracks, names, strict=True):
        run_dir = out / "runs" / name
        say(f"[{label}] adapt to track '{name}'")
        # unreachable waypoints (a head leaving the demonstrated range) and the person check's
        # violations are written, flagged and counted; the run's figures are the report's
        # (drawn once, there)
        summary = adapt_to_dir(out / "demos.index", track, run_dir, task=task,
                               truth_path=track, truth_topic=TRUTH_TOPIC, force=True,
                               allow_unreachable=True, allow_contact=True, plots=False,
                               baselines=baselines if name == beside else (), **head)
        m = summary.metrics
        tm = summary.task_metrics or {}
        others = tuple((b, s.metrics.get("hold_error_mm"), (s.task_metrics or {}).get("pass"))
                       for b, s in baseline_summaries(run_dir).items())
        rows.append(DemoRun(task, name, manifest.get("robot", DEFAULT_ROBOT), str(run_dir),
                            m["duration_adapted_s"], m["duration_demo_s"], m["task_error_mm"],
                            m["ik_failures"], tm.get("pass"), m.get("hold_error_mm"), others,
                            int(m.get("keep_out_violations", 0))
                            + int(m.get("near_face_speed_violations", 0))))
    say(f"[{label}] done in {time.perf_counter() - t0:.1f} s")
    return rows


def _task_collecting(args: tuple[Path, Path]) -> tuple[list[DemoRun], list[str]]:
    """:func:`run_task` in a worker process: its rows and the lines it would have said."""
    said: list[str] = []
    return run_task(*args, say=said.append), said


def _run_tasks(tasks: list[Path], out: Path, say: Callable[[str], None],
               jobs: int | None) -> list[list[DemoRun]]:
    """The rows of every task folder, in order: one after the other, or in ``jobs`` processes
    (the largest folders first; each task's lines said as it finishes)."""
    jobs = min(jobs or os.cpu_count() or 1, len(tasks))
    if jobs <= 1:
        return [run_task(t, out / t.name, say) for t in tasks]
    from concurrent.futures import ProcessPoolExecutor, as_completed

    def size(folder: Path) -> int:
        return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())

    rows: dict[Path, list[DemoRun]] = {}
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(_task_collecting, (t, out / t.name)): t
                   for t in sorted(tasks, key=size, reverse=True)}
        for future in as_completed(futures):
            rows[futures[future]], said = future.result()
            for line in said:
                say(line)
    return [rows[t] for t in tasks]


def run_demo(src: str | Path, out: str | Path,
             say: Callable[[str], None] = log.info, jobs: int | None = None) -> DemoResult:
    """Every task folder of ``src`` through the pipeline into ``out`` (``jobs`` task folders
    at a time, default one per core), then one report."""
    from headadapt_cli.report.build import write_report

    src, out = Path(src), Path(out)
    tasks = sorted(p for p in src.iterdir() if (p / "manifest.json").exists()) \
        if src.is_dir() else []
    if not tasks:
        raise InputError("no task folders with manifest.json (see sample_logs/README.md)",
                         path=src)
    t0 = time.perf_counter()
    rows: list[DemoRun] = []
    for task_rows in _run_tasks(tasks, out, say, jobs):
        rows += task_rows
    say(f"report over {len(rows)} run(s)")
    write_report([r.run_dir for r in rows], out / "report", force=True, jobs=jobs, svg=False)
    return DemoResult(rows, str(out / "report" / "index.html"), time.perf_counter() - t0)
