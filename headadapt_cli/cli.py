"""The ``headadapt`` command: a click group over one module per command in ``commands/``.

This is the one error boundary: a :class:`~headadapt_cli.errors.HeadadaptError` becomes one line
on stderr and its exit code; anything else is a bug, shown as a traceback, exit 70.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import sys

import click

from headadapt_cli import __version__, interrupt
from headadapt_cli.errors import EXIT_USAGE, HeadadaptError, Interrupted

EXIT_INTERNAL = 70

#: command name -> module in headadapt_cli.commands defining ``command``
COMMANDS = {
    "inspect": "inspect_log",
    "ingest": "ingest",
    "index": "index",
    "adapt": "adapt",
    "simulate": "simulate",
    "estimate-head": "estimate_head",
    "train-head-model": "train_head_model",
    "report": "report",
    "demo": "demo",
    "sample-logs": "sample_logs",
    "batch": "batch",
}


#: command name -> its one-line help, listed by ``headadapt --help`` without importing the
#: command (tests check that each is its command's own short help)
SUMMARIES = {
    "inspect": "Summarise LOGS: container, duration, topics (type, count, rate, frame) and the "
               "topics ingest would use for head, joints, end-effector, gripper, depth, RGB, "
               "camera info and tf.",
    "ingest": "Ingest recorded LOGS (ROS 1 .bag, rosbag2 directories, MCAP, Baxter joint CSV with "
              "--head-track) into one demonstration set, one demonstration per log (or per "
              "--split piece).",
    "index": "Align demonstrations by phase into an index that `adapt` reads.",
    "adapt": "Adapt the demonstrations in INDEX to the head track HEAD_TRACK.",
    "simulate": "Simulate a person teaching TASK to a robot, and head tracks to adapt to.",
    "estimate-head": "Estimate the head pose in every depth frame of LOG (16UC1 mm or 32FC1 m).",
    "train-head-model": "Train a head-pose model on frames rendered by the simulator (and Biwi, "
                        "if given).",
    "report": "Report on one or more `adapt` output directories RUN...",
    "demo": "Ingest, index and adapt every task folder of SAMPLES (default sample_logs), then "
            "write one report over every run; prints a table of the runs and where to look.",
    "sample-logs": "Simulate the committed sample logs (Baxter's book, bottle, video; JACO's "
                   "bottle) into OUTPUT and write its README.",
    "batch": "Run the jobs of MANIFEST (TOML) into OUTDIR: each [demos.NAME] set's logs are "
             "ingested and indexed, each [[tracks]] entry adapted against the index of its set, "
             "and [report] (if given) reports on every run.",
}


class LazyGroup(click.Group):
    """Imports a command's module only when that command runs (``--help`` stays fast: it lists
    the commands with their :data:`SUMMARIES`)."""

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        names = self.list_commands(ctx)
        if not names:
            return
        limit = formatter.width - 6 - max(len(n) for n in names)
        rows = []
        for name in names:
            summary = SUMMARIES.get(name)
            if summary is None:
                cmd = self.get_command(ctx, name)
                if cmd is None or cmd.hidden:
                    continue
                rows.append((name, cmd.get_short_help_str(limit)))
            else:
                rows.append((name, click.Command(name, help=summary).get_short_help_str(limit)))
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [name for name, mod in COMMANDS.items()
                if importlib.util.find_spec(f"headadapt_cli.commands.{mod}") is not None]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        mod = COMMANDS.get(cmd_name)
        if mod is None or importlib.util.find_spec(f"headadapt_cli.commands.{mod}") is None:
            return None
        return importlib.import_module(f"headadapt_cli.commands.{mod}").command


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="headadapt")
@click.option("-v", "--verbose", count=True, help="More log output (repeat for debug).")
@click.option("-q", "--quiet", is_flag=True, help="Only errors; no progress bars.")
@click.option("--traceback", is_flag=True, help="Show the full traceback of an error.")
@click.pass_context
def group(ctx: click.Context, verbose: int, quiet: bool, traceback: bool) -> None:
    """Adapt demonstrated robot-arm trajectories to a new head track.

    \b
    Typical use:
      headadapt ingest demo1.bag demo2.bag -o demos.parquet
      headadapt index demos.parquet -o demos.index
      headadapt adapt demos.index track.csv -o run/ --task book
    """
    levels = (logging.WARNING, logging.INFO, logging.DEBUG)
    level = logging.ERROR if quiet else levels[min(verbose, 2)]
    # force: a second call in the same process (the tests run the entry point in-process) logs
    # at its own level to the stderr of the moment
    logging.basicConfig(level=level, format="%(levelname)s: %(message)s", stream=sys.stderr,
                        force=True)
    ctx.ensure_object(dict)
    ctx.obj["quiet"] = quiet
    _state["traceback"] = traceback


def _finish(previous: interrupt.Previous) -> None:
    atomic = sys.modules.get("headadapt_cli.atomic")
    if atomic is not None:  # claims of a run that failed before writing its output
        atomic.release_claims()
    interrupt.restore(previous)


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the group; map known errors to one line and an exit code.

    SIGINT and SIGTERM raise :class:`Interrupted`: temporary outputs and locks are removed on the
    way out, and the exit code is 130 or 143.
    """
    args = sys.argv[1:] if argv is None else argv
    _state["traceback"] = False
    previous = interrupt.install()
    try:
        _run(args)
    finally:
        _finish(previous)


#: what the group's options decided for the error boundary (``--traceback``)
_state = {"traceback": False}


def _run(args: list[str]) -> None:
    try:
        group.main(args=args, prog_name="headadapt", standalone_mode=False)
    except HeadadaptError as err:
        if _state["traceback"]:
            raise
        click.echo(f"headadapt: error: {err}", err=True)
        sys.exit(err.exit_code)
    except Interrupted as err:
        click.echo(f"headadapt: {err}", err=True)
        sys.exit(err.exit_code)
    except click.exceptions.Abort:
        click.echo("headadapt: aborted", err=True)
        sys.exit(130)
    except click.ClickException as err:
        err.show()
        sys.exit(err.exit_code if err.exit_code else EXIT_USAGE)
    except click.exceptions.Exit as err:
        sys.exit(err.exit_code)
    except Exception:  # a bug: never exit 0, show the story
        import traceback

        traceback.print_exc()
        click.echo("headadapt: internal error (the traceback above is a bug report)", err=True)
        sys.exit(EXIT_INTERNAL)
    sys.exit(0)
