"""Run a manifest's jobs on a pool: each as soon as what it reads is done, skipping the jobs the
record holds as done with the same key, recording each one as it ends (an interrupted batch
keeps what finished). A failed job blocks only the jobs that read its output; the report runs
over the runs that finished."""

from __future__ import annotations

import logging
import math
import os
import uuid
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

from headadapt_cli.batch.jobs import (
    BLOCKED,
    DONE,
    FAILED,
    MAX_ATTEMPTS,
    SKIPPED,
    JobNode,
    JobSpec,
    Layout,
    Record,
    check_outdir,
    lock_outdir,
    plan,
    spec_of,
)
from headadapt_cli.batch.local import Event, LocalPool
from headadapt_cli.batch.manifest import read_manifest
from headadapt_cli.errors import EXIT_JOBS_FAILED, HeadadaptError, UsageError

log = logging.getLogger(__name__)

_PENDING, _RUNNING = "pending", "running"


class JobsFailedError(HeadadaptError):
    """Some jobs of a batch failed (the others ran; exit 6)."""

    exit_code = EXIT_JOBS_FAILED


@dataclass(frozen=True)
class JobOutcome:
    """A job as this batch ended it."""

    id: str
    command: str
    status: str
    time_s: float | None = None
    attempts: int = 0
    exit_code: int | None = None
    error: str | None = None
    log: str | None = None
    worker: str | None = None
    cpu_s: float | None = None
    started: str | None = None  # when it started on its worker (ISO 8601, UTC, milliseconds)

    def to_json(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class BatchResult:
    outdir: str
    manifest: str
    outcomes: tuple[JobOutcome, ...]

    @property
    def failed(self) -> tuple[JobOutcome, ...]:
        return tuple(o for o in self.outcomes if o.status == FAILED)

    def counts(self) -> dict[str, int]:
        out = {s: 0 for s in (DONE, SKIPPED, FAILED, BLOCKED)}
        for o in self.outcomes:
            out[o.status] += 1
        return out

    def to_json(self) -> dict[str, Any]:
        return {"outdir": self.outdir, "manifest": self.manifest, "counts": self.counts(),
                "jobs": [o.to_json() for o in self.outcomes]}

    def failure(self) -> JobsFailedError | None:
        """The error naming every failed job, or ``None``."""
        bad = self.failed
        if not bad:
            return None
        blocked = self.counts()[BLOCKED]
        names = ", ".join(_named(o) for o in bad)
        return JobsFailedError(f"{len(bad)} of {len(self.outcomes)} job(s) failed: {names}"
                               + (f"; {blocked} not run" if blocked else ""))


def _named(o: JobOutcome) -> str:
    """A failed job, why and its log: ``adapt:x (exit 1, OUTDIR/logs/adapt-x.log)``."""
    why = "worker lost" if o.exit_code is None else f"exit {o.exit_code}"
    return f"{o.id} ({why}, {o.log})" if o.log else f"{o.id} ({why})"


class Pool(Protocol):
    size: int

    @property
    def free(self) -> int: ...

    def submit(self, spec: JobSpec) -> None: ...

    def wait(self) -> list[Event]: ...

    def close(self) -> None: ...


def run_batch(manifest_path: str | os.PathLike[str], outdir: str | os.PathLike[str], *,
              jobs: int | None = None, scheduler: str | None = None, verbosity: int = 0,
              on_start: Callable[[int], None] | None = None,
              on_job: Callable[[JobOutcome], None] | None = None) -> BatchResult:
    """Run the manifest's jobs into ``outdir`` on ``jobs`` local processes (default one per
    core) or on the Dask cluster at ``scheduler``. ``on_start(number of jobs)`` once the
    manifest is checked (whole, before any job starts); ``on_job(outcome)`` as each job ends."""
    if jobs is not None and jobs < 1:
        raise UsageError(f"--jobs {jobs}: must be at least 1")
    if jobs is not None and scheduler is not None:
        raise UsageError("--jobs is for the local pool; with --scheduler the cluster's workers "
                         "run the jobs")
    if scheduler is None:  # before numpy loads: the pool's workers are forked from here
        from headadapt_cli.batch.worker import one_thread_pools

        one_thread_pools()
    manifest = read_manifest(manifest_path)
    layout = Layout(Path(outdir))
    nodes = plan(manifest, layout)
    inputs = {*[f for d in manifest.demos for f in (*d.logs, *d.ingest.files, *d.index.files)],
              *[f for t in manifest.tracks for f in (t.head_track, *t.adapt.files)],
              *(manifest.report.files if manifest.report else ())}
    check_outdir(layout.outdir, sorted(inputs))
    pool: Pool
    if scheduler is not None:
        from headadapt_cli.batch.cluster import DaskPool

        pool = DaskPool(scheduler)
    else:
        pool = LocalPool(jobs or os.cpu_count() or 1)
    log.info("%s: %d job(s) on %s", manifest.path, len(nodes),
             scheduler or f"{pool.size} local process(es)")
    try:
        with lock_outdir(layout.outdir):
            record = Record.load(layout.record, manifest.path)
            if on_start is not None:
                on_start(len(nodes))
            try:
                run = uuid.uuid4().hex[:12]
                log.debug("batch run %s", run)
                outcomes = _Driver(nodes, layout, record, pool, verbosity, on_job, run).run()
            finally:
                record.save()
    finally:
        pool.close()
    return BatchResult(str(layout.outdir), manifest.path,
                       tuple(outcomes[n.id] for n in nodes))


def _longest_first(nodes: list[JobNode], record: Record) -> list[JobNode]:
    """The order to start the jobs that can run: after the jobs they read (each in one pass of
    the driver, as a skipped job lets the jobs that read it go in the same pass), and among the
    jobs as far down the graph, longest first by the time each took when the record last ran it,
    a job never timed first (it may be the longest), in the manifest's order among equals; the
    last jobs to start are then short, and no worker idles long at the end while another
    finishes a long one."""
    def last_time(node: JobNode) -> float:
        t = record.jobs.get(node.id, {}).get("time_s")
        return float(t) if isinstance(t, (int, float)) else math.inf

    depth: dict[str, int] = {}
    for n in nodes:  # in the plan's order: a job after the jobs it reads
        depth[n.id] = 1 + max((depth[d] for d in n.deps), default=-1)
    timed = sum(1 for n in nodes if last_time(n) < math.inf)
    if timed:
        log.debug("jobs started longest first by their time in the record (%d of %d timed)",
                  timed, len(nodes))
    return sorted(nodes, key=lambda n: (depth[n.id], -last_time(n)))


class _Driver:
    def __init__(self, nodes: list[JobNode], layout: Layout, record: Record, pool: Pool,
                 verbosity: int, on_job: Callable[[JobOutcome], None] | None,
                 run: str = "") -> None:
        self.nodes, self.layout, self.record, self.pool = nodes, layout, record, pool
        self.verbosity, self.on_job, self.run_id = verbosity, on_job, run
        self.by_id = {n.id: n for n in nodes}
        self.state = {n.id: _PENDING for n in nodes}
        self.outcomes: dict[str, JobOutcome] = {}
        self.order = _longest_first(nodes, record)

    def _settle(self, outcome: JobOutcome) -> None:
        self.state[outcome.id] = outcome.status
        self.outcomes[outcome.id] = outcome
        if outcome.status != SKIPPED:
            entry = outcome.to_json()
            entry.pop("id")
            entry["finished"] = datetime.now(UTC).isoformat(timespec="seconds")
            self.record.set(outcome.id, **entry)
            self.record.save()
        if outcome.status in (FAILED, BLOCKED):
            log.warning("%s: %s%s", outcome.id, outcome.status,
                        f": {outcome.error}" if outcome.error else "")
        else:
            log.info("%s: %s", outcome.id, outcome.status)
        if self.on_job is not None:
            self.on_job(outcome)

    def _inputs(self, node: JobNode) -> tuple[str, ...] | str | None:
        """The job's inputs once it can run; ``None`` while it waits; why it cannot run."""
        states = [self.state[d] for d in node.deps]
        if node.reads_deps:
            if any(s in (_PENDING, _RUNNING) for s in states):
                return None
            done = tuple(self.by_id[d].output for d, s in zip(node.deps, states)
                         if s in (DONE, SKIPPED))
            return done if done else "no run finished"
        for d, s in zip(node.deps, states):
            if s in (FAILED, BLOCKED):
                return f"{d} {s}"
        if any(s not in (DONE, SKIPPED) for s in states):
            return None
        return node.inputs

    def _schedule(self) -> None:
        for node in self.order:
            if self.state[node.id] != _PENDING:
                continue
            inputs = self._inputs(node)
            if inputs is None:
                continue
            if isinstance(inputs, str):
                self._settle(JobOutcome(node.id, node.command, BLOCKED, error=inputs))
                continue
            spec = spec_of(node, self.layout, inputs, self.record.digests, self.verbosity,
                           self.run_id)
            if self.record.is_done(spec):
                old = self.record.jobs[node.id]
                self._settle(JobOutcome(node.id, node.command, SKIPPED, None, 0, 0, None,
                                        spec.log_path, old.get("worker")))
                continue
            if self.pool.free <= 0:
                continue
            self.state[node.id] = _RUNNING
            self.pool.submit(spec)

    def run(self) -> dict[str, JobOutcome]:
        while True:
            self._schedule()
            if not any(s == _RUNNING for s in self.state.values()):
                break
            for ev in self.pool.wait():
                self._ended(ev)
        return self.outcomes

    def _ended(self, ev: Event) -> None:
        spec = ev.spec
        if ev.result is None:
            if spec.attempt < MAX_ATTEMPTS:
                log.warning("%s: %s; retrying (attempt %d)", spec.id, ev.lost, spec.attempt + 1)
                self.pool.submit(replace(spec, attempt=spec.attempt + 1))
                return
            self._settle(JobOutcome(spec.id, spec.command, FAILED, None, spec.attempt, None,
                                    f"{ev.lost}, on each of {spec.attempt} attempts",
                                    spec.log_path))
            return
        r = ev.result
        if r.attempt > spec.attempt:  # the cluster moved it after its worker died
            log.warning("job %s: its worker on the cluster died mid-job; run again (attempt %d)",
                        spec.id, r.attempt)
        status = DONE if r.ok else FAILED
        started = None if r.started is None else datetime.fromtimestamp(r.started, UTC)
        outcome = JobOutcome(spec.id, spec.command, status, round(r.time_s, 3),
                             max(spec.attempt, r.attempt), r.exit_code, r.error, spec.log_path,
                             r.worker, None if r.cpu_s is None else round(r.cpu_s, 3),
                             None if started is None
                             else started.isoformat(timespec="milliseconds"))
        self._settle(outcome)
        if r.ok:
            self.record.jobs[spec.id]["key"] = spec.key
            self.record.save()
