"""``headadapt batch`` throughput: 24 adapt jobs on 1 and 2 local processes and on a Dask
LocalCluster of 1 and 2 worker processes (one thread each).

Each measurement is one ``headadapt batch`` process over a manifest of 24 head tracks (3 s,
30 Hz) against one demonstration set (ingested and indexed once before: those jobs are skipped
as done). Prints jobs per second, the speed-up at 2 workers (target >= 1.8x) and Dask's
overhead per job against the local pool at the same number of workers. The Dask workers are
started before the batch and warmed by one batch, as a standing cluster is; the local pool's
start (fork, libraries imported once in the parent) is counted. Run:
``.venv/bin/python bench/bench_batch.py``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]  # this checkout's headadapt, also for the workers

from test_logs_samples import make_recording, write_recording, write_track_csv  # noqa: E402

N_TRACKS = 24
# (the synthetic scene of tests/scenario.py has no body below its head in mind: no person check)
ADAPT = ('rate = 50\ncontrol-rate = 10\nno-plots = true\nallow-unreachable = true\n'
         'no-person-check = true\n')


def _inputs(d: Path) -> Path:
    (d / "logs").mkdir(parents=True)
    (d / "tracks").mkdir()
    for i in range(3):
        write_recording(d / "logs" / f"book_0{i}.bag", "ros1-bag",
                        make_recording(duration_s=3.0 + 0.3 * i))
    tracks = []
    for i in range(N_TRACKS):
        write_track_csv(d / "tracks" / f"t{i:02d}.csv",
                        make_recording(duration_s=3.0, head_offset_s=0.05 * i))
        tracks.append(f'[[tracks]]\nname = "t{i:02d}"\ndemos = "book"\n'
                      f'head_track = "tracks/t{i:02d}.csv"\n')
    manifest = d / "bench.toml"
    manifest.write_text('[ingest]\nhead-topic = "/head_pose"\n\n[adapt]\n' + ADAPT +
                        '\n[demos.book]\nlogs = ["logs/book_*.bag"]\n\n' + "\n".join(tracks))
    return manifest


def _batch(manifest: Path, out: Path, *args: str) -> tuple[float, float]:
    """Seconds of one batch that runs the 24 adapt jobs (earlier runs and their records
    removed; ingest and index kept as done), and the mean CPU seconds of its adapt jobs."""
    shutil.rmtree(out / "runs", ignore_errors=True)
    record = out / "batch.json"
    if record.exists():
        data = json.loads(record.read_text())
        data["jobs"] = {k: v for k, v in data["jobs"].items() if not k.startswith("adapt:")}
        record.write_text(json.dumps(data))
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "headadapt_cli", "batch", str(manifest), "-o",
                          str(out), "--json", *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        sys.exit(f"batch failed ({res.returncode}): {res.stderr}")
    result = json.loads(res.stdout)
    if result["counts"]["done"] not in (N_TRACKS, N_TRACKS + 2):
        sys.exit(f"unexpected job counts {result['counts']}")
    cpu = [j["cpu_s"] for j in result["jobs"] if j["command"] == "adapt"]
    return wall, sum(cpu) / len(cpu)


def main() -> None:
    from distributed import LocalCluster

    tmp = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    try:
        manifest = _inputs(tmp / "in")
        out = tmp / "out"
        _batch(manifest, out, "--jobs", "1")  # ingest and index, once
        local = {n: _batch(manifest, out, "--jobs", str(n)) for n in (1, 2)}
        load_before = os.getloadavg()[0]
        dask = {}
        for n in (1, 2):
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                              host="127.0.0.1", dashboard_address=None,
                              worker_dashboard_address=None, silence_logs=40) as cluster:
                _batch(manifest, out, "--scheduler", cluster.scheduler_address)  # warm-up
                dask[n] = _batch(manifest, out, "--scheduler", cluster.scheduler_address)
        for name, runs in (("local pool", local), ("Dask LocalCluster", dask)):
            (w1, c1), (w2, c2) = runs[1], runs[2]
            r1, r2 = N_TRACKS / w1, N_TRACKS / w2
            print(f"batch, {name}: {N_TRACKS} adapt jobs: 1 worker {w1:.1f} s ({r1:.2f} jobs/s, "
                  f"{c1:.2f} CPU s per job), 2 workers {w2:.1f} s ({r2:.2f} jobs/s, {c2:.2f} CPU "
                  f"s per job): speed-up {r2 / r1:.2f}x (target >= 1.8x)")
        load = max(load_before, os.getloadavg()[0])
        cores = os.cpu_count() or 1
        print(f"batch: load average {load:.1f} on {cores} core(s)" +
              (": the machine is busy with other work, the wall-clock figures (speed-up, "
               "overhead) are not representative" if load > cores else ""))
        for n in (1, 2):
            over = (dask[n][0] - local[n][0]) / N_TRACKS
            print(f"batch: Dask overhead against the local pool at {n} worker(s): "
                  f"{over * 1e3:+.0f} ms per job")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
