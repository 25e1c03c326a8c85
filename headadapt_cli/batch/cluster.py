"""A Dask distributed cluster as the batch's workers (``--scheduler tcp://HOST:PORT``).

Each job is one task (``run_job``, not retried on its own errors: those are the job's result). The
workers are prepared once on connecting (``prepare_process``: the libraries imported, the compiled
kernels loaded), before the first job; a worker started later prepares on its first. A worker that
dies mid-job: the scheduler moves the task to another worker (its ``allowed-failures``), where the
job's log shows it as the next attempt; if the task still ends as lost (``KilledWorker``), the job
is reported back like a local worker's death, for one retry. A task the cluster cannot run at all
(its workers cannot import headadapt, say) fails with the cluster's message. Inputs and OUTDIR must
be on storage every worker sees at the same paths.

While a job runs on a worker of one thread, that worker's statistical profiler is paused
(:func:`run_dask_job`): it wakes the worker's event loop 100 times a second and walks the job's
stack there, holding the interpreter lock the job needs. Measured on the workers of a LocalCluster
running the bench's jobs: a worker's event loop (its main thread) took 0.043-0.067 CPU s per
second with the profiler on, 0.028-0.038 with this pause, as with the profiler off (0.028): time
a job on that worker waits for, and which at one worker per core no core is left for. The job's
own log times it instead; other tasks keep their profiles.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from typing import Any

from headadapt_cli.batch.jobs import JobResult, JobSpec
from headadapt_cli.batch.local import Event
from headadapt_cli.batch.worker import EXIT_INTERNAL, prepare_process, run_job
from headadapt_cli.errors import UsageError

log = logging.getLogger(__name__)

INSTALL_HINT = "pip install 'headadapt[dask]'"
#: seconds to wait for the scheduler
CONNECT_TIMEOUT_S = 20
#: seconds to wait for the workers' preparation (a worker lost meanwhile: its task never ends)
PREPARE_TIMEOUT_S = 120


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise UsageError(f"--scheduler needs Dask distributed, which is not installed: "
                         f"{INSTALL_HINT}") from None
    return distributed


def run_dask_job(spec: JobSpec) -> JobResult:
    """The Dask task of one job: :func:`~headadapt_cli.batch.worker.run_job` with the worker's
    profiler paused."""
    with _profiler_paused():
        return run_job(spec)


def prepare_dask_worker() -> None:
    """The Dask task that prepares a worker (:func:`~headadapt_cli.batch.worker.prepare_process`)
    with its profiler paused (the imports' deep stacks cost it most)."""
    with _profiler_paused():
        prepare_process()


@contextlib.contextmanager
def _profiler_paused() -> Iterator[None]:
    """Stop this Dask worker's profiler (its periodic callback ``profile``) for the block, if the
    worker has one thread (the block is then all it runs) and the profiler is on; started again
    after. Both run on the worker's event loop (the callbacks are not thread-safe)."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):  # not in a Dask task
        yield
        return
    pc = worker.periodic_callbacks.get("profile")
    if pc is None or worker.state.nthreads != 1:
        yield
        return
    paused = []

    def pause() -> None:
        if pc.is_running():
            pc.stop()
            paused.append(True)

    def resume() -> None:
        if paused and not pc.is_running():
            pc.start()

    worker.loop.add_callback(pause)
    try:
        yield
    finally:
        with contextlib.suppress(RuntimeError):  # the worker's loop closed meanwhile
            worker.loop.add_callback(resume)


class DaskPool:
    """The same interface as :class:`~headadapt_cli.batch.local.LocalPool` over a Dask client."""

    def __init__(self, address: str) -> None:
        distributed = _distributed()
        try:
            self._client = distributed.Client(address, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as err:
            raise UsageError(f"--scheduler {address}: cannot connect to the Dask scheduler "
                             f"({err})") from None
        self._distributed = distributed
        self._as_completed: Any = None  # made with the first future (it finds the client there)
        self._pending: dict[str, tuple[JobSpec, Any]] = {}
        workers = self._client.scheduler_info().get("workers", {})
        self.size = max(1, sum(int(w.get("nthreads", 1)) for w in workers.values()))
        log.info("Dask scheduler %s: %d worker(s), %d thread(s)", address, len(workers),
                 self.size)
        self._prepare()

    def _prepare(self) -> None:
        """Prepare every worker for jobs now, all at once (not each on its first job): one task
        per worker, in its threads (its event loop answers the scheduler meanwhile)."""
        futures = [self._client.submit(prepare_dask_worker, key=f"headadapt-prepare-{address}",
                                       workers=[address], allow_other_workers=False, pure=False)
                   for address in self._client.scheduler_info().get("workers", {})]
        try:
            self._distributed.wait(futures, timeout=PREPARE_TIMEOUT_S)
        except TimeoutError:
            log.warning("Dask workers not all prepared in %d s; the others prepare on their "
                        "first job", PREPARE_TIMEOUT_S)
        for future in futures:
            if future.status == "error":  # e.g. no headadapt there: each job says it, once run
                err = future.exception()
                log.warning("Dask worker not prepared (%s)",
                            " ".join(f"{type(err).__name__}: {err}".split())[:300])
            future.cancel()

    @property
    def free(self) -> int:
        return 1 << 30  # the scheduler queues what it cannot place yet

    def submit(self, spec: JobSpec) -> None:
        key = f"headadapt-{spec.id}-{spec.key[:16]}-{spec.attempt}"
        future = self._client.submit(run_dask_job, spec, key=key, pure=False, retries=0)
        self._pending[future.key] = (spec, future)
        if self._as_completed is None:
            self._as_completed = self._distributed.as_completed([future])
        else:
            self._as_completed.add(future)

    def wait(self) -> list[Event]:
        if not self._pending:
            return []
        events = []
        futures = [next(self._as_completed)]
        futures += [f for f in self._as_completed.next_batch(block=False)] if (
            self._as_completed.has_ready()) else []
        for future in futures:
            spec, _ = self._pending.pop(future.key)
            if future.status == "finished":
                events.append(Event(spec, future.result()))
                continue
            err = future.exception()
            why = " ".join(f"{type(err).__name__}: {err}".split())[:300]
            if isinstance(err, self._distributed.KilledWorker):
                log.warning("job %s: lost with its worker on the cluster (%s)", spec.id, why)
                events.append(Event(spec, None, f"lost with its worker on the cluster ({why})"))
            else:  # e.g. the workers cannot import headadapt: not the job's doing, not retried
                events.append(Event(spec, JobResult(spec.id, EXIT_INTERNAL,
                                                    f"the cluster could not run it ({why})",
                                                    0.0)))
        return events

    def close(self) -> None:
        for _, future in self._pending.values():
            future.cancel()
        self._pending.clear()
        self._client.close()
