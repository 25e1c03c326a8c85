"""Options shared by several commands, defined once."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

import click

from headadapt_cli.robot import PRESETS, RobotChoice

force_option = click.option("--force", is_flag=True,
                            help="Replace an existing output headadapt wrote (never other files).")
json_option = click.option("--json", "as_json", is_flag=True,
                           help="Print the result as one JSON object on stdout.")
urdf_option = click.option("--urdf", type=click.Path(dir_okay=False), default=None,
                           help="Robot URDF (default: the robot's from example-robot-data).")


def _joint_list(ctx: click.Context, param: click.Parameter, value: str | None
                ) -> tuple[str, ...]:
    names = tuple(n.strip() for n in (value or "").split(",") if n.strip())
    if value is not None and not names:
        raise click.BadParameter("expected joint names j1,j2,…", param=param)
    return names


def robot_options(*, base_frame: bool = True) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """The robot options, defined once: ``--robot`` (a preset), ``--robot-file`` (TOML),
    ``--urdf``, ``--base-frame``, ``--tool-frame``, ``--arm-joints``; the command gets them as
    one ``robot`` keyword, a :class:`~headadapt_cli.robot.RobotChoice`. ``base_frame=False``:
    the command defines ``--base-frame`` itself (and gets it too)."""

    def decorate(f: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(f)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            frame = kwargs.pop("robot_base_frame") if base_frame else kwargs.get("base_frame")
            urdf, robot_file = kwargs.pop("urdf"), kwargs.pop("robot_file")
            choice = RobotChoice(
                robot=kwargs.pop("robot_name"),
                robot_file=None if robot_file is None else Path(robot_file),
                urdf=None if urdf is None else Path(urdf), base_frame=frame,
                tool_frame=kwargs.pop("tool_frame"), arm_joints=kwargs.pop("arm_joints"))
            return f(*args, robot=choice, **kwargs)

        options = [
            click.option("--robot", "robot_name", type=click.Choice(PRESETS), default=None,
                         help="Robot preset (default: the one the input files were made for, "
                              "else baxter)."),
            click.option("--robot-file", type=click.Path(dir_okay=False), default=None,
                         help="TOML robot description (URDF, base frame, arms' joints, tool "
                              "frames, grippers)."),
            urdf_option,
            click.option("--tool-frame", default=None,
                         help="Tool frame of a single-arm robot (default: the robot's)."),
            click.option("--arm-joints", callback=_joint_list, default=None,
                         metavar="J1,…,JN",
                         help="The arm's chain joints, base to tool, for any URDF (with --urdf, "
                              "--base-frame, --tool-frame)."),
        ]
        if base_frame:
            options.insert(3, click.option("--base-frame", "robot_base_frame", default=None,
                                           help="Frame poses are expressed in (default: the "
                                                "robot's)."))
        for option in reversed(options):
            wrapper = option(wrapper)
        return wrapper

    return decorate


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
