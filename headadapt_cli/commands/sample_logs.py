"""``headadapt sample-logs``: regenerate the committed sample logs (``make sample-logs``)."""

from __future__ import annotations

import click


@click.command("sample-logs")
@click.option("-o", "--output", type=click.Path(file_okay=False), default="sample_logs",
              show_default=True, help="The sample_logs folder to (re)write.")
@click.pass_context
def command(ctx: click.Context, output: str) -> None:
    """Simulate the committed sample logs (Baxter's book, bottle, video; JACO's bottle) into
    OUTPUT and write its README. A task folder is replaced only where headadapt wrote it.

    \b
    Example:
      headadapt sample-logs -o sample_logs
    """
    from headadapt_cli.sim.samples import write_samples

    quiet = ctx.find_root().obj.get("quiet", False)
    manifests = write_samples(output, say=(lambda msg: None) if quiet
                              else (lambda msg: click.echo(msg, err=True)))
    files = [f for m in manifests.values() for f in m["files"]]
    click.echo(f"wrote {output}: {len(files)} file(s), {sum(f['bytes'] for f in files):,} bytes")
