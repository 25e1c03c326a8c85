"""Options shared by several commands, defined once."""

from __future__ import annotations

from types import TracebackType

import click

force_option = click.option("--force", is_flag=True,
                            help="Replace an existing output headadapt wrote (never other files).")
json_option = click.option("--json", "as_json", is_flag=True,
                           help="Print the result as one JSON object on stdout.")
urdf_option = click.option("--urdf", type=click.Path(dir_okay=False), default=None,
                           help="Robot URDF (default: Baxter from example-robot-data).")


def progress_enabled(ctx: click.Context) -> bool:
    """Progress bars only on a terminal and without --quiet."""
    import sys

    return not ctx.find_root().obj.get("quiet", False) and sys.stderr.isatty()


class PhaseProgress:
    """A progress bar over a phase in [0, 1] on a terminal; nothing otherwise."""

    def __init__(self, ctx: click.Context, label: str, enabled: bool = True) -> None:
        self._bar = (click.progressbar(length=1000, label=label, file=None)
                     if enabled and progress_enabled(ctx) else None)
        self._done = 0

    def __enter__(self) -> PhaseProgress:
        if self._bar is not None:
            self._bar.__enter__()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._bar is not None:
            self._bar.__exit__(exc_type, exc, tb)

    def __call__(self, fraction: float) -> None:
        n = int(min(max(fraction, 0.0), 1.0) * 1000)
        if self._bar is not None and n > self._done:
            self._bar.update(n - self._done)
            self._done = n
