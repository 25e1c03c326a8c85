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
    click.echo(f"\n{'task':8} {'track':8} {'robot':7} {'adapted s':>9} {'demo s':>7} "
               f"{'task err mm':>11} {'IK fail':>7}  task metric")
    for r in result.runs:
        err = "n/a" if r.task_error_mm is None else f"{r.task_error_mm:.1f}"
        verdict = {True: "pass", False: "FAIL", None: "-"}[r.task_pass]
        click.echo(f"{r.task:8} {r.track:8} {r.robot:7} {r.duration_s:9.2f} {r.demo_s:7.2f} "
                   f"{err:>11} {r.ik_failures:7d}  {verdict}")
    click.echo(f"\nDone in {result.elapsed_s:.0f} s. Look at:")
    click.echo(f"  {output}/<task>/runs/<track>/joints.csv          joint trajectories")
    click.echo(f"  {output}/<task>/runs/<track>/trajectory.mcap     open in Foxglove")
    click.echo(f"  {output}/<task>/runs/<track>/summary.json        metrics")
    click.echo(f"  {result.report}                  every run's figures and metrics")
