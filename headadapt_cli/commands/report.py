"""``headadapt report``: adapt output directories -> HTML page, figures, metrics, CI checks."""

from __future__ import annotations

import click

from headadapt_cli.commands.options import PhaseProgress, force_option, json_option
from headadapt_cli.report.checks import CheckFailedError
from headadapt_cli.report.metrics import KEEP_OUT_RADIUS_M, METRICS


def _metric_help() -> str:
    return "\n".join(f"  {m.name:<27} {m.description}" + (f" [{m.unit}]" if m.unit else "")
                     for m in METRICS)


_HELP = f"""Report on one or more `adapt` output directories RUN... .

"Near the head" means TF >= 0.99 (the arm follows the head fully there).

Writes into REPORT_DIR a self-contained index.html (figures embedded, no network; several runs
side by side), metrics.json (the object --json prints) and every figure as PNG and SVG under
figures/. Inputs the runs name (index, head track, URDF) are used when still there; the report
says what is missing otherwise.

--fail-on 'METRIC OP VALUE' (OP: > >= < <= == !=; VALUE a number or true/false) fails when the
expression holds for any run, or when a run's value is n/a (not measured). Runs without METRIC
(a figure of another task) are skipped. Repeatable. Runs written with `adapt --baseline`: a
metric may be a baseline's (replay.METRIC, dmp.METRIC; the run's own also method.METRIC) and
VALUE may be one, e.g. 'method.hold_error_mm > dmp.hold_error_mm' (the method holds worse).

\b
Metrics:
{_metric_help()}
  task_<figure>_<stat>        the task's own figures (summary.json task_metrics) over the hold,
                              stat one of mean, p95, max, min, within_target, pass, e.g.
                              task_face_offset_pct_width_max (video),
                              task_eyes_to_book_m_min, task_book_gaze_angle_deg_max (book),
                              task_bottle_to_mouth_m_max (bottle)

\b
Exit codes: 0 written and every check passed, 1 bad input (not an adapt output directory,
unreadable file), 2 usage (unknown metric, malformed expression, output exists), 4 a --fail-on
check failed (the report is still written; the failed metrics and values are named on one line).

\b
Example:
  headadapt report run_a/ run_b/ -o report/ --fail-on 'final_error_mm>2' --fail-on 'ik_failures>0'
"""


@click.command("report", help=_HELP)
@click.argument("runs", nargs=-1, required=True, type=click.Path(file_okay=False),
                metavar="RUN...")
@click.option("-o", "--output", required=True, type=click.Path(file_okay=False),
              metavar="REPORT_DIR",
              help="Report directory (must not exist unless --force).")
@click.option("--fail-on", "fail_on", multiple=True, metavar="EXPR",
              help="Fail (exit 4) when EXPR holds for a run, e.g. 'final_error_mm>2'.")
@click.option("--keep-out", "keep_out", type=float, default=KEEP_OUT_RADIUS_M, show_default=True,
              help="Radius [m] of the keep-out sphere around the head centre.")
@click.option("-j", "--jobs", type=int, default=None,
              help="Processes drawing the runs' figures (default: one per core).")
@force_option
@json_option
@click.pass_context
def command(ctx, runs, output, fail_on, keep_out, jobs, force, as_json):
    from headadapt_cli.report.build import write_report

    with PhaseProgress(ctx, "reporting", enabled=not as_json) as progress:
        result = write_report(runs, output, fail_on=fail_on, force=force,
                              keep_out_radius_m=keep_out, progress=progress, jobs=jobs)
    if as_json:
        from headadapt_cli.outputs import dumps_json

        click.echo(dumps_json(result.to_json()))
    else:
        n_checks = len(result.checks)
        missing = sum(len(m) for m in result.missing.values())
        click.echo(f"wrote {output}/index.html: {len(result.labels)} run(s), "
                   f"{sum(len(f) for f in result.figures.values()) // 2} figure(s)"
                   + (f", {missing} input(s) missing" if missing else "")
                   + (f", {n_checks} check(s)" if n_checks else ""))
    if result.failure is not None:
        raise CheckFailedError(result.failure)
