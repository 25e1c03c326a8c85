"""``headadapt inspect``: summarise logs, like ``rosbag info``."""

from __future__ import annotations

from datetime import UTC, datetime

import click

from headadapt_cli.commands.options import json_option
from headadapt_cli.logs.base import DEFAULT_MAX_MESSAGE_MB


def _when(t_s: float | None) -> str:
    if t_s is None:
        return "-"
    return datetime.fromtimestamp(t_s, tz=UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return ""


def format_summary(s) -> str:
    """The text report of one :class:`~headadapt_cli.logs.summary.LogSummary`."""
    profile = f"profile {s.profile}" if s.profile else "no profile stated"
    n = len(s.topics)
    lines = [
        f"path:       {s.path}",
        f"container:  {s.container} ({profile}), {_size(s.size_bytes)}",
        f"encoding:   {', '.join(s.encodings) or '-'}; {s.decodable_topics} of {n} topic(s) "
        "can be decoded",
        f"duration:   {s.duration_s:.3f} s",
        f"start:      {_when(s.start_s)} UTC" if s.start_s else "start:      -",
        f"messages:   {s.messages}",
        "topics:",
    ]
    width = max((len(t.topic) for t in s.topics), default=10)
    tw = max((len(t.msgtype) for t in s.topics), default=10)
    for t in s.topics:
        rate = f"{t.rate_hz:7.1f} Hz" if t.rate_hz else "        - "
        extra = []
        if t.frame:
            extra.append(f"frame {t.frame}")
        if t.detail:
            extra.append(t.detail)
        if not t.decodable:
            extra.append("NOT DECODABLE")
        lines.append(f"  {t.topic:<{width}}  {t.msgtype:<{tw}}  {t.count:7d} msgs {rate}"
                     + (f"  {'; '.join(extra)}" if extra else ""))
    lines.append("ingest would use:")
    for role, topic in s.roles.items():
        lines.append(f"  {role:<15} {topic or '-'}  ({s.role_how.get(role, '')})")
    for w in s.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


@click.command("inspect")
@click.argument("logs", nargs=-1, required=True, type=click.Path())
@click.option("--salvage", is_flag=True, help="Read truncated files up to their last complete "
              "chunk.")
@click.option("--max-message-mb", type=float, default=DEFAULT_MAX_MESSAGE_MB,
              show_default=True, help="Largest message read [MB]; larger ones are skipped and "
              "counted (from the index).")
@json_option
def command(logs: tuple[str, ...], salvage: bool, max_message_mb: float, as_json: bool) -> None:
    """Summarise LOGS: container, duration, topics (type, count, rate, frame) and the topics
    ingest would use for head, joints, end-effector, gripper, depth, RGB, camera info and tf.

    \b
    Example:
      headadapt inspect demo1.bag demo2.mcap
      headadapt inspect --json rosbag2_dir/
    Exit codes: 0 ok, 1 unreadable or unrecognised log, 2 bad option.
    """
    from headadapt_cli.logs.summary import inspect_log

    summaries = [inspect_log(p, salvage=salvage, max_message_mb=max_message_mb) for p in logs]
    if as_json:
        from headadapt_cli.outputs import dumps_json

        click.echo(dumps_json([s.to_dict() for s in summaries], indent=1))
        return
    click.echo("\n\n".join(format_summary(s) for s in summaries))
