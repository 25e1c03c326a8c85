"""What every log reader yields and counts, and the decoding they share.

A reader is a context manager over one log. ``raw_messages(topics)`` yields the container's
bytes in log-time order; ``messages(topics)`` decodes them one by one: a message that does not
decode, or whose type has no definition, is skipped and counted in ``stats`` instead of
stopping the read.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import ClassVar, NamedTuple

from headadapt_cli.logs.types import Decoder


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
    definition is known (``why``)."""

    conn: int
    topic: str
    msgtype: str
    count: int
    decoder: Decoder | None
    why: str = ""
    latched: bool = False
    start_ns: int | None = None
    end_ns: int | None = None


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
    salvage: Salvage | None = None

    def warnings(self) -> list[str]:
        out = [f"{topic}: {n} message(s) did not decode and were skipped"
               for topic, n in sorted(self.undecodable.items())]
        out += [f"{topic}: {n} message(s) of a type without definition were skipped"
                for topic, n in sorted(self.no_definition.items())]
        if self.salvage is not None:
            s = self.salvage
            out.append(f"salvaged {s.messages_recovered} message(s) in {s.chunks_recovered} "
                       f"complete chunk(s), {100 * s.fraction:.1f} % of the file ({s.reason})")
        return out


def _merge(fn, a: int | None, b: int | None) -> int | None:
    return b if a is None else a if b is None else fn(a, b)


class LogReader(ABC):
    """Base of the readers: one per container kind (see ``headadapt_cli.logs.READERS``)."""

    kinds: ClassVar[tuple[str, ...]]

    def __init__(self, path: Path, kind: str, *, salvage: bool = False) -> None:
        self.path = path
        self.kind = kind
        self.salvage = salvage
        self.profile = ""
        self.connections: list[Connection] = []
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.stats = ReadStats()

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
        ``ordered`` false in the file's order where that is faster (chunk by chunk)."""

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

    def messages(self, topics: Collection[str] | None = None, *, ordered: bool = True,
                 partial: bool = False) -> Iterator[LogMessage]:
        """Decoded messages of ``topics``; failures are counted in ``stats``, not raised.

        ``partial``: the hot types (joint and endpoint states) decoded only as far as
        :mod:`headadapt_cli.logs.partial` says, for speed."""
        decoders: dict[int, Callable | None] = {c.conn: c.decoder for c in self.connections}
        if partial:
            from headadapt_cli.logs.partial import partial_decoder

            for c in self.connections:
                if c.decoder is not None:
                    decoders[c.conn] = partial_decoder(c.decoder) or c.decoder
        stats = self.stats
        for raw in self.raw_messages(topics, ordered=ordered):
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
