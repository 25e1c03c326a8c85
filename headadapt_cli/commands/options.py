"""Options shared by several commands, defined once."""

from __future__ import annotations

import click

force_option = click.option("--force", is_flag=True, help="Replace an existing output.")
json_option = click.option("--json", "as_json", is_flag=True,
                           help="Print the result as one JSON object on stdout.")
urdf_option = click.option("--urdf", type=click.Path(dir_okay=False), default=None,
                           help="Robot URDF (default: Baxter from example-robot-data).")


def progress_enabled(ctx: click.Context) -> bool:
    """Progress bars only on a terminal and without --quiet."""
    import sys

    return not ctx.find_root().obj.get("quiet", False) and sys.stderr.isatty()
