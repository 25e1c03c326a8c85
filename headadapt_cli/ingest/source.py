"""What one log provides: open it, choose a topic per role, choose the head source, and stream
it once for the arm and/or the head (:func:`read_log`).

The head source is the one given, or (``auto``) the first the log allows: a head pose topic
(``topic``), the tf frame ``head_frame`` (``tf``), else depth frames through the head-pose
estimator (``depth``). Head poses are put in the base frame by :mod:`headadapt_cli.logs.head`.
Topics chosen per role, the head source and why are logged at INFO.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.errors import InputError
from headadapt_cli.ingest.options import IngestOptions
from headadapt_cli.logs.head import HeadSamples, head_from_tf, head_from_topic, read_extrinsics
from headadapt_cli.logs.series import clean
from headadapt_cli.model import ARMS

if TYPE_CHECKING:
    from headadapt_cli.logs.base import TopicInfo
    from headadapt_cli.logs.streams import LogStreams
    from headadapt_cli.logs.topics import TopicPlan

log = logging.getLogger(__name__)

ARM_ROLES = ("joints", *(f"{k}_{a}" for k in ("endpoint", "gripper") for a in ARMS))
#: how :func:`headadapt_cli.logs.topics.plan_topics` chose a topic, in the log's words
_HOW = {"chosen": "option"}


def default_task(path: str | Path) -> str:
    """The task from a log's name: ``bottle_03.bag`` -> ``bottle``; ``unknown`` if none."""
    stem = log_stem(Path(path))
    task = re.sub(r"[\s_.-]*\d+$", "", stem)
    return task if re.search(r"[A-Za-z]", task) else "unknown"


def log_stem(path: Path) -> str:
    """A log's name without its container suffix: ``book_01.bag`` -> ``book_01``."""
    name = path.name
    for suffix in (".bag.active", ".bag", ".mcap", ".db3", ".csv"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


@dataclass(frozen=True)
class LogData:
    """One pass over a log: its streams, the head samples (if asked), its container kind, the
    topic chosen per role and the topics that cannot be decoded (and why)."""

    streams: LogStreams
    head: HeadSamples | None
    kind: str
    topics: dict[str, str | None]
    skipped: list[str]  # topics that cannot be decoded, and why


def read_log(path: Path, options: IngestOptions, *, head: bool, arm: bool,
             progress: Callable[[float], None] | None) -> LogData:
    """Open ``path``, choose its topics and stream it once for the head and/or the arm."""
    from headadapt_cli.logs import open_log
    from headadapt_cli.logs.streams import collect_streams
    from headadapt_cli.logs.topics import plan_topics, require

    depth_head = None
    with open_log(path, salvage=options.salvage, max_message_mb=options.max_message_mb) as lg:
        found = lg.topics()
        if lg.start_ns is None or not any(i.count for i in found.values()):
            raise InputError("log has no messages", path=path)
        plan = plan_topics(found, options.topic_overrides, path)
        source = _head_source(options, plan, found, path) if head else ""
        if arm:
            require(plan, "joints", found, path, "joint state")
        if source == "topic":
            require(plan, "head", found, path, "head pose")
        # Baxter's endpoint_state and gripper topics; any other arm: its joint states alone
        roles = (list(ARM_ROLES) if options.robot_spec.is_baxter else ["joints"]) if arm else []
        if source in ("topic", "tf"):
            roles += ["tf", "tf_static"] + (["head"] if source == "topic" else [])
        _log_topics(path, plan, roles + (["depth"] if source == "depth" else []))
        if source == "depth":
            from headadapt_cli.headpose.logtrack import estimate_head_from_depth

            depth_head = estimate_head_from_depth(lg, plan["depth"], base_frame=options.base_frame,
                                                  extrinsics=options.extrinsics)
        frames: tuple[str, ...] = ()
        if source == "tf":
            assert options.head_frame is not None  # the tf source has one (IngestOptions, auto)
            frames = (options.head_frame,)
        streams = collect_streams(lg, {r: plan[r] for r in roles}, robot=options.robot_spec,
                                  clock=options.clock,
                                  required_frames=frames, progress=progress)
        kind = lg.kind
        skipped = [f"{c.topic}: {c.count} message(s) of {c.msgtype} not read ({c.why})"
                   for c in lg.connections if c.decoder is None]
    samples = depth_head
    if source in ("topic", "tf"):
        samples = _head_samples(source, streams, plan, options, path)
    return LogData(streams, samples, kind, dict(plan.topics), skipped)


def _log_topics(path: Path, plan: TopicPlan, roles: list[str]) -> None:
    """Log the topic used for each role, and how it was chosen (option, default, by type)."""
    for role in roles:
        topic = plan[role]
        if topic is not None:
            how = plan.how.get(role, "")
            log.info("%s: %s topic %s (%s)", path, role, topic, _HOW.get(how, how))


def _head_source(options: IngestOptions, plan: TopicPlan, found: Mapping[str, TopicInfo],
                 path: Path) -> str:
    """``topic``, ``tf`` or ``depth``: as given, or (``auto``) the first the log allows."""
    source, why = _choose_head_source(options, plan, found, path)
    topic = {"topic": plan["head"], "tf": f"tf frame {options.head_frame}",
             "depth": plan["depth"]}.get(source)
    log.info("%s: head source %s (%s) from %s", path, source, why, topic)
    return source


def _choose_head_source(options: IngestOptions, plan: TopicPlan,
                        found: Mapping[str, TopicInfo], path: Path) -> tuple[str, str]:
    from headadapt_cli.logs.topics import describe

    if options.head_source != "auto":
        return options.head_source, "given"
    if plan["head"] is not None:
        return "topic", "a head pose topic"
    if options.head_frame:
        return "tf", "no head pose topic; --head-frame given"
    if plan["depth"] is not None:
        return "depth", "no head pose topic nor --head-frame; a depth topic"
    if plan.candidates.get("head"):
        raise InputError(f"no head topic chosen: several pose topics "
                         f"({', '.join(plan.candidates['head'])}); choose one with --head-topic",
                         path=path)
    raise InputError(f"no head pose: no PoseStamped/TransformStamped topic (topics found: "
                     f"{describe(found)}); choose one with --head-topic, or --head-source tf "
                     "--head-frame FRAME, or give --head-track FILE", path=path)


def _head_samples(source: str, streams: LogStreams, plan: TopicPlan, options: IngestOptions,
                  path: Path) -> HeadSamples:
    extrinsics = (read_extrinsics(options.extrinsics, options.base_frame)
                  if options.extrinsics else [])
    if source == "topic":
        return head_from_topic(streams.head, streams.head_frames, streams.tf,
                               options.base_frame, extrinsics,
                               {"path": path, "topic": plan["head"]})
    assert options.head_frame is not None  # the tf source has one (IngestOptions, auto)
    return head_from_tf(streams.tf, options.base_frame, options.head_frame, extrinsics,
                        {"path": path, "topic": plan["tf"]})


def clean_head(head: HeadSamples, path: Path) -> tuple[NDArray[np.int64], NDArray, dict]:
    """The head samples' stamps, poses and counts after cleaning (:func:`logs.series.clean`);
    no valid pose at all is an error naming the log and the topic."""
    s = clean(head.topic or "head", head.t_ns, head.T_base_head, head.counts)
    if len(s) == 0 or not np.isfinite(s.values).all(axis=1).any():
        raise InputError(f"no valid head pose ({head.counts.get('samples', 0)} samples, all "
                         "NaN or zero quaternions)", path=path, topic=head.topic)
    return s.t_ns, s.values, s.counts
