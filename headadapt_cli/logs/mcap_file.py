"""Standalone MCAP files, profile ``ros2`` (CDR) or ``ros1`` (as ``mcap convert x.bag`` writes).

The container is read with the ``mcap`` library (indexed, seeking reader); messages are decoded
per channel with rosbags from the schema the file carries (``ros1msg``/``ros2msg``/``ros2idl``)
so a channel that does not decode costs only its own messages. A file without a summary, or
cut short (``salvage``), is read front to back with ``StreamReader`` up to its last complete
chunk.
"""

from __future__ import annotations

import os
import struct
from collections import Counter
from collections.abc import Collection, Iterator

from headadapt_cli.errors import InputError
from headadapt_cli.logs.base import Connection, LogReader, RawMessage, Salvage
from headadapt_cli.logs.capped import ChunkDataError, ChunkStream
from headadapt_cli.logs.types import CDR, ROS1, make_decoder, normalize_msgtype

#: MCAP message encoding -> serialisation; schema encoding -> definition format
SERIALIZATIONS = {"ros1": ROS1, "cdr": CDR}
SCHEMA_FORMATS = {"ros1msg": "msg", "ros2msg": "msg", "ros2idl": "idl"}
_READ_ERRORS = (EOFError, OSError, ValueError, struct.error, KeyError, AssertionError)


def _mcap_errors() -> tuple[type[BaseException], ...]:
    from mcap.exceptions import McapError

    return (McapError, *_READ_ERRORS)


class McapLogReader(LogReader):
    kinds = ("mcap-ros1", "mcap-ros2", "mcap")

    def open(self) -> None:
        from mcap.reader import SeekingReader

        self._file = self.path.open("rb")
        self._reader = None
        self._chunks: list[int] = []
        try:
            reader = SeekingReader(self._file)
            self.profile = reader.get_header().profile
            summary = reader.get_summary()
        except _mcap_errors() as err:
            reason = " ".join(str(a) for a in err.args) or type(err).__name__
            if not self.salvage:
                self._file.close()
                raise InputError(f"cannot read MCAP file ({reason}); it may be truncated: "
                                 "--salvage reads its complete chunks", path=self.path) from err
            self._scan(reason)
            return
        if summary is None:  # valid, but written without a summary section: scan it
            self._scan("")
            return
        self._reader = reader
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        self._set_channels(summary.schemas, summary.channels, Counter(counts), {})
        if summary.statistics and summary.statistics.message_count:
            self.start_ns = summary.statistics.message_start_time
            self.end_ns = summary.statistics.message_end_time

    def _set_channels(self, schemas: dict, channels: dict, counts: Counter,
                      spans: dict[int, list[int]]) -> None:
        self._msgtypes = {}
        self._topic_of = {cid: ch.topic for cid, ch in channels.items()}
        for cid, ch in sorted(channels.items()):
            schema = schemas.get(ch.schema_id)
            msgtype = normalize_msgtype(schema.name) if schema else "unknown/msg/Unknown"
            serialization = SERIALIZATIONS.get(ch.message_encoding, ch.message_encoding)
            definition = schema.data.decode("utf-8", "replace") if schema else ""
            fmt = SCHEMA_FORMATS.get(schema.encoding, "msg") if schema else "msg"
            decoder, why = make_decoder(msgtype, serialization, definition, fmt,
                                        ch.metadata.get("md5sum", ""))
            span = spans.get(cid, [None, None])
            self.connections.append(Connection(
                cid, ch.topic, msgtype, counts.get(cid, 0), decoder, why,
                ch.metadata.get("latching") == "1" or "transient_local" in
                ch.metadata.get("offered_qos_profiles", ""), span[0], span[1],
                ch.message_encoding))
            self._msgtypes[cid] = msgtype

    def _scan(self, reason: str) -> None:
        """Sequential read: learn schemas, channels and counts from the complete chunks."""
        from mcap.records import Channel, Message, Schema

        schemas: dict = {}
        channels: dict = {}
        counts: Counter = Counter()
        spans: dict[int, list[int]] = {}
        messages = 0
        good = 0
        for offset, records in self._records():
            if offset is not None:
                self._chunks.append(offset)
            for rec in records:
                if isinstance(rec, Schema):
                    schemas.setdefault(rec.id, rec)
                elif isinstance(rec, Channel):
                    channels.setdefault(rec.id, rec)
                elif isinstance(rec, Message):
                    counts[rec.channel_id] += 1
                    span = spans.setdefault(rec.channel_id, [rec.log_time, rec.log_time])
                    span[0], span[1] = min(span[0], rec.log_time), max(span[1], rec.log_time)
                    messages += 1
            good = self._file.tell()
        self._set_channels(schemas, channels, counts, spans)
        if spans:
            self.start_ns = min(s for s, _ in spans.values())
            self.end_ns = max(e for _, e in spans.values())
        if reason:
            if not self._chunks and not messages:
                raise InputError(f"cannot read MCAP file ({reason}) and no complete chunk is "
                                 "left to salvage", path=self.path)
            self.stats.salvage = Salvage(reason, self.size_bytes, good, len(self._chunks),
                                         messages)

    def _records(self) -> Iterator[tuple[int | None, list]]:
        """(chunk offset or None, records) in file order, up to the first damaged record."""
        from mcap.records import Chunk, Footer
        from mcap.stream_reader import StreamReader, breakup_chunk

        self._file.seek(0)
        stream = StreamReader(self._file, emit_chunks=True).records
        while True:
            offset = self._file.tell()
            try:
                rec = next(stream)
                records = breakup_chunk(rec) if isinstance(rec, Chunk) else [rec]
            except StopIteration:
                return
            except _mcap_errors():
                return
            yield (offset if isinstance(rec, Chunk) else None), records
            if isinstance(rec, Footer):
                return

    def _chunk_messages(self, ci, wanted: set[int]) -> Iterator[RawMessage]:
        """The wanted messages of the chunk ``ci`` (a chunk index) in record order, its data
        streamed: no message over the size limit is read, and the chunk is never held."""
        topic_of = self._topic_of
        msgtypes = self._msgtypes
        limit = self.max_message_bytes
        fd = self._file.fileno()
        head = os.pread(fd, 9 + 32, ci.chunk_start_offset)
        try:
            (n,) = _U32.unpack_from(head, 9 + 28)
            datapos = ci.chunk_start_offset + 9 + 32 + n + 8
            stream = ChunkStream(fd, datapos, ci.compressed_size, ci.compression or "none",
                                 ci.compressed_size if not ci.compression
                                 else ci.uncompressed_size)
            while stream.remaining() > 0:
                op, length = _REC_HEAD.unpack(stream.read(9))
                if op != _OPCODE_MESSAGE or length < 22:
                    stream.skip(length)
                    continue
                channel, _, log_time, _ = _MSG_HEAD.unpack(stream.read(22))
                size = length - 22
                if channel not in wanted:
                    stream.skip(size)
                elif size > limit:
                    self.stats.too_big(topic_of[channel], size)
                    stream.skip(size)
                else:
                    yield RawMessage(topic_of[channel], msgtypes[channel], log_time,
                                     stream.read(size), channel)
        except (ChunkDataError, struct.error, KeyError) as err:
            raise InputError(f"chunk at byte {ci.chunk_start_offset} is damaged ({err})",
                             path=self.path) from err

    def _indexed(self, wanted: set[int], ordered: bool) -> Iterator[RawMessage]:
        """File order, chunk by chunk, or log-time order (chunks merged as their times
        overlap; a chunk's wanted messages sorted in memory): only chunks holding a wanted
        channel are read."""
        from headadapt_cli.logs.ros1 import _merge_chunks

        assert self._reader is not None  # indexed reading needs the open reader
        summary = self._reader.get_summary()
        assert summary is not None  # open() scans a file without a summary instead
        chunks = [ci for ci in summary.chunk_indexes
                  if not ci.message_index_offsets or wanted.intersection(ci.message_index_offsets)]
        if not ordered:
            for ci in sorted(chunks, key=lambda c: c.chunk_start_offset):
                yield from self._chunk_messages(ci, wanted)
            return
        chunks.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
        by_offset = {ci.chunk_start_offset: ci for ci in chunks}
        yield from _merge_chunks(
            [(ci.message_start_time, ci.chunk_start_offset) for ci in chunks],
            lambda off: iter(sorted(self._chunk_messages(by_offset[off], wanted),
                                    key=lambda r: r.log_time_ns)))

    def close(self) -> None:
        self._file.close()

    def raw_messages(self, topics: Collection[str] | None = None, *,
                     ordered: bool = True) -> Iterator[RawMessage]:
        wanted = {c.conn for c in self.connections if topics is None or c.topic in topics}
        if not wanted:
            return
        msgtypes = self._msgtypes
        if self._reader is not None:
            yield from self._indexed(wanted, ordered)
            return
        from mcap.records import Message

        topic_of = {c.conn: c.topic for c in self.connections}
        for _, records in self._records():
            for rec in records:
                if isinstance(rec, Message) and rec.channel_id in wanted:
                    if len(rec.data) > self.max_message_bytes:
                        self.stats.too_big(topic_of[rec.channel_id], len(rec.data))
                        continue
                    yield RawMessage(topic_of[rec.channel_id], msgtypes[rec.channel_id],
                                     rec.log_time, rec.data, rec.channel_id)


_MSG_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_REC_HEAD = struct.Struct("<BQ")  # opcode, record length
_U32 = struct.Struct("<I")
_OPCODE_MESSAGE = 0x05


def read_profile(path) -> str:
    """The profile in an MCAP file's header (``ros1``, ``ros2`` or ``''``)."""
    from mcap.reader import SeekingReader

    with open(path, "rb") as f:
        try:
            return SeekingReader(f).get_header().profile
        except _mcap_errors() as err:
            raise InputError(f"not a readable MCAP file ({err})", path=path) from err
