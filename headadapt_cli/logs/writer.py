"""Write the same message content into any container ingest reads.

One API over ROS 1 ``.bag`` (optionally bz2/lz4 chunks), rosbag2 directories (sqlite3 or mcap
storage) and standalone MCAP (``ros2`` CDR profile or ``ros1`` profile)::

    with open_writer("demo.bag", "ros1-bag", compression="lz4") as w:
        w.add_topic("/robot/joint_states", "sensor_msgs/msg/JointState")
        w.write("/robot/joint_states", t_ns, {"header": {"stamp": t_ns}, "name": [...],
                                               "position": [...]})

Messages are built once, as rosbags objects of any store or as nested dicts
(:mod:`headadapt_cli.logs.convert`), and converted to the container's layout (ROS 1 or ROS 2)
on write; ``bytes`` are written as they are. ``baxter_core_msgs`` types are known; other types
can be added with their ``.msg`` text. Writers are context managers: an exception inside the
block removes the partial output.
"""

from __future__ import annotations

import shutil
from abc import ABC, abstractmethod
from pathlib import Path
from types import TracebackType
from typing import Any, ClassVar

from rosbags.typesys import Stores, get_types_from_msg
from rosbags.typesys import get_typestore as _rosbags_typestore
from rosbags.typesys.store import Typestore

from headadapt_cli.errors import UsageError
from headadapt_cli.logs.convert import to_store
from headadapt_cli.logs.types import CDR, ROS1, normalize_msgtype, ros1_msgtype, shipped_types
from headadapt_cli.logs.types import shipped_typestore as _shipped


class LogWriter(ABC):
    """Base of the container writers: topics, message conversion and serialisation."""

    container: ClassVar[str]
    serialization: ClassVar[str]
    compressions: ClassVar[tuple[str | None, ...]] = (None,)

    def __init__(self, path: str | Path, *, compression: str | None = None,
                 chunk_bytes: int | None = None) -> None:
        self.path = Path(path)
        self.chunk_bytes = chunk_bytes
        if self.path.exists():
            raise UsageError("output exists already", path=self.path)
        if compression not in self.compressions:
            raise UsageError(f"{self.container} compression must be one of "
                             f"{', '.join(str(c) for c in self.compressions)}, "
                             f"not {compression!r}")
        self.compression = compression
        self.store: Typestore = _shipped(self.serialization)
        self._own_store = False
        self._topics: dict[str, tuple[str, Any]] = {}

    # -- public API --------------------------------------------------------------------------

    def add_topic(self, topic: str, msgtype: str, *, definition: str | None = None,
                  latched: bool = False) -> None:
        """Declare ``topic`` of ``msgtype`` (``pkg/msg/Type`` or ``pkg/Type``).

        ``definition``: ``.msg`` text for a type the shipped stores lack; ``""`` writes the
        connection without any definition (as older recorders do; messages are still encoded
        when the type is known). ``latched``: a latched (ROS 1) topic such as ``/tf_static``.
        """
        msgtype = normalize_msgtype(msgtype)
        if topic in self._topics:
            raise ValueError(f"topic {topic} added twice")
        if definition and msgtype not in self.store.fielddefs:
            self._register(msgtype, definition)
        known = msgtype in self.store.fielddefs
        if not known and definition != "":
            raise ValueError(f"unknown message type {msgtype}: give its definition")
        text, digest = self._definition(msgtype) if known else ("", "")
        if definition == "":
            text = ""
        self._topics[topic] = (msgtype, self._add(topic, msgtype, text, digest, latched))

    def write(self, topic: str, t_ns: int, message: Any) -> None:
        """Write ``message`` (dict, rosbags object or raw ``bytes``) on ``topic`` at log time
        ``t_ns`` [ns]."""
        try:
            msgtype, handle = self._topics[topic]
        except KeyError:
            raise ValueError(f"topic {topic} was not added") from None
        data: bytes | memoryview
        if isinstance(message, (bytes, memoryview)):
            data = message
        elif isinstance(message, bytearray):
            data = bytes(message)
        else:
            msg = to_store(self.store, msgtype, message)
            data = (self.store.serialize_ros1(msg, msgtype) if self.serialization == ROS1
                    else self.store.serialize_cdr(msg, msgtype))
        self._write(handle, int(t_ns), data)

    def __enter__(self) -> LogWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self._close()
            return
        try:
            self._abort()
        finally:
            if self.path.is_dir():
                shutil.rmtree(self.path, ignore_errors=True)
            elif self.path.exists():
                self.path.unlink()

    # -- per container -----------------------------------------------------------------------

    def _register(self, msgtype: str, definition: str) -> None:
        if not self._own_store:
            store = _rosbags_typestore(Stores.ROS1_NOETIC if self.serialization == ROS1
                                       else Stores.ROS2_HUMBLE)
            store.register(shipped_types())
            self.store, self._own_store = store, True
        self.store.register(get_types_from_msg(definition, msgtype))

    def _definition(self, msgtype: str) -> tuple[str, str]:
        """Definition text and hash as this container stores them."""
        if self.serialization == ROS1:
            return self.store.generate_msgdef(msgtype)
        text = self.store.generate_msgdef(msgtype, ros_version=2)[0]
        return text, self.store.hash_rihs01(msgtype)

    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _add(self, topic: str, msgtype: str, definition: str, digest: str,
             latched: bool) -> Any: ...

    @abstractmethod
    def _write(self, handle: Any, t_ns: int, data: bytes | memoryview) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...

    def _abort(self) -> None:
        self._close()


class Ros1BagWriter(LogWriter):
    """ROS 1 bag v2.0 (rosbags), chunks uncompressed, bz2 or lz4."""

    container = "ros1-bag"
    serialization = ROS1
    compressions = (None, "bz2", "lz4")

    def _open(self) -> None:
        from rosbags.rosbag1 import Writer

        self._w = Writer(self.path)
        if self.chunk_bytes:
            self._w.chunk_threshold = self.chunk_bytes
        if self.compression:
            self._w.set_compression(Writer.CompressionFormat[self.compression.upper()])
        self._w.open()

    def _add(self, topic: str, msgtype: str, definition: str, digest: str,
             latched: bool) -> Any:
        return self._w.add_connection(topic, msgtype, msgdef=definition, md5sum=digest or "*",
                                      latching=1 if latched else None)

    def _write(self, handle: Any, t_ns: int, data: bytes | memoryview) -> None:
        self._w.write(handle, t_ns, data)

    def _close(self) -> None:
        self._w.close()


class Rosbag2Writer(LogWriter):
    """rosbag2 directory (rosbags, format version 9) with sqlite3 or mcap storage."""

    serialization = CDR
    storage: ClassVar[str]

    def _open(self) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.SQLITE3 if self.storage == "sqlite3" else StoragePlugin.MCAP
        self._w = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=plugin)
        self._w.open()

    def _add(self, topic: str, msgtype: str, definition: str, digest: str,
             latched: bool) -> Any:
        qos = (_latched_qos(),) if latched else ()
        return self._w.add_connection(topic, msgtype, msgdef=definition, rihs01=digest,
                                      offered_qos_profiles=qos)

    def _write(self, handle: Any, t_ns: int, data: bytes | memoryview) -> None:
        self._w.write(handle, t_ns, data)

    def _close(self) -> None:
        self._w.close()


def _latched_qos() -> Any:
    """QoS of a latched topic as ``ros2 bag record`` stores it (transient local, depth 1)."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


class Rosbag2Sqlite3Writer(Rosbag2Writer):
    container = "rosbag2-sqlite3"
    storage = "sqlite3"


class Rosbag2McapWriter(Rosbag2Writer):
    container = "rosbag2-mcap"
    storage = "mcap"


class McapWriter(LogWriter):
    """Standalone MCAP (mcap library), chunks zstd, lz4 or uncompressed."""

    profile: ClassVar[str]
    compressions = ("zstd", "lz4", None)

    def __init__(self, path: str | Path, *, compression: str | None = "zstd",
                 chunk_bytes: int | None = None) -> None:
        super().__init__(path, compression=compression, chunk_bytes=chunk_bytes)

    def _open(self) -> None:
        from mcap.writer import CompressionType, Writer

        kind = CompressionType[(self.compression or "none").upper()]
        self._file = self.path.open("xb")
        self._w = Writer(self._file, compression=kind,
                         chunk_size=self.chunk_bytes or 1024 * 1024)
        self._w.start(profile=self.profile, library="headadapt")

    def _add(self, topic: str, msgtype: str, definition: str, digest: str,
             latched: bool) -> Any:
        if self.profile == "ros1":
            name, encoding, msg_encoding = ros1_msgtype(msgtype), "ros1msg", "ros1"
            metadata = {"md5sum": digest} if digest else {}
            if latched:
                metadata["latching"] = "1"
        else:
            name, encoding, msg_encoding = msgtype, "ros2msg", "cdr"
            metadata = {}
        schema = self._w.register_schema(name, encoding if definition else "",
                                         definition.encode())
        return self._w.register_channel(topic, msg_encoding, schema, metadata)

    def _write(self, handle: Any, t_ns: int, data: bytes | memoryview) -> None:
        self._w.add_message(handle, log_time=t_ns, data=bytes(data), publish_time=t_ns)

    def _close(self) -> None:
        try:
            self._w.finish()
        finally:
            self._file.close()

    def _abort(self) -> None:
        self._file.close()


class McapRos2Writer(McapWriter):
    container = "mcap-ros2"
    serialization = CDR
    profile = "ros2"


class McapRos1Writer(McapWriter):
    container = "mcap-ros1"
    serialization = ROS1
    profile = "ros1"


#: container name -> writer class
WRITERS: dict[str, type[LogWriter]] = {
    cls.container: cls for cls in (Ros1BagWriter, Rosbag2Sqlite3Writer, Rosbag2McapWriter,
                                   McapRos2Writer, McapRos1Writer)
}


def open_writer(path: str | Path, container: str, **options: Any) -> LogWriter:
    """A writer for ``container`` (a key of :data:`WRITERS`); use it in a ``with`` block.

    ``compression``: ``ros1-bag`` None/``bz2``/``lz4``; MCAP ``zstd`` (default)/``lz4``/None.
    ``chunk_bytes``: chunk size of bags and MCAP files (default 1 MiB; rosbag2 keeps its own).
    """
    try:
        cls = WRITERS[container]
    except KeyError:
        raise UsageError(f"unknown container {container!r}; one of {', '.join(WRITERS)}") from None
    return cls(path, **options)
