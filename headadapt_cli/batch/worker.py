"""One job, run where it is sent (a pool process or a Dask worker): the single command itself,
in-process, so its outputs are the ones ``headadapt COMMAND ARGV`` writes. Its standard output
and log go to the job's log file; a user's error is the job's error line, never an exception."""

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

from headadapt_cli.batch.jobs import JobResult, JobSpec, remove_stale_temporaries
from headadapt_cli.errors import EXIT_USAGE, HeadadaptError

#: the exit code of a job that raised something other than a user's error (as the CLI's)
EXIT_INTERNAL = 70

#: one job at a time per process: a job's standard output and log handlers are the process's
_ONE_AT_A_TIME = threading.Lock()


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def run_job(spec: JobSpec) -> JobResult:
    """Run ``headadapt spec.command spec.argv``; its output and log into ``spec.log_path``."""
    with _ONE_AT_A_TIME:
        os.makedirs(os.path.dirname(spec.log_path), exist_ok=True)
        remove_stale_temporaries(spec)
        with open(spec.log_path, "a", buffering=1) as out:
            out.write(f"== headadapt batch: job {spec.id}, attempt {spec.attempt}, pid "
                      f"{os.getpid()} on {socket.gethostname()}, "
                      f"{datetime.now(UTC).isoformat(timespec='seconds')}\n"
                      f"== headadapt {spec.command} {shlex.join(spec.argv)}\n")
            out.flush()
            t0, cpu0 = time.perf_counter(), time.process_time()
            code, error = _run_logged(spec, out)
            elapsed, cpu = time.perf_counter() - t0, time.process_time() - cpu0
            status = "done" if code == 0 else f"failed (exit {code}): {error}"
            out.write(f"== {status} in {elapsed:.2f} s\n")
    return JobResult(spec.id, code, error, elapsed, worker_name(), cpu)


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
