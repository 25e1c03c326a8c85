"""``headadapt demo``: the whole pipeline on the simulated sample logs (``make demo``)."""

from __future__ import annotations

import click


@click.command("demo")
@click.argument("samples", type=click.Path(file_okay=False), default="sample_logs")
@click.option("-o", "--output", type=click.Path(file_okay=False), default="out",
              show_default=True, help="Output folder (one folder per task, and report/).")
@click.option("-j", "--jobs", type=int, default=None,
              help="Task folders run at a time, and processes drawing the report "
                   "(default: one per core).")
@click.pass_context
def command(ctx: click.Context, samples: str, output: str, jobs: int | None) -> None:
    """Ingest, index and adapt every task folder of SAMPLES (default sample_logs), then write
    one report over every run; prints a table of the runs and where to look.

    Outputs in OUTPUT are replaced only where headadapt wrote them.

    \b
    Example:
      headadapt demo sample_logs -o out
    """
    from headadapt_cli.sim.demo import run_demo

    quiet = ctx.find_root().obj.get("quiet", False)
    if jobs is not None and jobs < 1:
        raise click.BadParameter(f"{jobs}: must be at least 1", param_hint="--jobs")
    result = run_demo(samples, output, jobs=jobs,
                      say=(lambda msg: None) if quiet else (lambda msg: click.echo(msg, err=True)))
    names = list(dict.fromkeys(b[0] for r in result.runs for b in r.baselines))
    click.echo(f"\n{'task':8} {'track':8} {'robot':7} {'adapted s':>9} {'demo s':>7} "
               f"{'task err mm':>11} {'IK fail':>7} {'person':>6}  {'task metric':11} "
               f"{'hold err mm':>11}"
               + "".join(f"  {n + ' hold mm / task':>22}" for n in names))
    for r in result.runs:
        err = "n/a" if r.task_error_mm is None else f"{r.task_error_mm:.1f}"
        theirs = {b[0]: b for b in r.baselines}
        cells = "".join(f"  {_hold(theirs[n][1]) + ' / ' + _verdict(theirs[n][2]):>22}"
                        if n in theirs else f"  {'-':>22}" for n in names)
        click.echo(f"{r.task:8} {r.track:8} {r.robot:7} {r.duration_s:9.2f} {r.demo_s:7.2f} "
                   f"{err:>11} {r.ik_failures:7d} {_person(r.person_violations):>6}  "
                   f"{_verdict(r.task_pass):11} "
                   f"{_hold(r.hold_error_mm):>11}{cells}")
    click.echo(f"\nDone in {result.elapsed_s:.0f} s. Look at:")
    click.echo(f"  {output}/<task>/runs/<track>/joints.csv          joint trajectories")
    click.echo(f"  {output}/<task>/runs/<track>/trajectory.mcap     open in Foxglove")
    click.echo(f"  {output}/<task>/runs/<track>/summary.json        metrics")
    click.echo(f"  {result.report}                  every run's figures and metrics")


def _verdict(task_pass: bool | None) -> str:
    return {True: "pass", False: "FAIL", None: "-"}[task_pass]


def _person(violations: int) -> str:
    """The person check's verdict on a run: ``ok``, or its flagged samples."""
    return "ok" if violations == 0 else str(violations)


def _hold(mm: float | None) -> str:
    return "n/a" if mm is None else f"{mm:.1f}"
