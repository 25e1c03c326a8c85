"""A Dask distributed cluster as the batch's workers (``--scheduler tcp://HOST:PORT``).

Each job is one task (``run_job``, not retried on its own errors: those are the job's result). The
workers are prepared once on connecting (``prepare_process``: the libraries imported, the compiled
kernels loaded), before the first job; a worker started later prepares on its first. A worker that
dies mid-job: the scheduler moves the task to another worker (its ``allowed-failures``), where the
job's log shows it as the next attempt; if the task still ends as lost (``KilledWorker``), the job
is reported back like a local worker's death, for one retry. A task the cluster cannot run at all
(its workers cannot import headadapt, say) fails with the cluster's message. Inputs and OUTDIR must
be on storage every worker sees at the same paths.

Dask's own processes wake often by default: each server (scheduler, nanny, worker) measures its
event loop's tick every 20 ms, a worker's memory monitor runs every 100 ms and its statistical
profiler every 10 ms, walking the running task's stack under the interpreter lock the task needs.
Measured on a LocalCluster of 2 one-thread workers, each running a numeric task for 10 s: the
scheduler and nannies took 0.096 CPU s per second, each worker's event loop 0.072-0.078, about an
eighth of the machine's 2 cores, which at one worker per core come out of the jobs. With
:data:`CLUSTER_SETTINGS` (given to the scheduler, nannies and workers when they start, as the
README says), 0.013 and 0.005-0.006. Whatever the cluster's settings, while a job runs on a
worker of one thread (the job then is all it runs) that worker is quietened by
:func:`_worker_quietened` the same way, and put back after.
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
#: Dask settings for the scheduler and workers that run headadapt's jobs (README, "On a
#: cluster"): the loop's tick measured each second, the memory monitor each second, the system
#: monitor (the dashboard's figures) every 5 s, no statistical profiler
CLUSTER_SETTINGS: dict[str, str | bool] = {
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.profile.enabled": False,
}
#: a one-thread worker's periodic callbacks while a job runs on it: stopped (``None``) or the
#: period of :data:`CLUSTER_SETTINGS` as the least
_QUIET_CALLBACKS: dict[str, str | None] = {
    "profile": None, "profile-cycle": None,
    "tick": "distributed.admin.tick.interval",
    "memory_monitor": "distributed.worker.memory.monitor-interval",
    "monitor": "distributed.admin.system-monitor.interval",
}


def settings_environment() -> dict[str, str]:
    """:data:`CLUSTER_SETTINGS` as the environment variables Dask reads them from when a
    scheduler or worker starts (``DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=1s``, ...)."""
    return {"DASK_" + key.upper().replace(".", "__").replace("-", "_"): str(value)
            for key, value in CLUSTER_SETTINGS.items()}


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise UsageError(f"--scheduler needs Dask distributed, which is not installed: "
                         f"{INSTALL_HINT}") from None
    return distributed


def run_dask_job(spec: JobSpec) -> JobResult:
    """The Dask task of one job: :func:`~headadapt_cli.batch.worker.run_job` on a quietened
    worker."""
    with _worker_quietened():
        return run_job(spec)


def prepare_dask_worker() -> None:
    """The Dask task that prepares a worker (:func:`~headadapt_cli.batch.worker.prepare_process`)
    quietened (the imports' deep stacks cost its profiler most)."""
    with _worker_quietened():
        prepare_process()


@contextlib.contextmanager
def _worker_quietened() -> Iterator[None]:
    """For the block, if this Dask worker has one thread (the block is then all it runs): its
    profiler stopped, its tick, memory and system monitors run at most as often as
    :data:`CLUSTER_SETTINGS` says (:data:`_QUIET_CALLBACKS`); put back as they were after. Both
    on the worker's event loop (its callbacks are not thread-safe)."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):  # not in a Dask task
        yield
        return
    if worker.state.nthreads != 1:
        yield
        return
    from dask.utils import parse_timedelta

    changed: list[tuple[Any, float | None]] = []  # (callback, its period before; None: stopped)

    def quieten() -> None:
        for name, setting in _QUIET_CALLBACKS.items():
            pc = worker.periodic_callbacks.get(name)
            if pc is None or not pc.is_running():
                continue
            if setting is None:
                pc.stop()
                changed.append((pc, None))
                continue
            period_ms = 1000 * parse_timedelta(CLUSTER_SETTINGS[setting])
            if pc.callback_time < period_ms:
                changed.append((pc, pc.callback_time))
                pc.callback_time = period_ms

    def restore() -> None:
        for pc, period_ms in changed:
            if period_ms is not None:
                pc.callback_time = period_ms
            elif not pc.is_running():
                pc.start()

    worker.loop.add_callback(quieten)
    try:
        yield
    finally:
        with contextlib.suppress(RuntimeError):  # the worker's loop closed meanwhile
            worker.loop.add_callback(restore)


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
