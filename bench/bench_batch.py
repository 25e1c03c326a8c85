"""``headadapt batch`` throughput: 24 adapt jobs on 1 and 2 local processes and on a Dask
LocalCluster of 1 and 2 worker processes (one thread each).

Each measurement is one ``headadapt batch`` process over a manifest of 24 head tracks (3 s,
30 Hz) against one demonstration set (ingested and indexed once before: those jobs are skipped
as done). For each it prints the jobs per second while the jobs run (from the first job's start
to the last one's end, by the jobs' own start stamps), the speed-up at 2 workers (target >=
1.8x), the mean CPU seconds per job, the whole batch's wall time (process start, the manifest,
preparing the workers, the jobs) and the load average beside each. For the local pool also the
CPU the batch process and its workers spent outside the jobs (the parent must stay idle while
its workers run), against a batch with nothing to do. First, the machine's own ceiling: CPU
seconds of a fixed numeric loop alone and with a second copy beside it (two vCPUs that share a
physical core slow each other, and no batch scales past that). Dask's overhead per job is
against the local pool at the same number of workers. Run: ``.venv/bin/python
bench/bench_batch.py``; its figures mean something on an otherwise quiet machine only (the load
average printed beside each, against the number of cores).
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from datetime import datetime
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


@dataclass(frozen=True)
class Run:
    """One batch: wall time [s] of the process, of its jobs (first start to last end), mean
    CPU [s] per job, CPU [s] of the batch process and its children outside the jobs, load."""

    wall_s: float
    jobs_s: float
    cpu_per_job_s: float
    outside_cpu_s: float
    load: float

    def rate(self) -> float:
        return N_TRACKS / self.jobs_s


def _load() -> float:
    return os.getloadavg()[0]


def _batch(manifest: Path, out: Path, *args: str, redo: bool = True) -> Run:
    """One batch that runs the 24 adapt jobs (earlier runs and their records removed; ingest
    and index kept as done); ``redo=False``: the batch with nothing left to do."""
    if redo:
        shutil.rmtree(out / "runs", ignore_errors=True)
        record = out / "batch.json"
        if record.exists():
            data = json.loads(record.read_text())
            data["jobs"] = {k: v for k, v in data["jobs"].items() if not k.startswith("adapt:")}
            record.write_text(json.dumps(data))
    load = _load()
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "headadapt_cli", "batch", str(manifest), "-o",
                             str(out), "--json", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    stdout, stderr = proc.communicate()
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"batch failed ({proc.returncode}): {stderr}")
    result = json.loads(stdout)
    adapt = [j for j in result["jobs"] if j["command"] == "adapt"]
    done = [j for j in adapt if j["status"] == "done"]
    if len(done) != (N_TRACKS if redo else 0):
        sys.exit(f"unexpected job counts {result['counts']}")
    if not redo:
        return Run(wall, 0.0, 0.0, _children_cpu(), max(load, _load()))
    starts = [datetime.fromisoformat(j["started"]).timestamp() for j in done]
    span = max(t + j["time_s"] for t, j in zip(starts, done)) - min(starts)
    cpu = [j["cpu_s"] for j in done]
    return Run(wall, span, sum(cpu) / len(cpu), _children_cpu() - sum(cpu), max(load, _load()))


_reaped = [0.0]


def _children_cpu() -> float:
    """CPU [s] of the child processes reaped since the last call (the batch and its pool)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = r.ru_utime + r.ru_stime
    delta, _reaped[0] = total - _reaped[0], total
    return delta


def _spin(n: int) -> float:
    """CPU seconds of a fixed numeric loop (small arrays, as a job's)."""
    import numpy as np

    t0 = time.process_time()
    a = np.ones(6)
    for _ in range(n):
        a = np.sqrt(a * 1.000001 + 1e-9)
    return time.process_time() - t0


def _machine_ceiling(n: int = 400_000) -> tuple[float, float]:
    """CPU [s] of the loop alone, and the mean of two copies run at once."""
    import multiprocessing as mp

    alone = _spin(n)
    with mp.get_context("fork").Pool(2) as pool:
        both = pool.map(_spin, [n, n])
    _children_cpu()
    return alone, sum(both) / 2


def main() -> None:
    from distributed import LocalCluster

    cores = os.cpu_count() or 1
    load = _load()
    alone, both = _machine_ceiling()
    print(f"batch: the machine: a fixed loop takes {alone:.2f} CPU s alone, {both:.2f} with a "
          f"second beside it ({both / alone:.2f}x; a 2-worker speed-up is at most "
          f"{2 * alone / both:.2f}x); load {max(load, _load()):.1f} on {cores} core(s)")
    tmp = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    try:
        manifest = _inputs(tmp / "in")
        out = tmp / "out"
        _batch(manifest, out, "--jobs", "1")  # ingest and index, once
        _children_cpu()
        idle = _batch(manifest, out, "--jobs", "1", redo=False)
        local = {n: _batch(manifest, out, "--jobs", str(n)) for n in (1, 2)}
        dask = {}
        for n in (1, 2):
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                              host="127.0.0.1", dashboard_address=None,
                              worker_dashboard_address=None, silence_logs=40) as cluster:
                dask[n] = _batch(manifest, out, "--scheduler", cluster.scheduler_address)
        for name, runs in (("local pool", local), ("Dask LocalCluster", dask)):
            for n, r in runs.items():
                print(f"batch, {name}, {n} worker(s): {N_TRACKS} adapt jobs in {r.jobs_s:.1f} s "
                      f"({r.rate():.2f} jobs/s, {r.cpu_per_job_s:.2f} CPU s per job), the batch "
                      f"{r.wall_s:.1f} s; load {r.load:.1f}")
            print(f"batch, {name}: speed-up at 2 workers {runs[2].rate() / runs[1].rate():.2f}x "
                  f"(target >= 1.8x; the whole batch {runs[1].wall_s / runs[2].wall_s:.2f}x); "
                  f"CPU per job {runs[2].cpu_per_job_s / runs[1].cpu_per_job_s:.2f}x")
        for n, r in local.items():
            print(f"batch, local pool, {n} worker(s): the batch process and its workers outside "
                  f"the jobs: {r.outside_cpu_s:.2f} CPU s (a batch with nothing to do: "
                  f"{idle.outside_cpu_s:.2f} CPU s in {idle.wall_s:.1f} s)")
        for n in (1, 2):
            over = (dask[n].jobs_s - local[n].jobs_s) / N_TRACKS
            print(f"batch: Dask overhead against the local pool at {n} worker(s): "
                  f"{over * 1e3:+.0f} ms per job")
        load = max(r.load for r in (*local.values(), *dask.values()))
        if load > cores:
            print(f"batch: load average up to {load:.1f} on {cores} core(s): the machine is busy "
                  "with other work, the wall-clock figures (speed-up, overhead) are not "
                  "representative; the CPU figures less affected")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
