"""What every log reader yields and counts, and the decoding they share.

A reader is a context manager over one log. ``raw_messages(topics)`` yields the container's
bytes in log-time order; ``messages(topics)`` decodes them one by one: a message that does not
decode, or whose type has no definition, is skipped and counted in ``stats`` instead of
stopping the read.

Every message is size-checked before it is read out of its container: one whose declared size
exceeds the reader's ``max_message_bytes`` is skipped and counted in ``stats.oversized``
(``raw_messages``), and ``messages(topics)`` refuses it on a topic asked for by name.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import ClassVar, NamedTuple

from headadapt_cli.errors import InputError, UsageError
from headadapt_cli.logs.types import Decoder

#: the largest message read by default [MB = 10**6 bytes] (``--max-message-mb``); a 640x480
#: 16UC1 depth frame is 0.6 MB, a 1920x1080 rgb8 frame 6.2 MB
DEFAULT_MAX_MESSAGE_MB = 64.0
MB = 1_000_000


class RawMessage(NamedTuple):
    """One message as stored: ``log_time_ns`` [ns since the epoch of the recorder]."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes | memoryview
    conn: int


class LogMessage(NamedTuple):
    """One decoded message (a rosbags message object)."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: object


@dataclass(frozen=True)
class Connection:
    """A topic's stream in the container: ``count`` messages between log times ``start_ns`` and
    ``end_ns`` (``None`` where the index does not say); ``decoder`` is ``None`` when no
    definition is known (``why``, one line). ``encoding``: the message encoding as the file
    states it (``ros1``, ``cdr``, ``json``, ...)."""

    conn: int
    topic: str
    msgtype: str
    count: int
    decoder: Decoder | None
    why: str = ""
    latched: bool = False
    start_ns: int | None = None
    end_ns: int | None = None
    encoding: str = ""


@dataclass(frozen=True)
class TopicInfo:
    """Summary of one topic: message type, count, log-time range [ns]."""

    topic: str
    msgtype: str
    count: int
    start_ns: int | None = None
    end_ns: int | None = None
    decodable: bool = True

    @property
    def rate_hz(self) -> float | None:
        if self.start_ns is None or self.end_ns is None or self.count < 2:
            return None
        span = (self.end_ns - self.start_ns) * 1e-9
        return (self.count - 1) / span if span > 0 else None


@dataclass(frozen=True)
class Salvage:
    """What a sequential scan of a damaged file recovered."""

    reason: str
    bytes_total: int
    bytes_recovered: int
    chunks_recovered: int
    messages_recovered: int

    @property
    def fraction(self) -> float:
        return self.bytes_recovered / self.bytes_total if self.bytes_total else 0.0


@dataclass
class ReadStats:
    """Counts gathered while reading (mutable: it fills as the log is read)."""

    decoded: int = 0
    undecodable: Counter = field(default_factory=Counter)  # topic -> messages that failed
    no_definition: Counter = field(default_factory=Counter)  # topic -> messages skipped
    oversized: Counter = field(default_factory=Counter)  # topic -> messages over the limit
    oversized_bytes: dict[str, int] = field(default_factory=dict)  # topic -> largest declared
    max_message_bytes: int = 0
    salvage: Salvage | None = None

    def too_big(self, topic: str, size: int) -> None:
        """Count one message of ``topic`` skipped for its declared ``size`` [bytes]."""
        self.oversized[topic] += 1
        self.oversized_bytes[topic] = max(size, self.oversized_bytes.get(topic, 0))

    def warnings(self) -> list[str]:
        out = [f"{topic}: {n} message(s) did not decode and were skipped"
               for topic, n in sorted(self.undecodable.items())]
        out += [f"{topic}: {n} message(s) of a type without definition were skipped"
                for topic, n in sorted(self.no_definition.items())]
        out += [f"{topic}: {n} message(s) over the {_mb(self.max_message_bytes)} limit were "
                f"skipped (largest declares {_mb(self.oversized_bytes[topic])}; "
                "--max-message-mb raises the limit)"
                for topic, n in sorted(self.oversized.items())]
        if self.salvage is not None:
            s = self.salvage
            out.append(f"salvaged {s.messages_recovered} message(s) in {s.chunks_recovered} "
                       f"complete chunk(s), {100 * s.fraction:.1f} % of the file ({s.reason})")
        return out


def _mb(n: int) -> str:
    return f"{n / MB:.6g} MB"


def max_message_bytes(max_message_mb: float) -> int:
    """``--max-message-mb`` in bytes, checked (positive, finite)."""
    if not (max_message_mb > 0 and max_message_mb < float("inf")):
        raise UsageError(f"--max-message-mb must be a positive number of MB, not "
                         f"{max_message_mb}")
    return int(max_message_mb * MB)


def _merge(fn, a: int | None, b: int | None) -> int | None:
    return b if a is None else a if b is None else fn(a, b)


class LogReader(ABC):
    """Base of the readers: one per container kind (see ``headadapt_cli.logs.READERS``)."""

    kinds: ClassVar[tuple[str, ...]]

    def __init__(self, path: Path, kind: str, *, salvage: bool = False,
                 max_message_mb: float = DEFAULT_MAX_MESSAGE_MB) -> None:
        self.path = path
        self.kind = kind
        self.salvage = salvage
        self.max_message_mb = max_message_mb
        self.max_message_bytes = max_message_bytes(max_message_mb)
        self.profile = ""
        self.connections: list[Connection] = []
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.stats = ReadStats(max_message_bytes=self.max_message_bytes)

    # -- to implement ------------------------------------------------------------------------

    @abstractmethod
    def open(self) -> None:
        """Open the container; fill ``connections``, ``profile``, ``start_ns``/``end_ns``."""

    @abstractmethod
    def close(self) -> None: ...

    @abstractmethod
    def raw_messages(self, topics: Collection[str] | None = None, *,
                     ordered: bool = True) -> Iterator[RawMessage]:
        """Messages of ``topics`` (all when ``None``), undecoded, in log-time order; with
        ``ordered`` false in the file's order where that is faster (chunk by chunk). A message
        larger than ``max_message_bytes`` is not read: ``stats.too_big`` counts it."""

    # -- shared ------------------------------------------------------------------------------

    def __enter__(self) -> LogReader:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    @property
    def size_bytes(self) -> int:
        if self.path.is_dir():
            return sum(p.stat().st_size for p in self.path.iterdir() if p.is_file())
        return self.path.stat().st_size

    def topics(self) -> dict[str, TopicInfo]:
        """Topic -> type, count and log-time range, as the container's index says."""
        out: dict[str, TopicInfo] = {}
        for c in self.connections:
            have = out.get(c.topic) or TopicInfo(c.topic, c.msgtype, 0)
            out[c.topic] = TopicInfo(c.topic, c.msgtype, have.count + c.count,
                                     _merge(min, have.start_ns, c.start_ns),
                                     _merge(max, have.end_ns, c.end_ns),
                                     have.decodable and c.decoder is not None)
        return out

    def first_messages(self) -> Iterator[RawMessage]:
        """The first message (in file order) of each topic that has one and whose first
        message is within the size limit; readers with an index read only those."""
        left = {c.topic for c in self.connections}
        for raw in self.raw_messages(ordered=False):
            if raw.topic in left:
                left.discard(raw.topic)
                yield raw
                if not left:
                    return

    def indexed_spans(self) -> bool:
        """Whether every connection's count and time range come from the index."""
        return all(c.start_ns is not None or not c.count for c in self.connections)

    def messages(self, topics: Collection[str] | None = None, *, ordered: bool = True,
                 partial: bool = False) -> Iterator[LogMessage]:
        """Decoded messages of ``topics``; failures are counted in ``stats``, not raised.

        ``partial``: the hot types (joint and endpoint states) decoded only as far as
        :mod:`headadapt_cli.logs.partial` says, for speed. A message over the size limit on a
        topic of ``topics`` is refused (``InputError``); with ``topics`` ``None`` it is
        skipped and counted."""
        decoders: dict[int, Callable | None] = {c.conn: c.decoder for c in self.connections}
        if partial:
            from headadapt_cli.logs.partial import partial_decoder

            for c in self.connections:
                if c.decoder is not None:
                    decoders[c.conn] = partial_decoder(c.decoder) or c.decoder
        stats = self.stats
        needed = set(topics) if topics is not None else set()
        for raw in self.raw_messages(topics, ordered=ordered):
            if stats.oversized and needed:
                self._refuse_oversized(needed)
            decoder = decoders.get(raw.conn)
            if decoder is None:
                stats.no_definition[raw.topic] += 1
                continue
            try:
                msg = decoder(raw.data)
            except Exception:  # generated deserialisers raise many types on damaged bytes
                stats.undecodable[raw.topic] += 1
                continue
            stats.decoded += 1
            yield LogMessage(raw.topic, raw.msgtype, raw.log_time_ns, msg)
        if stats.oversized and needed:
            self._refuse_oversized(needed)

    def _refuse_oversized(self, needed: set[str]) -> None:
        for topic in sorted(needed.intersection(self.stats.oversized)):
            size = self.stats.oversized_bytes[topic]
            raise InputError(f"a message declares {size} bytes ({_mb(size)}), over the "
                             f"{_mb(self.max_message_bytes)} limit; raise --max-message-mb to "
                             "read it", path=self.path, topic=topic)
