"""Message types: the shipped type stores and decoders built from the definitions in a log.

Two stores ship with the package: ROS 1 (noetic) and ROS 2 (humble) standard messages, each with
Rethink's ``baxter_core_msgs`` (and ``tf2_msgs/TFMessage``, absent from rosbags' noetic store)
registered from ``headadapt_cli/data/msgs``. A log's own definitions
win; the shipped ones are the fallback for logs that carry none (rosbag2 sqlite3 files of older
ROS 2 releases), and are refused when the log's hash says the definition differs.

Type names are normalised to the ROS 2 form ``pkg/msg/Type`` everywhere.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass
from importlib import resources

from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg
from rosbags.typesys import get_typestore as _rosbags_typestore
from rosbags.typesys.store import Typestore

log = logging.getLogger(__name__)

#: serialisation formats: ROS 1 wire format, CDR (ROS 2)
ROS1 = "ros1"
CDR = "cdr"

IDL_SEPARATOR = "=" * 80 + "\nIDL: "


def normalize_msgtype(name: str) -> str:
    """``sensor_msgs/JointState`` -> ``sensor_msgs/msg/JointState`` (ROS 2 names pass through)."""
    parts = name.strip().strip("/").split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return "/".join(parts)


def ros1_msgtype(name: str) -> str:
    """``sensor_msgs/msg/JointState`` -> ``sensor_msgs/JointState``."""
    parts = normalize_msgtype(name).split("/")
    return f"{parts[0]}/{parts[-1]}"


@functools.cache
def shipped_types() -> dict:
    """Parse trees of the message definitions in ``headadapt_cli/data/msgs/<package>/``."""
    typs: dict = {}
    root = resources.files("headadapt_cli") / "data" / "msgs"
    for pkg in root.iterdir():
        if not pkg.is_dir():
            continue
        for item in sorted(pkg.iterdir(), key=lambda p: p.name):
            if item.name.endswith(".msg"):
                typs.update(get_types_from_msg(item.read_text(),
                                               f"{pkg.name}/msg/{item.name[:-4]}"))
    return typs


@functools.cache
def shipped_typestore(serialization: str) -> Typestore:
    """Standard messages plus the shipped ones, in the ROS 1 or the ROS 2 (CDR) layout."""
    store = _rosbags_typestore(Stores.ROS1_NOETIC if serialization == ROS1 else Stores.ROS2_HUMBLE)
    store.register(shipped_types())
    return store


def parse_definition(msgtype: str, text: str, fmt: str = "msg") -> dict:
    """Parse trees from a definition carried in a log (``msg``: ROS 1/2 .msg text with
    ``MSG:`` sections, as in bags and ``ros1msg``/``ros2msg`` schemas; ``idl``: ROS 2 IDL)."""
    if fmt == "idl":
        typs: dict = {}
        if text.startswith(IDL_SEPARATOR):
            for part in text.split("=" * 80 + "\n")[1:]:
                _, idl = part.split("\n", 1)
                typs.update(get_types_from_idl(idl))
        else:
            typs.update(get_types_from_idl(text))
        return typs
    return get_types_from_msg(text, msgtype)


@functools.lru_cache(maxsize=256)
def _store_from_definition(msgtype: str, text: str, fmt: str) -> Typestore:
    store = _rosbags_typestore(Stores.EMPTY)
    store.register(parse_definition(msgtype, text, fmt))
    if msgtype not in store.fielddefs:
        raise TypesysError(f"definition does not define {msgtype}")
    store.get_msgdef(msgtype)  # resolves every nested type: KeyError if one is missing
    return store


def _digest(store: Typestore, msgtype: str, serialization: str) -> str:
    if serialization == ROS1:
        return store.generate_msgdef(msgtype)[1]
    return store.hash_rihs01(msgtype)


@dataclass(frozen=True)
class Decoder:
    """Turns one connection's raw bytes into a message object.

    ``source`` says where the definition came from: ``log`` or ``shipped``.
    """

    msgtype: str
    serialization: str
    store: Typestore
    source: str

    def __call__(self, data: bytes | memoryview) -> object:
        if self.serialization == ROS1:
            return self.store.deserialize_ros1(data, self.msgtype)
        return self.store.deserialize_cdr(data, self.msgtype)


def make_decoder(msgtype: str, serialization: str, definition: str = "", fmt: str = "msg",
                 digest: str = "") -> tuple[Decoder | None, str]:
    """A decoder for one connection, and why there is none when it is ``None`` (one line; the
    parser's own text goes to the debug log, ``-vv``).

    The log's ``definition`` is used when it parses; otherwise the shipped type of that name,
    unless ``digest`` (ROS 1 md5sum or RIHS01 hash) shows the log's type is a different one.
    """
    msgtype = normalize_msgtype(msgtype)
    if serialization not in (ROS1, CDR):
        return None, f"message encoding {serialization!r} is not ros1 or cdr"
    reason = "no definition in the log"
    if definition.strip():
        try:
            return Decoder(msgtype, serialization,
                           _store_from_definition(msgtype, definition, fmt), "log"), ""
        except (TypesysError, ValueError, KeyError) as err:
            reason = "definition does not parse"
            log.debug("%s: definition in the log does not parse: %s", msgtype, err)
    store = shipped_typestore(serialization)
    if msgtype not in store.fielddefs:
        return None, f"{reason}, and {msgtype} is not a shipped type"
    if digest and _digest(store, msgtype, serialization) != digest:
        return None, f"{reason}, and the shipped {msgtype} has another hash"
    return Decoder(msgtype, serialization, store, "shipped"), ""

