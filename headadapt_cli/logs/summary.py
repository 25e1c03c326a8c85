"""``headadapt inspect``: what a log holds, like ``rosbag info``, and what ingest would use.

Counts and log-time ranges come from the container's index where it has them (ROS 1 bags, the
salvage scans); otherwise one pass over the raw messages counts them. Only the first message of
each topic is decoded (header frame, image encoding and size, tf frames), and no message over
the size limit is read.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from headadapt_cli.logs import CSV_KIND, detect_kind, open_log
from headadapt_cli.logs.base import DEFAULT_MAX_MESSAGE_MB, TopicInfo
from headadapt_cli.logs.fields import frame_name, has_field
from headadapt_cli.logs.topics import ROLES, TF_TYPES, plan_topics


@dataclass(frozen=True)
class TopicSummary:
    topic: str
    msgtype: str
    count: int
    start_s: float | None
    end_s: float | None
    rate_hz: float | None
    frame: str | None = None
    detail: str = ""
    decodable: bool = True
    encoding: str = ""  # message encoding as the file states it (ros1, cdr, json, ...)


@dataclass(frozen=True)
class LogSummary:
    """Times are seconds of the recorder's clock (``start_s``) and from the log's start."""

    path: str
    container: str
    profile: str
    size_bytes: int
    start_s: float | None
    duration_s: float
    messages: int
    topics: list[TopicSummary]
    roles: dict[str, str | None] = field(default_factory=dict)
    role_how: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    encodings: list[str] = field(default_factory=list)  # message encodings in the file
    decodable_topics: int = 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _detail(msgtype: str, msg: Any) -> tuple[str | None, str]:
    """(header frame, a short description) of one decoded message."""
    frame = frame_name(msg.header.frame_id) if has_field(msg, "header") else None
    if msgtype == "sensor_msgs/msg/Image":
        return frame, f"{msg.width}x{msg.height} {msg.encoding}"
    if msgtype == "sensor_msgs/msg/CameraInfo":
        return frame, f"{msg.width}x{msg.height}"
    if msgtype == "sensor_msgs/msg/JointState":
        return frame, f"{len(msg.name)} joint names"
    if msgtype in TF_TYPES:
        edges = [f"{frame_name(t.header.frame_id)}->{frame_name(t.child_frame_id)}"
                 for t in msg.transforms]
        return None, ", ".join(edges[:6]) + (" ..." if len(edges) > 6 else "")
    return frame, ""


def inspect_log(path: str | Path, *, salvage: bool = False,
                max_message_mb: float = DEFAULT_MAX_MESSAGE_MB) -> LogSummary:
    """Summarise one log (any container, or a Baxter joint CSV). Counts and time ranges come
    from the container's index where it has them; only each topic's first message is then
    read. ``profile`` is the file's own (``''`` when it states none)."""
    path, kind = detect_kind(path)
    if kind == CSV_KIND:
        return _inspect_csv(path)
    with open_log(path, salvage=salvage, max_message_mb=max_message_mb) as log:
        decoders = {c.conn: c.decoder for c in log.connections}
        first: dict[str, tuple[str | None, str]] = {}
        msgtypes = {c.topic: c.msgtype for c in log.connections}
        encodings: dict[str, set[str]] = {}
        for c in log.connections:
            encodings.setdefault(c.topic, set()).add(c.encoding)
        counts: dict[str, int] = {}
        spans: dict[str, list[int]] = {}
        if log.indexed_spans():  # counts and ranges from the index: only first messages read
            for t, info in log.topics().items():
                counts[t] = info.count
                if info.start_ns is not None and info.end_ns is not None:
                    spans[t] = [info.start_ns, info.end_ns]
            raws = log.first_messages()
        else:
            raws = log.raw_messages()
        for raw in raws:
            if not log.indexed_spans():
                counts[raw.topic] = counts.get(raw.topic, 0) + 1
                span = spans.setdefault(raw.topic, [raw.log_time_ns, raw.log_time_ns])
                span[0] = min(span[0], raw.log_time_ns)
                span[1] = max(span[1], raw.log_time_ns)
            decoder = decoders.get(raw.conn)
            if raw.topic not in first and decoder is not None:
                try:
                    first[raw.topic] = _detail(raw.msgtype, decoder(raw.data))
                except Exception:  # counted below as a topic that does not decode
                    log.stats.undecodable[raw.topic] += 1
        if not log.indexed_spans():
            for t, n in log.stats.oversized.items():
                counts[t] = counts.get(t, 0) + n
        t0 = min((s for s, _ in spans.values()), default=None)
        decodable = {t: i.decodable for t, i in log.topics().items()}
        topics = []
        for topic in sorted(msgtypes):
            n = counts.get(topic, 0)
            topic_span = spans.get(topic)
            info = TopicInfo(topic, msgtypes[topic], n, *(topic_span or (None, None)))
            frame, detail = first.get(topic, (None, ""))
            topics.append(TopicSummary(
                topic, msgtypes[topic], n,
                None if topic_span is None or t0 is None else (topic_span[0] - t0) * 1e-9,
                None if topic_span is None or t0 is None else (topic_span[1] - t0) * 1e-9,
                info.rate_hz, frame, detail, decodable.get(topic, True),
                ",".join(sorted(e for e in encodings.get(topic, ()) if e))))
        found = {t.topic: TopicInfo(t.topic, t.msgtype, t.count) for t in topics}
        plan = plan_topics(found)
        warnings = [f"topic {c.topic}: {c.msgtype} {c.why}; skipped"
                    for c in log.connections if c.decoder is None]
        warnings += log.stats.warnings()
        end = max((e for _, e in spans.values()), default=None)
        return LogSummary(
            str(path), kind, log.profile, log.size_bytes,
            None if t0 is None else t0 * 1e-9,
            0.0 if t0 is None or end is None else (end - t0) * 1e-9,
            sum(counts.values()), topics, dict(plan.topics), dict(plan.how), warnings,
            sorted({e for c in log.connections for e in [c.encoding] if e}),
            sum(1 for t in topics if t.decodable))


def _csv_robot(path: Path):
    """The preset robot whose joints a joint CSV's header names most of (Baxter's when none)."""
    import csv

    from headadapt_cli.robot import PRESETS, preset_robot

    try:
        with path.open(newline="") as f:
            header = set(next(csv.reader(f), []))
    except (OSError, UnicodeDecodeError, csv.Error):
        header = set()    # read_joint_csv says what is wrong with the file
    robots = [preset_robot(name) for name in PRESETS]
    return max(robots, key=lambda r: len(header & set(r.all_joint_names)))


def _inspect_csv(path: Path) -> LogSummary:
    from headadapt_cli.logs.baxter_csv import read_joint_csv

    robot = _csv_robot(path)
    data = read_joint_csv(path, robot)
    n = len(data.t_s)
    span = float(data.t_s.max() - data.t_s.min()) if n else 0.0
    rate = (n - 1) / span if n > 1 and span > 0 else None
    columns = TopicSummary("(joint CSV)", f"{robot.name} joint CSV", n, float(data.t_s.min()),
                           float(data.t_s.max()), rate, None, f"{len(data.columns)} columns")
    roles: dict[str, str | None] = {name: None for name in ROLES}
    roles["joints"] = "(joint CSV)"
    warnings = ["no head pose in a joint CSV: ingest needs --head-track FILE"]
    return LogSummary(str(path), CSV_KIND, "", path.stat().st_size, None, span, n, [columns],
                      roles, {"joints": "csv"}, warnings)
