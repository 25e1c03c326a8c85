"""rosbag2 directories (``metadata.yaml`` + sqlite3 ``.db3`` or ``.mcap`` files), via rosbags.

Definitions come from the bag (format 8+) or, for older bags that carry none, from the shipped
stores. With ``salvage`` a damaged mcap-storage bag is read file by file with the sequential
MCAP scan; a damaged sqlite3 file cannot be salvaged.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Collection, Iterator

from headadapt_cli.errors import InputError
from headadapt_cli.logs.base import Connection, LogReader, RawMessage, Salvage
from headadapt_cli.logs.types import CDR, make_decoder


class Rosbag2Reader(LogReader):
    kinds = ("rosbag2-sqlite3", "rosbag2-mcap")

    def open(self) -> None:
        from rosbags.interfaces import ConnectionExtRosbag2, MessageDefinitionFormat
        from rosbags.rosbag2 import Reader, ReaderError

        self.profile = "ros2"
        self._reader = None
        self._parts: list[LogReader] = []
        try:
            reader = Reader(self.path)
            reader.open()
        except (ReaderError, sqlite3.Error, OSError, ValueError, KeyError, AssertionError) as err:
            reason = " ".join(str(a) for a in err.args).rstrip(".") or type(err).__name__
            if self.salvage and self.kind == "rosbag2-mcap":
                self._open_parts(reason)
                return
            hint = ("; --salvage reads its complete chunks" if self.kind == "rosbag2-mcap"
                    else "; a damaged sqlite3 file cannot be salvaged")
            raise InputError(f"cannot read rosbag2 recording ({reason}){hint}",
                             path=self.path) from err
        self._reader = reader
        self._rconns = {}
        fmts = {MessageDefinitionFormat.MSG: "msg", MessageDefinitionFormat.IDL: "idl"}
        for rc in reader.connections:
            fmt = fmts.get(rc.msgdef.format, "msg")
            decoder, why = make_decoder(rc.msgtype, CDR, rc.msgdef.data, fmt, rc.digest)
            assert isinstance(rc.ext, ConnectionExtRosbag2)  # a rosbag2 connection
            latched = any(q.durability.name == "TRANSIENT_LOCAL"
                          for q in rc.ext.offered_qos_profiles)
            self.connections.append(Connection(rc.id, rc.topic, rc.msgtype, rc.msgcount,
                                               decoder, why, latched, encoding=CDR))
            self._rconns[rc.id] = rc
        if reader.message_count:
            self.start_ns, self.end_ns = reader.start_time, reader.end_time - 1

    def _open_parts(self, reason: str) -> None:
        """Salvage: read each ``.mcap`` file of the directory with the sequential scan."""
        from headadapt_cli.logs.mcap_file import McapLogReader

        files = sorted(self.path.glob("*.mcap"))
        if not files:
            raise InputError(f"cannot read rosbag2 recording ({reason}) and it has no .mcap "
                             "file to salvage", path=self.path)
        for i, f in enumerate(files):
            part = McapLogReader(f, "mcap-ros2", salvage=True)
            part.open()
            self._parts.append(part)
            for c in part.connections:  # connection ids made unique across files
                self.connections.append(Connection(
                    c.conn + 1_000_000 * i, c.topic, c.msgtype, c.count, c.decoder, c.why,
                    c.latched, c.start_ns, c.end_ns))
        parts = [p.stats.salvage for p in self._parts if p.stats.salvage is not None]
        if parts:
            self.stats.salvage = Salvage(
                "; ".join(sorted({s.reason for s in parts})), sum(s.bytes_total for s in parts),
                sum(s.bytes_recovered for s in parts), sum(s.chunks_recovered for s in parts),
                sum(s.messages_recovered for s in parts))
        starts = [p.start_ns for p in self._parts if p.start_ns is not None]
        ends = [p.end_ns for p in self._parts if p.end_ns is not None]
        self.start_ns = min(starts) if starts else None
        self.end_ns = max(ends) if ends else None

    def _sqlite_rows(self, rconns: list) -> Iterator[RawMessage]:
        """Messages of the ``.db3`` files in time order, each row's ``length(data)`` checked
        against the limit before its data is fetched."""
        limit = self.max_message_bytes
        assert self._reader is not None  # open, and not read in parts
        outer = self._reader.storage
        for storage in getattr(outer, "storages", [outer]):
            by_name = {(c.topic, c.msgtype): c for c in storage.connections}
            mine = {by_name[(rc.topic, rc.msgtype)].id: rc for rc in rconns
                    if (rc.topic, rc.msgtype) in by_name}
            if not mine:
                continue
            marks = ",".join("?" * len(mine))
            db = sqlite3.connect(f"file:{storage.path}?immutable=1", uri=True)
            try:
                rows = db.execute(f"SELECT topic_id, timestamp, length(data), CASE WHEN "
                                  f"length(data) <= ? THEN data END FROM messages WHERE "
                                  f"topic_id IN ({marks}) ORDER BY timestamp",
                                  (limit, *mine))
                for tid, t_ns, size, data in rows:
                    rc = mine[tid]
                    if data is None and size is not None and size > limit:
                        self.stats.too_big(rc.topic, size)
                        continue
                    yield RawMessage(rc.topic, rc.msgtype, t_ns, data or b"", rc.id)
            except sqlite3.DatabaseError as err:
                raise InputError(f"rosbag2 sqlite3 storage is damaged ({err}); a damaged "
                                 "sqlite3 file cannot be salvaged", path=self.path) from err
            finally:
                db.close()

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None
        for part in self._parts:
            part.close()
        self._parts = []

    def raw_messages(self, topics: Collection[str] | None = None, *,
                     ordered: bool = True) -> Iterator[RawMessage]:
        if self._parts:
            for i, part in enumerate(self._parts):
                for raw in part.raw_messages(topics, ordered=ordered):
                    yield raw._replace(conn=raw.conn + 1_000_000 * i)
            return
        rconns = [rc for rc in self._rconns.values() if topics is None or rc.topic in topics]
        if not rconns:
            return
        reader = self._reader
        assert reader is not None  # open, and not read in parts (checked above)
        if self.kind == "rosbag2-sqlite3" and reader.compression_mode != "message":
            yield from self._sqlite_rows(rconns)
            return
        try:
            for rc, t_ns, data in reader.messages(connections=rconns):
                if len(data) > self.max_message_bytes:
                    self.stats.too_big(rc.topic, len(data))
                    continue
                yield RawMessage(rc.topic, rc.msgtype, t_ns, data, rc.id)
        except sqlite3.DatabaseError as err:
            raise InputError(f"rosbag2 sqlite3 storage is damaged ({err}); a damaged sqlite3 "
                             "file cannot be salvaged", path=self.path) from err
