"""The local process pool: ``jobs`` worker processes, one job at a time each.

Each worker is known by the job it runs, so a worker that dies (killed, out of memory) is named
with its job, replaced, and only that job is reported back for a retry; the other workers go on.
Workers are forked from a parent prepared once (:func:`~headadapt_cli.batch.worker.prepare_process`:
thread pools of one thread, the libraries imported, the compiled kernels loaded), so no worker
pays that again on its first job. The parent waits while the jobs run (it uses the CPU only to
schedule and record them).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import signal
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

from headadapt_cli.batch.jobs import JobResult, JobSpec

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Event:
    """A job ended: its ``result``, or ``None`` with ``lost`` saying why its worker died."""

    spec: JobSpec
    result: JobResult | None
    lost: str = ""


def _serve(conn: Connection) -> None:
    from headadapt_cli.batch.worker import run_job
    from headadapt_cli.errors import Interrupted

    try:
        while True:
            try:
                spec = conn.recv()
            except EOFError:
                return
            if spec is None:
                return
            conn.send(run_job(spec))
    except (Interrupted, KeyboardInterrupt, BrokenPipeError):
        return  # the job removed its unfinished outputs on the way out; the parent stops too


@dataclass
class _Worker:
    process: mp.process.BaseProcess
    conn: Connection
    job: JobSpec | None = None


class LocalPool:
    """``submit`` a job to an idle worker; ``wait`` for one or more to end."""

    def __init__(self, jobs: int) -> None:
        self.size = jobs
        self._ctx = mp.get_context("fork")
        self._workers: list[_Worker] = []

    def _start(self) -> _Worker:
        if not self._workers:
            from headadapt_cli.batch.worker import prepare_process

            prepare_process()
        parent, child = self._ctx.Pipe()
        p = self._ctx.Process(target=_serve, args=(child,), name="headadapt-batch-worker")
        p.start()
        child.close()
        w = _Worker(p, parent)
        self._workers.append(w)
        return w

    @property
    def free(self) -> int:
        return self.size - sum(w.job is not None for w in self._workers)

    def submit(self, spec: JobSpec) -> None:
        idle = next((w for w in self._workers if w.job is None), None)
        if idle is None:
            if len(self._workers) >= self.size:
                raise RuntimeError("no idle worker")
            idle = self._start()
        idle.job = spec
        idle.conn.send(spec)

    def wait(self) -> list[Event]:
        busy = [w for w in self._workers if w.job is not None]
        if not busy:
            return []
        by_handle: dict[Any, _Worker] = {}
        for w in busy:
            by_handle[w.conn] = w
            by_handle[w.process.sentinel] = w
        ready = wait(list(by_handle))
        events: list[Event] = []
        handled: set[int] = set()
        for handle in ready:
            w = by_handle[handle]
            if id(w) in handled or w.job is None:
                continue
            handled.add(id(w))
            spec = w.job
            result = None
            with contextlib.suppress(EOFError, OSError):
                if w.conn.poll():
                    result = w.conn.recv()
            if result is not None:
                w.job = None
                events.append(Event(spec, result))
                continue
            w.process.join(5)
            code = w.process.exitcode
            why = (f"signal {signal.Signals(-code).name}" if code is not None and code < 0
                   else f"exit code {code}")
            log.warning("job %s: its worker (PID %s) died (%s)", spec.id, w.process.pid, why)
            w.conn.close()
            self._workers.remove(w)
            events.append(Event(spec, None, f"its worker (PID {w.process.pid}) died ({why})"))
        return events

    def close(self) -> None:
        for w in self._workers:
            with contextlib.suppress(OSError, BrokenPipeError):
                if w.job is None:
                    w.conn.send(None)
        for w in self._workers:
            if w.job is not None and w.process.is_alive():
                w.process.terminate()  # SIGTERM: the job removes its unfinished outputs
            w.process.join(30)
            if w.process.is_alive():
                w.process.kill()
                w.process.join()
            w.conn.close()
        self._workers.clear()
