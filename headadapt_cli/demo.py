"""``make demo``: the whole pipeline on ``sample_logs/``: ``python -m headadapt_cli.demo IN OUT``.

For each task folder of IN (``demos/`` and ``tracks/`` logs, see sample_logs/README.md):
ingest the demonstrations, build the index, adapt to every test track (task metrics against the
track's ground truth), then one report over every run. Everything lands under OUT.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

from headadapt_cli.errors import HeadadaptError
from headadapt_cli.sim.session import TRACKER_TOPIC, TRUTH_TOPIC


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def head_options(manifest: dict) -> dict:
    """How to read the head from a sample's logs: the tracker topic, or the depth frames."""
    if manifest.get("tracker_topic", True):
        return {"head_topic": TRACKER_TOPIC}
    return {"head_source": "depth"}


def run_task(task_dir: Path, out: Path) -> list[dict]:
    """Ingest, index and adapt one task folder; returns one row per run."""
    from headadapt_cli.ingest import ingest, load_options
    from headadapt_cli.pipeline import adapt_to_dir, build_index_file

    manifest = json.loads((task_dir / "manifest.json").read_text())
    task = manifest["task"]
    head = head_options(manifest)
    demos = sorted(p for p in (task_dir / "demos").iterdir() if p.suffix in (".bag", ".mcap"))
    tracks = sorted(p for p in (task_dir / "tracks").iterdir() if p.suffix in (".bag", ".mcap"))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    _log(f"[{task}] ingest {len(demos)} demonstration(s) "
         f"({'depth head-pose estimator' if 'head_source' in head else 'tracker topic'})")
    ingest(demos, out / "demos.parquet", load_options(task=task, **head), force=True)
    build_index_file([out / "demos.parquet"], out / "demos.index", 0.1, 1, force=True)
    rows = []
    for track in tracks:
        name = track.stem.split("-track-")[-1]
        run_dir = out / "runs" / name
        _log(f"[{task}] adapt to track '{name}'")
        # unreachable waypoints (a head leaving the demonstrated range) are written and counted
        summary = adapt_to_dir(out / "demos.index", track, run_dir, task=task,
                               truth_path=track, truth_topic=TRUTH_TOPIC, force=True,
                               allow_unreachable=True, **head)
        m = summary["metrics"]
        tm = summary.get("task_metrics") or {}
        rows.append({"task": task, "track": name, "run": str(run_dir),
                     "duration_s": m["duration_adapted_s"], "demo_s": m["duration_demo_s"],
                     "task_error_mm": m["task_error_mm"], "ik_failures": m["ik_failures"],
                     "task_pass": tm.get("pass")})
    _log(f"[{task}] done in {time.perf_counter() - t0:.1f} s")
    return rows


def main(argv: list[str]) -> int:
    src = Path(argv[0] if argv else "sample_logs")
    out = Path(argv[1] if len(argv) > 1 else "out")
    tasks = sorted(p for p in src.iterdir() if (p / "manifest.json").exists()) if src.is_dir() \
        else []
    if not tasks:
        _log(f"headadapt demo: no task folders with manifest.json in {src}")
        return 1
    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    rows = []
    try:
        for task_dir in tasks:
            rows += run_task(task_dir, out / task_dir.name)
        runs = [r["run"] for r in rows]
        report = _report(runs, out / "report")
    except HeadadaptError as err:
        _log(f"headadapt demo: error: {err}")
        return err.exit_code
    print(f"\n{'task':8} {'track':8} {'adapted s':>9} {'demo s':>7} {'task err mm':>11} "
          f"{'IK fail':>7}  task metric")
    for r in rows:
        err = "n/a" if r["task_error_mm"] is None else f"{r['task_error_mm']:.1f}"
        verdict = {True: "pass", False: "FAIL", None: "-"}[r["task_pass"]]
        print(f"{r['task']:8} {r['track']:8} {r['duration_s']:9.2f} {r['demo_s']:7.2f} "
              f"{err:>11} {r['ik_failures']:7d}  {verdict}")
    print(f"\nDone in {time.perf_counter() - t0:.0f} s. Look at:")
    print(f"  {out}/<task>/runs/<track>/joints.csv          Baxter joint trajectories")
    print(f"  {out}/<task>/runs/<track>/trajectory.mcap     open in Foxglove")
    print(f"  {out}/<task>/runs/<track>/summary.json, *.png  figures and metrics")
    print(f"  {report}                  the report of every run")
    return 0


def _report(runs: list[str], out: Path) -> str:
    """The HTML report over ``runs``."""
    from headadapt_cli.report.build import write_report

    _log(f"report over {len(runs)} run(s)")
    write_report(runs, out, force=True)
    return str(out / "index.html")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
