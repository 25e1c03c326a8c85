"""Open any recorded log as one message stream.

``open_log(path)`` detects the container (ROS 1 bag, rosbag2 directory with sqlite3 or mcap
storage, standalone MCAP: ``mcap-ros1``/``mcap-ros2`` by their profile, ``mcap`` for any other
profile) and returns its reader, a context manager::

    with open_log("demo.bag") as log:
        for topic, msgtype, log_time_ns, msg in log.messages(["/robot/joint_states"]):
            ...

The Baxter SDK joint CSV is recognised too (``detect_kind`` says ``baxter-csv``) but is no
message stream: read it with :func:`headadapt_cli.logs.baxter_csv.read_joint_csv`.
"""

from __future__ import annotations

from pathlib import Path

from headadapt_cli.errors import InputError
from headadapt_cli.logs.base import (
    DEFAULT_MAX_MESSAGE_MB,
    LogMessage,
    LogReader,
    RawMessage,
    ReadStats,
    TopicInfo,
)
from headadapt_cli.logs.mcap_file import McapLogReader, read_profile
from headadapt_cli.logs.ros1 import Ros1BagReader
from headadapt_cli.logs.rosbag2 import Rosbag2Reader

#: container kind -> reader class
READERS: dict[str, type[LogReader]] = {
    kind: cls for cls in (Ros1BagReader, Rosbag2Reader, McapLogReader) for kind in cls.kinds
}
CSV_KIND = "baxter-csv"
ROS1_MAGIC = b"#ROSBAG V"
MCAP_MAGIC = b"\x89MCAP"
SQLITE_MAGIC = b"SQLite format 3\x00"

__all__ = ["DEFAULT_MAX_MESSAGE_MB", "READERS", "LogMessage", "LogReader", "RawMessage",
           "ReadStats", "TopicInfo", "detect_kind", "open_log"]


def detect_kind(path: str | Path) -> tuple[Path, str]:
    """The log's path (a rosbag2 directory for its ``metadata.yaml``) and container kind."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such file or directory", path=path)
    if path.name == "metadata.yaml":
        path = path.parent
    if path.is_dir():
        return path, _rosbag2_kind(path)
    size = path.stat().st_size
    if size == 0:
        raise InputError("empty file (0 bytes): not a log", path=path)
    with path.open("rb") as f:
        head = f.read(64)
    if head.startswith(ROS1_MAGIC):
        if not head.startswith(b"#ROSBAG V2.0\n"):
            raise InputError(f"ROS bag version {head[9:12].decode(errors='replace')!r} is not "
                             "supported (only 2.0)", path=path)
        return path, "ros1-bag"
    if head.startswith(MCAP_MAGIC):
        profile = read_profile(path)
        return path, {"ros1": "mcap-ros1", "ros2": "mcap-ros2"}.get(profile, "mcap")
    if head.startswith(SQLITE_MAGIC):
        return path, "rosbag2-sqlite3"
    if head.lstrip().lower().startswith(b"time,"):
        return path, CSV_KIND
    raise InputError("not a recognised log: expected a ROS 1 bag, a rosbag2 directory, an MCAP "
                     "file or a Baxter joint CSV", path=path)


def _rosbag2_kind(path: Path) -> str:
    meta = path / "metadata.yaml"
    if not meta.is_file():
        has_storage = any(p.suffix in (".db3", ".mcap") for p in path.iterdir())
        raise InputError("directory is not a rosbag2 recording (no metadata.yaml"
                         + (", though it holds .db3/.mcap files)" if has_storage else ")"),
                         path=path)
    from ruamel.yaml import YAML, YAMLError

    try:
        info = YAML(typ="safe").load(meta.read_text())["rosbag2_bagfile_information"]
        storage = info["storage_identifier"]
    except (YAMLError, KeyError, TypeError) as err:
        raise InputError(f"metadata.yaml is not rosbag2 metadata ({err})", path=path) from err
    kind = f"rosbag2-{storage}"
    if kind not in READERS:
        raise InputError(f"rosbag2 storage {storage!r} is not supported (sqlite3, mcap)",
                         path=path)
    return kind


def open_log(path: str | Path, *, salvage: bool = False,
             max_message_mb: float = DEFAULT_MAX_MESSAGE_MB) -> LogReader:
    """The reader of the log at ``path`` (not yet opened: use it in a ``with`` block).
    ``max_message_mb``: messages (and ROS 1 record headers) declaring more are not read."""
    path, kind = detect_kind(path)
    if kind == CSV_KIND:
        raise InputError("a Baxter joint CSV holds no message stream (read it as a joint CSV)",
                         path=path)
    return READERS[kind](path, kind, salvage=salvage, max_message_mb=max_message_mb)
