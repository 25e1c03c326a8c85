"""One job, run where it is sent (a pool process or a Dask worker): the single command itself,
in-process, so its outputs are the ones ``headadapt COMMAND ARGV`` writes. Its standard output
and log go to the job's log file; a user's error is the job's error line, never an exception.

A worker process is prepared once, before its first job (:func:`prepare_process`): one thread for
each numeric library's pool (a worker is one of as many processes as cores), the libraries the
commands import on first use imported and the compiled kernels loaded. Unprepared, a worker's
first job took about 2.5 s more CPU than the next ones (a job is about 0.5 s), paid again by every
worker; the local pool prepares its parent once, before it forks the workers.

A job's log holds the attempts of one batch run (``run``): the first attempt replaces an earlier
run's log, a later one (its worker died) is appended to it. The attempt is counted from the log
too, so a job that the Dask scheduler moved to another worker after its first one died is shown
as retried."""

from __future__ import annotations

import contextlib
import io
import logging
import os
import shlex
import socket
import threading
import time
import traceback
from datetime import UTC, datetime
from pathlib import Path

from headadapt_cli.batch.jobs import JobResult, JobSpec, remove_stale_temporaries
from headadapt_cli.errors import EXIT_USAGE, HeadadaptError

log = logging.getLogger(__name__)

#: the exit code of a job that raised something other than a user's error (as the CLI's)
EXIT_INTERNAL = 70

#: one job at a time per process: a job's standard output and log handlers are the process's
_ONE_AT_A_TIME = threading.Lock()


#: thread pools of the numeric libraries (read when each loads): one thread per worker process
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMBA_NUM_THREADS")
#: modules the commands import when they run, and the libraries these import on first use
PRELOAD = ("headadapt_cli.pipeline", "headadapt_cli.adapt", "headadapt_cli.kinematics",
           "headadapt_cli.index", "headadapt_cli.model", "headadapt_cli.outputs",
           "headadapt_cli.ingest.driver", "headadapt_cli.ingest.track", "headadapt_cli.logs",
           "headadapt_cli.report.build", "headadapt_cli.chain", "headadapt_cli.trajectory_mcap",
           "headadapt_cli.commands.adapt", "headadapt_cli.baselines", "headadapt_cli.cli",
           "numpy", "pandas", "pandas.io.formats.csvs", "pyarrow.parquet", "pyarrow.pandas_compat",
           "scipy.spatial.transform", "numba", "pinocchio", "mcap.reader", "mcap_ros2.writer",
           "rosbags.highlevel")
#: the first line of each attempt in a job's log
HEADER = "== headadapt batch: job "

_prepared = False
_loaded_first: list[str] | None = None


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def prepare_process() -> None:
    """Prepare this process for jobs, once: thread pools of one thread (a variable the user set
    is kept; a library loaded before keeps its pool), the :data:`PRELOAD` modules imported, the
    compiled kinematics kernels loaded (:meth:`ArmKinematics.warm_up` on Baxter's left arm),
    the message type stores built. Forked processes inherit all of it."""
    global _prepared
    if _prepared:
        return
    import importlib

    t0, cpu0 = time.perf_counter(), time.process_time()
    loaded = one_thread_pools()
    for name in PRELOAD:
        try:
            importlib.import_module(name)
        except ImportError as err:  # a command that needs it says so when it runs
            log.debug("batch worker: %s not imported (%s)", name, err)
    try:
        from headadapt_cli.kinematics import ArmKinematics
        from headadapt_cli.logs.types import CDR, ROS1, shipped_typestore

        for serialization in (ROS1, CDR):
            shipped_typestore(serialization)
        ArmKinematics("left").warm_up()
    except Exception as err:  # only a head start: a job that meets this says it itself
        log.warning("batch worker %s: not prepared (%s: %s)", worker_name(),
                    type(err).__name__, err)
    _prepared = True
    log.info("batch worker %s prepared in %.2f s (%.2f s CPU): %s%s", worker_name(),
              time.perf_counter() - t0, time.process_time() - cpu0,
              ", ".join(f"{v}={os.environ[v]}" for v in THREAD_VARIABLES),
              f" ({', '.join(loaded)} loaded before: their pools as they were)" if loaded else "")


def one_thread_pools() -> list[str]:
    """Set :data:`THREAD_VARIABLES` to 1 where unset, for the libraries loaded from now on (in
    this process and the processes it starts); the libraries already loaded when it was first
    called (their pools as they were)."""
    import sys

    global _loaded_first
    if _loaded_first is None:
        _loaded_first = [m for m in ("numpy", "numba") if m in sys.modules]
        for name in THREAD_VARIABLES:
            os.environ.setdefault(name, "1")
    return _loaded_first


def _attempts_before(spec: JobSpec) -> int:
    """Attempts of this job in this batch run already in its log (a worker died in each)."""
    if not spec.run:
        return 0
    try:
        text = Path(spec.log_path).read_text(errors="replace")
    except OSError:
        return 0
    mark = f"run {spec.run},"
    return sum(1 for line in text.splitlines() if line.startswith(HEADER) and mark in line)


def run_job(spec: JobSpec) -> JobResult:
    """Run ``headadapt spec.command spec.argv``; its output and log into ``spec.log_path``
    (this batch run's attempts only)."""
    prepare_process()
    with _ONE_AT_A_TIME:
        os.makedirs(os.path.dirname(spec.log_path), exist_ok=True)
        remove_stale_temporaries(spec)
        before = _attempts_before(spec)
        attempt = max(spec.attempt, before + 1)
        started = time.time()
        with open(spec.log_path, "a" if before else "w", buffering=1) as out:
            out.write(f"{HEADER}{spec.id}, attempt {attempt}, run {spec.run}, pid {os.getpid()} "
                      f"on {socket.gethostname()}, "
                      f"{datetime.fromtimestamp(started, UTC).isoformat(timespec='seconds')}\n"
                      f"== headadapt {spec.command} {shlex.join(spec.argv)}\n")
            out.flush()
            t0, cpu0 = time.perf_counter(), time.process_time()
            code, error = _run_logged(spec, out)
            elapsed, cpu = time.perf_counter() - t0, time.process_time() - cpu0
            status = "done" if code == 0 else f"failed (exit {code}): {error}"
            out.write(f"== {status} in {elapsed:.2f} s\n")
    return JobResult(spec.id, code, error, elapsed, worker_name(), cpu, attempt, started)


def _run_logged(spec: JobSpec, out: io.TextIOBase) -> tuple[int, str | None]:
    root = logging.getLogger()
    handler = logging.StreamHandler(out)
    handler.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    old_handlers, old_level = root.handlers[:], root.level
    root.handlers = [handler]
    root.setLevel(logging.DEBUG if spec.verbosity >= 2 else logging.INFO)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            return _invoke(spec)
    finally:
        root.handlers = old_handlers
        root.setLevel(old_level)
        from headadapt_cli.atomic import release_claims

        release_claims()


def _invoke(spec: JobSpec) -> tuple[int, str | None]:
    import click

    from headadapt_cli.batch.manifest import command

    cmd = command(spec.command)
    try:
        cmd.main(args=list(spec.argv), prog_name=f"headadapt {spec.command}",
                 standalone_mode=False, obj={"quiet": True})
    except HeadadaptError as err:
        click.echo(f"headadapt: error: {err}", err=True)
        return err.exit_code, str(err)
    except click.ClickException as err:
        err.show()
        return (err.exit_code or EXIT_USAGE), err.format_message()
    except click.exceptions.Exit as err:
        return err.exit_code, None if err.exit_code == 0 else f"exit {err.exit_code}"
    except Exception as err:  # a bug in the command: the traceback goes to the job's log
        traceback.print_exc()
        return EXIT_INTERNAL, f"internal error: {type(err).__name__}: {err}"
    return 0, None
