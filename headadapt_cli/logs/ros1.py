"""ROS 1 bags (v2.0; uncompressed, bz2 or lz4 chunks).

An indexed bag is read with ``rosbags.rosbag1.Reader``; decoders are built per connection from
the definitions in the bag, so one connection without a usable definition costs only its own
messages. A bag without index (``.bag.active`` of an interrupted recording) or cut short is
refused unless ``salvage``: then a sequential chunk scan recovers every complete chunk.
"""

from __future__ import annotations

import bz2
import struct
from collections import Counter
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import BinaryIO

from headadapt_cli.errors import InputError
from headadapt_cli.logs.base import Connection, LogReader, RawMessage, Salvage
from headadapt_cli.logs.types import ROS1, make_decoder, normalize_msgtype

MAGIC = b"#ROSBAG V2.0\n"
OP_MSG_DATA, OP_BAG_HEADER, OP_INDEX_DATA, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7
_U32 = struct.Struct("<I")


def _decoder_for(msgtype: str, msgdef: str, md5sum: str) -> tuple:
    return make_decoder(msgtype, ROS1, msgdef, "msg", "" if md5sum == "*" else md5sum)


class Ros1BagReader(LogReader):
    kinds = ("ros1-bag",)

    def open(self) -> None:
        from rosbags.rosbag1 import Reader, ReaderError

        self.profile = "ros1"
        self._reader = None
        self._scan: _ChunkScan | None = None
        reader = Reader(self.path)
        try:
            reader.open()
        except (ReaderError, struct.error, OSError, AssertionError, KeyError) as err:
            if not self.salvage:
                raise InputError(f"cannot read ROS 1 bag ({_reason(err)}); it may be truncated "
                                 "or an interrupted recording: --salvage reads its complete "
                                 "chunks", path=self.path) from err
            self._scan = _ChunkScan(self.path)
            self.stats.salvage = self._scan.run(_reason(err))
            self.connections = self._scan.connections()
            self.start_ns, self.end_ns = self._scan.start_ns, self._scan.end_ns
            return
        self._reader = reader
        self._rconns = {}
        for rc in reader.connections:
            decoder, why = _decoder_for(rc.msgtype, rc.msgdef.data, rc.digest)
            index = reader.indexes.get(rc.id) or [None]
            self.connections.append(Connection(
                rc.id, rc.topic, rc.msgtype, rc.msgcount, decoder, why, bool(rc.ext.latching),
                index[0] and index[0].time, index[-1] and index[-1].time))
            self._rconns[rc.id] = rc
        if reader.message_count:
            self.start_ns, self.end_ns = reader.start_time, reader.end_time - 1

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def raw_messages(self, topics: Collection[str] | None = None, *,
                     ordered: bool = True) -> Iterator[RawMessage]:
        if self._scan is not None:
            yield from self._scan.messages(topics)
            return
        conns = [c for c in self.connections if topics is None or c.topic in topics]
        if not conns:
            return
        if topics is not None and self._uncompressed():
            yield from self._indexed_records(conns)
            return
        msgtypes = {c.conn: c.msgtype for c in conns}
        rconns = [self._rconns[c.conn] for c in conns]
        for rc, t_ns, data in self._reader.messages(connections=rconns):
            yield RawMessage(rc.topic, msgtypes[rc.id], t_ns, data, rc.id)

    def _uncompressed(self) -> bool:
        from rosbags.rosbag1.reader import decompressors

        none = decompressors["none"]
        return all(ch.decompressor is none for ch in self._reader.chunks.values())

    def _indexed_records(self, conns: list[Connection]) -> Iterator[RawMessage]:
        """Some topics of an uncompressed bag: read each record where the index says, so the
        bytes of the other topics (images) are never read."""
        import heapq
        import os

        reader = self._reader
        fd = reader.bio.fileno()
        chunks = reader.chunks
        info = {c.conn: (c.topic, c.msgtype) for c in conns}
        for entry in heapq.merge(*(reader.indexes[c.conn] for c in conns)):
            pos = chunks[entry.chunk_pos].datapos + entry.offset
            while True:
                buf = os.pread(fd, 1024, pos)
                (n,) = _U32.unpack_from(buf, 0)
                if len(buf) < n + 8:
                    buf = os.pread(fd, n + 8, pos)
                (m,) = _U32.unpack_from(buf, 4 + n)
                if _header_value(buf, 4, n, b"op=", 1) == bytes([OP_MSG_DATA]):
                    break
                pos += 8 + n + m  # a connection record before the message
            have = buf[8 + n:8 + n + m]
            data = have if len(have) == m else os.pread(fd, m, pos + 8 + n)
            conn = _U32.unpack(_header_value(buf, 4, n, b"conn=", 4))[0]
            topic, msgtype = info[conn]
            yield RawMessage(topic, msgtype, entry.time, data, conn)


def _reason(err: BaseException) -> str:
    text = " ".join(str(a) for a in err.args) or type(err).__name__
    return text.rstrip(".")


# --- sequential chunk scan ---------------------------------------------------------------------

def _fields(blob: bytes) -> dict[str, bytes]:
    out = {}
    pos = 0
    while pos + 4 <= len(blob):
        (n,) = _U32.unpack_from(blob, pos)
        pos += 4
        name, _, value = blob[pos:pos + n].partition(b"=")
        out[name.decode("ascii", "replace")] = value
        pos += n
    return out


def _header_value(buf: bytes, start: int, size: int, name: bytes, width: int) -> bytes:
    """The ``width`` bytes of field ``name`` (``b"conn="``) in the record header at
    ``buf[start:start + size]``, found without splitting every field."""
    i = buf.find(name, start, start + size)
    while i >= 0 and _U32.unpack_from(buf, i - 4)[0] != len(name) + width:
        i = buf.find(name, i + 1, start + size)  # the bytes of a value, not a field name
    if i < 0:
        return _fields(buf[start:start + size])[name[:-1].decode()]
    return buf[i + len(name):i + len(name) + width]


def _read_record(f: BinaryIO) -> tuple[dict[str, bytes], bytes] | None:
    """One record (header fields, data), or ``None`` at the end or at a cut-off record."""
    head = f.read(4)
    if len(head) < 4:
        return None
    (n,) = _U32.unpack(head)
    header = f.read(n)
    size = f.read(4)
    if len(header) < n or len(size) < 4:
        return None
    (m,) = _U32.unpack(size)
    data = f.read(m)
    if len(data) < m:
        return None
    return _fields(header), data


def _time_ns(raw: bytes) -> int:
    sec, nsec = struct.unpack("<II", raw)
    return sec * 1_000_000_000 + nsec


def _decompress(compression: bytes, data: bytes) -> bytes:
    if compression == b"none":
        return data
    if compression == b"bz2":
        return bz2.decompress(data)
    if compression == b"lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise ValueError(f"unknown chunk compression {compression!r}")


def _inner_records(blob: bytes) -> Iterator[tuple[dict[str, bytes], memoryview]]:
    view = memoryview(blob)
    pos = 0
    while pos + 4 <= len(blob):
        (n,) = _U32.unpack_from(blob, pos)
        header = _fields(blob[pos + 4:pos + 4 + n])
        pos += 4 + n
        (m,) = _U32.unpack_from(blob, pos)
        yield header, view[pos + 4:pos + 4 + m]
        pos += 4 + m


class _ChunkScan:
    """Reads a bag front to back, chunk by chunk, up to the last complete chunk."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.conns: dict[int, tuple[str, str, str, str, bool]] = {}
        self.counts: Counter = Counter()
        self.times: dict[int, list[int]] = {}
        self.chunk_offsets: list[int] = []
        self.start_ns: int | None = None
        self.end_ns: int | None = None

    def run(self, reason: str) -> Salvage:
        total = self.path.stat().st_size
        good = 0
        messages = 0
        with self.path.open("rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                raise InputError("not a ROS 1 bag v2.0 (bad magic line)", path=self.path)
            rec = _read_record(f)
            if rec is None:
                raise InputError("ROS 1 bag header is cut off: nothing to salvage",
                                 path=self.path)
            good = f.tell()
            while True:
                offset = f.tell()
                rec = _read_record(f)
                if rec is None:
                    break
                header, data = rec
                op = header.get("op", b"\0")[0]
                if op == OP_CONNECTION:
                    self._connection(header, data)
                elif op == OP_CHUNK:
                    try:
                        blob = _decompress(header.get("compression", b"none"), data)
                        records = list(_inner_records(blob))
                    except (ValueError, OSError, EOFError, struct.error, RuntimeError):
                        break  # a damaged chunk ends the salvage
                    self.chunk_offsets.append(offset)
                    for inner, payload in records:
                        iop = inner.get("op", b"\0")[0]
                        if iop == OP_CONNECTION:
                            self._connection(inner, payload)
                        elif iop == OP_MSG_DATA:
                            conn = _U32.unpack(inner["conn"])[0]
                            t = _time_ns(inner["time"])
                            self.counts[conn] += 1
                            span = self.times.setdefault(conn, [t, t])
                            span[0], span[1] = min(span[0], t), max(span[1], t)
                            messages += 1
                good = f.tell()
        if not self.chunk_offsets:
            raise InputError("no complete chunk in the bag: nothing to salvage", path=self.path)
        starts = [s for s, _ in self.times.values()]
        ends = [e for _, e in self.times.values()]
        self.start_ns = min(starts) if starts else None
        self.end_ns = max(ends) if ends else None
        return Salvage(reason, total, good, len(self.chunk_offsets), messages)

    def _connection(self, header: dict[str, bytes], data: bytes | memoryview) -> None:
        conn = _U32.unpack(header["conn"])[0]
        if conn in self.conns:
            return
        fields = _fields(bytes(data))
        topic = header.get("topic", fields.get("topic", b"")).decode()
        self.conns[conn] = (topic, normalize_msgtype(fields.get("type", b"").decode()),
                            fields.get("message_definition", b"").decode(),
                            fields.get("md5sum", b"").decode(),
                            fields.get("latching", b"0") == b"1")

    def connections(self) -> list[Connection]:
        out = []
        for conn, (topic, msgtype, msgdef, md5sum, latched) in sorted(self.conns.items()):
            decoder, why = _decoder_for(msgtype, msgdef, md5sum)
            span = self.times.get(conn, [None, None])
            out.append(Connection(conn, topic, msgtype, self.counts[conn], decoder, why,
                                  latched, span[0], span[1]))
        return out

    def messages(self, topics: Collection[str] | None) -> Iterator[RawMessage]:
        wanted = {c for c, v in self.conns.items() if topics is None or v[0] in topics}
        if not wanted:
            return
        with self.path.open("rb") as f:
            for offset in self.chunk_offsets:
                f.seek(offset)
                header, data = _read_record(f)
                blob = _decompress(header.get("compression", b"none"), data)
                for inner, payload in _inner_records(blob):
                    if inner.get("op", b"\0")[0] != OP_MSG_DATA:
                        continue
                    conn = _U32.unpack(inner["conn"])[0]
                    if conn in wanted:
                        topic, msgtype = self.conns[conn][:2]
                        yield RawMessage(topic, msgtype, _time_ns(inner["time"]), payload, conn)
