"""``headadapt batch`` throughput: 24 adapt jobs on 1 and 2 local processes and on a Dask
LocalCluster of 1 and 2 worker processes (one thread each), started with the settings the README
gives for a cluster (``CLUSTER_SETTINGS``) and with Dask's defaults.

Each measurement is one ``headadapt batch`` process over a manifest of 24 head tracks (3 s,
30 Hz) against one demonstration set (ingested and indexed once before: those jobs are skipped
as done). Each of the four configurations runs ``ROUNDS`` times, the configurations in turn and
each round in another order, so that drift on the machine hits all alike; each figure is the
best of its runs (as timeit's: other work on a shared machine only ever slows a run), with
every run's figure and their spread beside it. For each it prints the jobs per second while the
jobs run (from the first job's start to the last one's end, by the jobs' own start stamps), the
speed-up at 2 workers (target >= 1.8x; also round by round), the mean CPU seconds per job, the
whole batch's wall time (process start, the manifest, preparing the workers, the jobs), the jobs
each worker ran and how long the first worker done idled until the last was, and the load
average beside each. For the local pool also the CPU the batch process and its workers
spent outside the jobs (the parent must stay idle while its workers run), against a batch with
nothing to do. Beside the jobs, while they run: the CPU per second of the batch process and, on
Dask, of each worker's event loop (its main thread: heartbeats, monitors, the profiler) and of
the scheduler and nannies (this process); at 2 workers on 2 cores that CPU is taken from the
jobs. First, the machine's own ceiling: CPU
seconds of a fixed numeric loop alone and with a second copy beside it (two vCPUs that share a
physical core slow each other, and no batch scales past that). Dask's overhead per job is
against the local pool at the same number of workers. Run: ``.venv/bin/python
bench/bench_batch.py [--rounds N]`` (default 3); its figures mean something on an otherwise quiet
machine only (the load average printed beside each, against the number of cores).
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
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
    CPU [s] per job, CPU [s] of the batch process and its children outside the jobs, load; the
    CPU [s per s] while the jobs ran of the processes watched beside the jobs (name, rate)."""

    wall_s: float
    jobs_s: float
    cpu_per_job_s: float
    outside_cpu_s: float
    load: float
    beside: tuple[tuple[str, float], ...] = ()
    per_worker: tuple[int, ...] = ()  # jobs each worker ran
    idle_end_s: float = 0.0  # the first worker to finish its last job, until the last one did

    def rate(self) -> float:
        return N_TRACKS / self.jobs_s


def _load() -> float:
    return os.getloadavg()[0]


class _Watch:
    """CPU [s] of some processes (or one thread of each: its main thread, ``(pid, True)``),
    sampled every ``PERIOD_S`` while a batch runs; this process's own sampling thread left out."""

    PERIOD_S = 0.5

    def __init__(self, targets: dict[str, tuple[int, bool]]) -> None:
        import threading

        self.targets = targets
        self.samples: list[tuple[float, dict[str, float]]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _cpu(self, pid: int, main_only: bool) -> float:
        import psutil

        proc = psutil.Process(pid)
        threads = {t.id: t.user_time + t.system_time for t in proc.threads()}
        if main_only:
            return threads.get(pid, 0.0)
        return sum(v for k, v in threads.items() if k != self._thread.native_id)

    def _run(self) -> None:
        import psutil

        while not self._stop.is_set():
            row = {}
            for name, (pid, main_only) in self.targets.items():
                with contextlib.suppress(psutil.Error):
                    row[name] = self._cpu(pid, main_only)
            self.samples.append((time.time(), row))
            self._stop.wait(self.PERIOD_S)

    def stop(self, t0: float, t1: float) -> tuple[tuple[str, float], ...]:
        """CPU [s per s] of each between the samples nearest ``t0`` and ``t1``."""
        self._stop.set()
        self._thread.join()
        out = []
        for name in self.targets:
            pts = [(t, row[name]) for t, row in self.samples if name in row]
            if len(pts) < 2:
                continue
            a = min(pts, key=lambda p: abs(p[0] - t0))
            b = min(pts, key=lambda p: abs(p[0] - t1))
            if b[0] > a[0]:
                out.append((name, (b[1] - a[1]) / (b[0] - a[0])))
        return tuple(out)


def _batch(manifest: Path, out: Path, *args: str, redo: bool = True,
           watch: dict[str, tuple[int, bool]] | None = None) -> Run:
    """One batch that runs the 24 adapt jobs (earlier runs and their records removed; ingest
    and index kept as done); ``redo=False``: the batch with nothing left to do. ``watch``: the
    processes beside the batch process whose CPU to sample while the jobs run."""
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
    watcher = _Watch({"the batch process": (proc.pid, False), **(watch or {})}) if redo else None
    stdout, stderr = proc.communicate()
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"batch failed ({proc.returncode}): {stderr}")
    result = json.loads(stdout)
    adapt = [j for j in result["jobs"] if j["command"] == "adapt"]
    done = [j for j in adapt if j["status"] == "done"]
    if len(done) != (N_TRACKS if redo else 0):
        sys.exit(f"unexpected job counts {result['counts']}")
    if watcher is None:
        return Run(wall, 0.0, 0.0, _children_cpu(), max(load, _load()))
    starts = [datetime.fromisoformat(j["started"]).timestamp() for j in done]
    first, last = min(starts), max(t + j["time_s"] for t, j in zip(starts, done))
    beside = watcher.stop(first, last)
    cpu = [j["cpu_s"] for j in done]
    ends: dict[str, float] = {}
    for t, j in zip(starts, done):
        ends[j["worker"]] = max(ends.get(j["worker"], t), t + j["time_s"])
    per_worker = Counter(j["worker"] for j in done)
    return Run(wall, last - first, sum(cpu) / len(cpu), _children_cpu() - sum(cpu),
               max(load, _load()), beside, tuple(sorted(per_worker.values())),
               last - min(ends.values()))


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


#: batches of each configuration, in turn (best of these: noise on a shared machine only slows)
ROUNDS = 3
#: the Dask cluster with the settings the README gives (``CLUSTER_SETTINGS``), and with Dask's
DASK, DASK_DEFAULTS = "Dask LocalCluster", "Dask LocalCluster, Dask's defaults"
KINDS = ("local pool", DASK, DASK_DEFAULTS)
CONFIGS = tuple((kind, n) for kind in KINDS for n in (1, 2))


def _one(manifest: Path, out: Path, kind: str, n: int) -> Run:
    if kind == "local pool":
        return _batch(manifest, out, "--jobs", str(n))
    import dask
    from distributed import LocalCluster

    from headadapt_cli.batch.cluster import CLUSTER_SETTINGS

    with dask.config.set(CLUSTER_SETTINGS if kind == DASK else {}), \
            LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address=None, worker_dashboard_address=None,
                         silence_logs=40) as cluster:
        pids = [ws.pid for ws in cluster.scheduler.workers.values()]
        watch = {f"Dask worker {i + 1}'s event loop": (pid, True) for i, pid in enumerate(pids)}
        watch["the scheduler and nannies"] = (os.getpid(), False)
        run = _batch(manifest, out, "--scheduler", cluster.scheduler_address, watch=watch)
    _children_cpu()  # the cluster's processes, reaped as it closed: not the next batch's
    return run


def _spread(values: list[float]) -> str:
    return f"{', '.join(f'{v:.2f}' for v in values)}: spread {max(values) / min(values) - 1:+.0%}"


def main() -> None:
    global ROUNDS
    if sys.argv[1:2] == ["--rounds"]:
        ROUNDS = int(sys.argv[2])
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
        runs: dict[tuple[str, int], list[Run]] = {c: [] for c in CONFIGS}
        for i in range(ROUNDS):  # each round in another order: drift hits every one alike
            for kind, n in CONFIGS[i % len(CONFIGS):] + CONFIGS[:i % len(CONFIGS)]:
                runs[kind, n].append(_one(manifest, out, kind, n))
        best = {c: min(rs, key=lambda r: r.jobs_s) for c, rs in runs.items()}
        print(f"batch: each configuration {ROUNDS} times, in turn; the best of them (a shared "
              f"machine only slows a run), every run's figure beside it")
        for kind in KINDS:
            for n in (1, 2):
                b, rs = best[kind, n], runs[kind, n]
                print(f"batch, {kind}, {n} worker(s): {N_TRACKS} adapt jobs in {b.jobs_s:.1f} s "
                      f"({b.rate():.2f} jobs/s; runs {_spread([r.jobs_s for r in rs])}), "
                      f"{b.cpu_per_job_s:.2f} CPU s per job, the batch {b.wall_s:.1f} s, "
                      f"jobs per worker {'/'.join(map(str, b.per_worker))}, a worker idle "
                      f"{b.idle_end_s:.2f} s at the end; load {b.load:.1f}")
            per_round = [one.jobs_s / two.jobs_s
                         for one, two in zip(runs[kind, 1], runs[kind, 2])]
            speed_up = best[kind, 1].jobs_s / best[kind, 2].jobs_s
            print(f"batch, {kind}: speed-up at 2 workers {speed_up:.2f}x "
                  f"(target >= 1.8x; round by round {_spread(per_round)}; the whole batch "
                  f"{best[kind, 1].wall_s / best[kind, 2].wall_s:.2f}x); CPU per job "
                  f"{best[kind, 2].cpu_per_job_s / best[kind, 1].cpu_per_job_s:.2f}x")
        for n in (1, 2):
            r = best["local pool", n]
            print(f"batch, local pool, {n} worker(s): the batch process and its workers outside "
                  f"the jobs: {r.outside_cpu_s:.2f} CPU s (a batch with nothing to do: "
                  f"{idle.outside_cpu_s:.2f} CPU s in {idle.wall_s:.1f} s)")
        for (kind, n), rs in runs.items():
            names = [name for name, _ in rs[0].beside]
            rates = {name: statistics.median(dict(r.beside).get(name, 0.0) for r in rs)
                     for name in names}
            print(f"batch, {kind}, {n} worker(s): CPU beside the jobs while they run (median of "
                  f"the runs, CPU s per s): "
                  + ", ".join(f"{name} {v:.3f}" for name, v in rates.items()))
        for kind in (DASK, DASK_DEFAULTS):
            for n in (1, 2):
                over = (best[kind, n].jobs_s - best["local pool", n].jobs_s) / N_TRACKS
                print(f"batch: {kind}: overhead against the local pool at {n} worker(s): "
                      f"{over * 1e3:+.0f} ms per job (best against best)")
        load = max(r.load for rs in runs.values() for r in rs)
        if load > cores:
            print(f"batch: load average up to {load:.1f} on {cores} core(s): the machine is busy "
                  "with other work, the wall-clock figures (speed-up, overhead) are not "
                  "representative; the CPU figures less affected")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
