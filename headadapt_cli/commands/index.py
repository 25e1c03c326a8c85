"""``headadapt index``: demonstration sets -> index."""

from __future__ import annotations

import click

from headadapt_cli.commands.options import force_option, json_option, robot_options


@click.command("index")
@click.argument("demosets", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Index file to write (e.g. demos.index).")
@click.option("--beta", "beta", type=float, default=0.1, show_default=True,
              help="Eq. 2 weight of head rotation against position [m/rad].")
@click.option("--k", "knn_k", type=int, default=1, show_default=True,
              help="Nearest demonstrations blended per step (1 = the paper's choice).")
@robot_options()
@force_option
@json_option
def command(demosets, output, beta, knn_k, robot, force, as_json):
    """Align demonstrations by phase into an index that `adapt` reads.

    \b
    Example:
      headadapt index demos.parquet more_demos.parquet -o book.index --beta 0.1
    """
    from headadapt_cli.pipeline import build_index_file

    info = build_index_file(demosets, output, beta, knn_k, force, robot)
    if as_json:
        from headadapt_cli.outputs import dumps_json

        click.echo(dumps_json(info))
    else:
        click.echo(f"wrote {output}: {len(info['demonstrations'])} demonstration(s), "
                   f"{_arm_text(info)}, {info['phase_points']} phase points")


def _arm_text(info: dict) -> str:
    """``left arm`` (Baxter's arms by name), ``robot jaco`` (a single-arm robot)."""
    from headadapt_cli.robot import SINGLE_ARM

    return f"robot {info['robot']}" if info["arm"] == SINGLE_ARM else f"{info['arm']} arm"
