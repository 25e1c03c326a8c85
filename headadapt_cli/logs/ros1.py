"""ROS 1 bags (v2.0; uncompressed, bz2 or lz4 chunks).

An indexed bag is read with ``rosbags.rosbag1.Reader``; decoders are built per connection from
the definitions in the bag, so one connection without a usable definition costs only its own
messages. A bag without index (``.bag.active`` of an interrupted recording) or cut short is
refused unless ``salvage``: then a sequential chunk scan recovers every complete chunk.
"""

from __future__ import annotations

import heapq
import os
import struct
from collections import Counter
from collections.abc import Collection, Iterator
from pathlib import Path

from headadapt_cli.errors import InputError
from headadapt_cli.logs.base import Connection, LogReader, RawMessage, ReadStats, Salvage
from headadapt_cli.logs.capped import ChunkDataError, ChunkStream
from headadapt_cli.logs.types import ROS1, make_decoder, normalize_msgtype

MAGIC = b"#ROSBAG V2.0\n"
OP_MSG_DATA, OP_BAG_HEADER, OP_INDEX_DATA, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7
_U32 = struct.Struct("<I")


def _decoder_for(msgtype: str, msgdef: str, md5sum: str) -> tuple:
    return make_decoder(msgtype, ROS1, msgdef, "msg", "" if md5sum == "*" else md5sum)


class Ros1BagReader(LogReader):
    kinds = ("ros1-bag",)

    def open(self) -> None:
        from rosbags.interfaces import ConnectionExtRosbag1
        from rosbags.rosbag1 import Reader, ReaderError

        self.profile = "ros1"
        self._reader = None
        self._scan: _ChunkScan | None = None
        path = _GuardedPath(self.path)
        reader = Reader(path)
        try:
            reader.open()
        except (ReaderError, struct.error, OSError, AssertionError, KeyError) as err:
            reason = path.overrun or _reason(err)
            if not self.salvage:
                raise InputError(f"cannot read ROS 1 bag ({reason}); it may be truncated or an "
                                 "interrupted recording: --salvage reads its complete chunks",
                                 path=self.path) from err
            self._scan = _ChunkScan(self.path, self.max_message_bytes)
            self.stats.salvage = self._scan.run(reason)
            self.connections = self._scan.connections()
            self.start_ns, self.end_ns = self._scan.start_ns, self._scan.end_ns
            return
        self._reader = reader
        assert reader.bio is not None  # set by open()
        self._fd = reader.bio.fileno()
        self._chunk_heads: dict[int, tuple[str, int, int, int]] = {}
        self._rconns = {}
        for rc in reader.connections:
            decoder, why = _decoder_for(rc.msgtype, rc.msgdef.data, rc.digest)
            index = reader.indexes.get(rc.id)
            assert isinstance(rc.ext, ConnectionExtRosbag1)  # a ROS 1 bag's connection
            self.connections.append(Connection(
                rc.id, rc.topic, rc.msgtype, rc.msgcount, decoder, why, bool(rc.ext.latching),
                index[0].time if index else None, index[-1].time if index else None, ROS1))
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
            yield from self._scan.messages(topics, self.stats)
            return
        conns = [c for c in self.connections if topics is None or c.topic in topics]
        if not conns:
            return
        reader = self._reader
        assert reader is not None  # open, and not salvaged (checked above)
        info = {c.conn: (c.topic, c.msgtype) for c in conns}
        targets: dict[int, list[tuple[int, int, int]]] = {}  # chunk -> (offset, time, conn)
        for c in conns:
            for entry in reader.indexes.get(c.conn, ()):
                targets.setdefault(entry.chunk_pos, []).append((entry.offset, entry.time, c.conn))
        for items in targets.values():
            items.sort()
        if not ordered:
            for pos in sorted(targets):
                yield from self._chunk_messages(pos, targets[pos], info)
            return
        starts = {ci.pos: ci.start_time for ci in reader.chunk_infos}
        order = sorted(targets, key=lambda pos: (starts.get(pos, 0), pos))
        yield from _merge_chunks([(starts.get(pos, 0), pos) for pos in order],
                                 lambda pos: self._ordered_chunk(pos, targets[pos], info))

    def first_messages(self) -> Iterator[RawMessage]:
        if self._scan is not None:
            yield from super().first_messages()
            return
        reader = self._reader
        assert reader is not None  # open, and not salvaged (checked above)
        info = {c.conn: (c.topic, c.msgtype) for c in self.connections}
        firsts: dict[str, tuple] = {}
        for c in self.connections:
            index = reader.indexes.get(c.conn)
            if index and (c.topic not in firsts or index[0].time < firsts[c.topic][0].time):
                firsts[c.topic] = (index[0], c.conn)
        targets: dict[int, list[tuple[int, int, int]]] = {}
        for entry, conn in firsts.values():
            targets.setdefault(entry.chunk_pos, []).append((entry.offset, entry.time, conn))
        for pos in sorted(targets):
            yield from self._chunk_messages(pos, sorted(targets[pos]), info)

    def _ordered_chunk(self, pos: int, items: list[tuple[int, int, int]],
                       info: dict) -> Iterator[RawMessage]:
        times = [t for _, t, _ in items]
        if all(a <= b for a, b in zip(times, times[1:])):
            return self._chunk_messages(pos, items, info)
        # records out of time order inside the chunk: its wanted messages are sorted in memory
        return iter(sorted(self._chunk_messages(pos, items, info),
                           key=lambda r: r.log_time_ns))

    def _chunk_head(self, pos: int) -> tuple[str, int, int, int]:
        """(compression, declared uncompressed size, data position, stored size) of the chunk
        record at ``pos``."""
        head = self._chunk_heads.get(pos)
        if head is None:
            head = self._chunk_heads[pos] = _chunk_head(self._fd, pos, self.path)
        return head

    def _chunk_messages(self, pos: int, items: list[tuple[int, int, int]],
                        info: dict) -> Iterator[RawMessage]:
        """The messages at the index's ``items`` (offset, time, conn) of the chunk at ``pos``,
        stepping over everything else; none larger than the limit is read."""
        compression, size, datapos, datasize = self._chunk_head(pos)
        if compression == "none":
            yield from self._plain_chunk_messages(pos, datapos, datasize, items, info)
            return
        stream = ChunkStream(self._fd, datapos, datasize, compression,
                             datasize if compression == "none" else size)
        limit = self.max_message_bytes
        try:
            for offset, t_ns, conn in items:
                if offset < stream.pos:
                    raise ChunkDataError(f"index offset {offset} points inside another record")
                stream.skip(offset - stream.pos)
                while True:  # a connection record may come before the message
                    op, header, m = _stream_record_head(stream, limit)
                    if op != OP_CONNECTION:
                        break
                    stream.skip(m)
                if op != OP_MSG_DATA:
                    raise ChunkDataError(f"no message record at index offset {offset}")
                topic, msgtype = info[conn]
                if m > limit:
                    self.stats.too_big(topic, m)
                    stream.skip(m)
                    continue
                yield RawMessage(topic, msgtype, t_ns, stream.read(m), conn)
        except (ChunkDataError, struct.error, KeyError) as err:
            raise InputError(f"chunk at byte {pos} is damaged ({_reason(err)})",
                             path=self.path) from err


    def _plain_chunk_messages(self, pos: int, datapos: int, datasize: int,
                              items: list[tuple[int, int, int]],
                              info: dict) -> Iterator[RawMessage]:
        """:meth:`_chunk_messages` of an uncompressed chunk: each record read where the index
        points, its head and a small message in one read (the records that read reaches are
        taken from it too), with the same checks."""
        fd, limit, end = self._fd, self.max_message_bytes, datasize
        done = 0  # end of the last record read, in the chunk's data
        win, win_at = b"", 0  # the last read: the chunk's data from win_at
        try:
            for offset, t_ns, conn in items:
                if offset < done:
                    raise ChunkDataError(f"index offset {offset} points inside another record")
                while True:  # a connection record may come before the message
                    rel = offset - win_at
                    if rel < 0 or rel + 8 > len(win):
                        win = os.pread(fd, max(0, min(_PLAIN_READ, end - offset)),
                                       datapos + offset)
                        win_at, rel = offset, 0
                    if len(win) - rel < 4:
                        raise ChunkDataError(f"no record at index offset {offset}")
                    (n,) = _U32.unpack_from(win, rel)
                    if n > min(limit, end - offset - 4):
                        raise ChunkDataError(f"record header length {n} at {offset}")
                    if len(win) - rel < 8 + n:
                        win = os.pread(fd, 8 + n, datapos + offset)
                        win_at, rel = offset, 0
                        if len(win) < 8 + n:
                            raise ChunkDataError("file ends inside the chunk")
                    (m,) = _U32.unpack_from(win, rel + 4 + n)
                    start = offset + 8 + n
                    if m > end - start:
                        raise ChunkDataError(f"record data length {m} at {start - 4} runs past "
                                             "the chunk")
                    op = _header_value(win, rel + 4, n, b"op=", 1)
                    op_code = op[0] if op else 0
                    if op_code != OP_CONNECTION:
                        break
                    offset = start + m
                done = start + m
                if op_code != OP_MSG_DATA:
                    raise ChunkDataError(f"no message record at index offset {offset}")
                topic, msgtype = info[conn]
                if m > limit:
                    self.stats.too_big(topic, m)
                    continue
                if len(win) - rel >= 8 + n + m:
                    data = win[rel + 8 + n:rel + 8 + n + m]
                else:
                    data = os.pread(fd, m, datapos + start)
                    if len(data) < m:
                        raise ChunkDataError("file ends inside the chunk")
                yield RawMessage(topic, msgtype, t_ns, data, conn)
        except (ChunkDataError, struct.error, KeyError) as err:
            raise InputError(f"chunk at byte {pos} is damaged ({_reason(err)})",
                             path=self.path) from err


#: bytes read at a record of an uncompressed chunk: its head and most messages but images
_PLAIN_READ = 4096


def _merge_chunks(chunks: list[tuple[int, int]], open_chunk) -> Iterator[RawMessage]:
    """Messages of several chunks in log-time order. ``chunks``: (start time, position) sorted
    by start time; a chunk is opened only once the merge reaches its start, so chunks that do
    not overlap in time are read one after another."""
    heap: list = []
    seq = 0
    i = 0

    def push(it) -> None:
        nonlocal seq
        raw = next(it, None)
        if raw is not None:
            heapq.heappush(heap, (raw.log_time_ns, seq, raw, it))
            seq += 1

    while i < len(chunks) or heap:
        while i < len(chunks) and (not heap or chunks[i][0] <= heap[0][0]):
            push(iter(open_chunk(chunks[i][1])))
            i += 1
        if not heap:  # every chunk opened, none has a message left
            return
        _, _, raw, it = heapq.heappop(heap)
        yield raw
        push(it)


def _stream_record_head(stream: ChunkStream, limit: int) -> tuple[int, bytes, int]:
    """(op, header bytes, data length) of the record at the stream's position, its data not
    yet read; a header longer than ``limit`` or than the chunk is damage."""
    (n,) = _U32.unpack(stream.read(4))
    if n > min(limit, stream.remaining()):
        raise ChunkDataError(f"record header length {n} at {stream.pos - 4}")
    header = stream.read(n)
    (m,) = _U32.unpack(stream.read(4))
    if m > stream.remaining():
        raise ChunkDataError(f"record data length {m} at {stream.pos - 4} runs past the chunk")
    op = _header_value(header, 0, n, b"op=", 1)
    return (op[0] if op else 0), header, m


def _chunk_head(fd: int, pos: int, path: Path) -> tuple[str, int, int, int]:
    buf = os.pread(fd, 4096, pos)
    try:
        (n,) = _U32.unpack_from(buf, 0)
        if n + 8 > len(buf):
            raise ValueError(f"chunk header length {n}")
        fields = _fields(buf[4:4 + n])
        (datasize,) = _U32.unpack_from(buf, 4 + n)
        compression = fields["compression"].decode("ascii")
        (size,) = _U32.unpack(fields["size"])
    except (struct.error, KeyError, ValueError) as err:
        raise InputError(f"chunk record at byte {pos} is damaged ({_reason(err)})",
                         path=path) from err
    return compression, size, pos + 8 + n, datasize


class _BoundedFile:
    """A file whose reads never ask for more than is left in it: a length read from a damaged
    or hostile file (a record header of 2**31 bytes) costs nothing, and is noted in
    ``overrun``."""

    def __init__(self, f, size: int, owner: _GuardedPath) -> None:
        self._f = f
        self._size = size
        self._owner = owner

    def read(self, n: int = -1) -> bytes:
        if n is not None and n >= 0:
            here = self._f.tell()
            left = self._size - here
            if n > left:
                if self._owner.overrun is None:
                    self._owner.overrun = (f"a length of {n} bytes at byte {here - 4} reaches past "
                                           f"the end of the file ({self._size} bytes)")
                n = max(left, 0)
        return self._f.read(n)

    def __getattr__(self, name: str):
        return getattr(self._f, name)


class _GuardedPath(type(Path())):  # type: ignore[misc]
    """The bag's path as rosbags' reader sees it: ``open`` gives a :class:`_BoundedFile`."""

    overrun: str | None = None

    def open(self, mode: str = "r", *args, **kwargs):  # noqa: A003
        f = super().open(mode, *args, **kwargs)
        return _BoundedFile(f, os.fstat(f.fileno()).st_size, self) if "r" in mode else f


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


def _time_ns(raw: bytes) -> int:
    sec, nsec = struct.unpack("<II", raw)
    return sec * 1_000_000_000 + nsec


class _ChunkScan:
    """Reads a bag front to back, chunk by chunk, up to the last complete chunk. Every length
    is checked against the file and the message limit before anything is read; chunk data is
    streamed (:class:`ChunkStream`), never held whole."""

    def __init__(self, path: Path, limit: int) -> None:
        self.path = path
        self.limit = limit
        self.conns: dict[int, tuple[str, str, str, str, bool]] = {}
        self.counts: Counter = Counter()
        self.times: dict[int, list[int]] = {}
        self.chunks: list[tuple[int, str, int, int, int]] = []  # offset, compression, sizes
        self.start_ns: int | None = None
        self.end_ns: int | None = None

    def _record_head(self, fd: int, pos: int, end: int) -> tuple[dict[str, bytes], int,
                                                                 int] | None:
        """(header fields, data position, data length) of the record at ``pos``; ``None`` when
        it is cut off or its lengths are impossible."""
        head = os.pread(fd, 4, pos)
        if len(head) < 4:
            return None
        (n,) = _U32.unpack(head)
        if n > min(self.limit, end - pos - 8):
            return None
        buf = os.pread(fd, n + 4, pos + 4)
        if len(buf) < n + 4:
            return None
        (m,) = _U32.unpack_from(buf, n)
        if m > end - pos - 8 - n:
            return None
        return _fields(buf[:n]), pos + 8 + n, m

    def run(self, reason: str) -> Salvage:
        total = self.path.stat().st_size
        messages = 0
        with self.path.open("rb") as f:
            fd = f.fileno()
            if f.read(len(MAGIC)) != MAGIC:
                raise InputError("not a ROS 1 bag v2.0 (bad magic line)", path=self.path)
            pos = len(MAGIC)
            rec = self._record_head(fd, pos, total)
            if rec is None:
                raise InputError("ROS 1 bag header is cut off: nothing to salvage",
                                 path=self.path)
            pos = good = rec[1] + rec[2]
            while True:
                rec = self._record_head(fd, pos, total)
                if rec is None:
                    break
                header, datapos, m = rec
                op = header.get("op", b"\0")[0]
                if op == OP_CONNECTION:
                    if m > self.limit:
                        break
                    self._connection(header, os.pread(fd, m, datapos))
                elif op == OP_CHUNK:
                    try:
                        compression = header["compression"].decode("ascii")
                        (size,) = _U32.unpack(header["size"])
                        chunk = (pos, compression, size, datapos, m)
                        n = self._scan_chunk(fd, chunk)
                    except (ChunkDataError, KeyError, struct.error, UnicodeDecodeError):
                        break  # a damaged chunk ends the salvage
                    self.chunks.append(chunk)
                    messages += n
                pos = good = datapos + m
        if not self.chunks:
            raise InputError("no complete chunk in the bag: nothing to salvage", path=self.path)
        starts = [s for s, _ in self.times.values()]
        ends = [e for _, e in self.times.values()]
        self.start_ns = min(starts) if starts else None
        self.end_ns = max(ends) if ends else None
        return Salvage(reason, total, good, len(self.chunks), messages)

    def _records(self, fd: int, chunk: tuple[int, str, int, int, int]):
        """(op, header fields, data length, stream) of each record of a chunk; the caller
        reads or skips the data before asking for the next."""
        _, compression, size, datapos, datasize = chunk
        stream = ChunkStream(fd, datapos, datasize, compression,
                             datasize if compression == "none" else size)
        while stream.remaining() > 0:
            _, header, m = _stream_record_head(stream, self.limit)
            fields = _fields(header)
            yield fields.get("op", b"\0")[0], fields, m, stream

    def _scan_chunk(self, fd: int, chunk) -> int:
        """Learn connections, counts and times from one chunk (whole: damage raises before
        anything is counted)."""
        conns: list = []
        msgs: list[tuple[int, int]] = []
        for op, fields, m, stream in self._records(fd, chunk):
            if op == OP_CONNECTION and m <= self.limit:
                conns.append((fields, stream.read(m)))
                continue
            if op == OP_MSG_DATA:
                msgs.append((_U32.unpack(fields["conn"])[0], _time_ns(fields["time"])))
            stream.skip(m)
        for fields, data in conns:
            self._connection(fields, data)
        for conn, t in msgs:
            self.counts[conn] += 1
            span = self.times.setdefault(conn, [t, t])
            span[0], span[1] = min(span[0], t), max(span[1], t)
        return len(msgs)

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
                                  latched, span[0], span[1], ROS1))
        return out

    def messages(self, topics: Collection[str] | None, stats: ReadStats) -> Iterator[RawMessage]:
        wanted = {c for c, v in self.conns.items() if topics is None or v[0] in topics}
        if not wanted:
            return
        with self.path.open("rb") as f:
            fd = f.fileno()
            for chunk in self.chunks:
                for op, fields, m, stream in self._records(fd, chunk):
                    conn = _U32.unpack(fields["conn"])[0] if op == OP_MSG_DATA else -1
                    if conn not in wanted:
                        stream.skip(m)
                        continue
                    topic, msgtype = self.conns[conn][:2]
                    if m > self.limit:
                        stats.too_big(topic, m)
                        stream.skip(m)
                        continue
                    yield RawMessage(topic, msgtype, _time_ns(fields["time"]), stream.read(m),
                                     conn)
