"""``headadapt batch``: a manifest of logs and head tracks -> ingest, index, adapt, report jobs."""

from __future__ import annotations

import sys

import click

from headadapt_cli.commands.options import json_option, progress_enabled

_HELP = """Run the jobs of MANIFEST (TOML) into OUTDIR: each [demos.NAME] set's logs are ingested
and indexed, each [[tracks]] entry adapted against the index of its set, and [report] (if given)
reports on every run. Each job runs the single command with the same arguments, so it writes
what `headadapt ingest|index|adapt|report` would.

\b
Jobs run on --jobs local processes (default: one per core), or on the Dask cluster whose
scheduler is --scheduler (pip install 'headadapt[dask]'; inputs and OUTDIR on storage every
worker sees at the same paths). A finished job is recorded in OUTDIR/batch.json with a key of
its command, arguments and the content of its inputs: a rerun skips it unless something changed.
A failing job does not stop the others (only the jobs that need its output); a job whose worker
dies is retried once. Each job's output and log: OUTDIR/logs/JOB.log (the last run that ran it;
a failed job's line names it).

\b
Exit codes: 0 every job done, 1 bad input (a file the manifest names is missing), 2 usage (an
unknown key, a duplicate name, a bad value in the manifest: its line and key are named, before
any job starts), 6 some jobs failed (named with their logs; the summary lists every job).

\b
Example:
  headadapt batch lab.toml -o out/ --jobs 4
  headadapt batch lab.toml -o /shared/out --scheduler tcp://10.0.0.5:8786
"""


@click.command("batch", help=_HELP)
@click.argument("manifest", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(file_okay=False),
              metavar="OUTDIR", help="Batch directory (created; a rerun resumes it).")
@click.option("-j", "--jobs", type=int, default=None,
              help="Local worker processes (default: one per core).")
@click.option("--scheduler", default=None, metavar="tcp://HOST:PORT",
              help="Run the jobs on this Dask distributed scheduler's workers.")
@json_option
@click.pass_context
def command(ctx: click.Context, manifest: str, output: str, jobs: int | None,
            scheduler: str | None, as_json: bool) -> None:
    from headadapt_cli.batch.run import JobOutcome, run_batch

    verbosity = ctx.find_root().params.get("verbose", 0) or 0
    show = progress_enabled(ctx)
    bars: list = []

    def on_start(total: int) -> None:
        if show:
            bars.append(click.progressbar(length=total, label="batch", file=sys.stderr,
                                          show_pos=True))
            bars[0].__enter__()

    def on_job(outcome: JobOutcome) -> None:
        if bars:
            bars[0].update(1)

    try:
        result = run_batch(manifest, output, jobs=jobs, scheduler=scheduler,
                           verbosity=verbosity, on_start=on_start, on_job=on_job)
    finally:
        if bars:
            bars[0].__exit__(None, None, None)
    if as_json:
        from headadapt_cli.outputs import dumps_json

        click.echo(dumps_json(result.to_json(), indent=1))
    else:
        width = max(len(o.id) for o in result.outcomes)
        for o in result.outcomes:
            took = "" if o.time_s is None else f"{o.time_s:7.2f} s"
            tries = f" ({o.attempts} attempts)" if o.attempts > 1 else ""
            line = f"{o.id:<{width}}  {o.status:<7}  {took:>9}{tries}"
            if o.error:
                line += f"  {o.error}" + (f" (log: {o.log})" if o.log else "")
            click.echo(line.rstrip())
        c = result.counts()
        click.echo(f"{len(result.outcomes)} job(s): " + ", ".join(
            f"{n} {s}" for s, n in c.items() if n) + f"; logs in {output}/logs")
    failure = result.failure()
    if failure is not None:
        raise failure
