"""Message types: the shipped type stores and decoders built from the definitions in a log.

Two stores ship with the package: ROS 1 (noetic) and ROS 2 (humble) standard messages, each with
Rethink's ``baxter_core_msgs`` (and ``tf2_msgs/TFMessage``, absent from rosbags' noetic store)
registered from ``headadapt_cli/data/msgs``. A log's own definitions
win; the shipped ones are the fallback for logs that carry none (rosbag2 sqlite3 files of older
ROS 2 releases), and are refused when the log's hash says the definition differs.

Type names are normalised to the ROS 2 form ``pkg/msg/Type`` everywhere.

A ROS 1 connection whose md5sum is that of a standard type ingest reads
(:data:`STANDARD_ROS1_MD5`) carries that type: its decoder is made without parsing the
definition, which is parsed (or, failing that, the shipped one taken) when a message is first
decoded in full. Ingest reads those types with :mod:`headadapt_cli.logs.partial` and never
decodes its images, so it parses no definition at all.
"""

from __future__ import annotations

import functools
import logging
import struct
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from typing import Any, cast

from rosbags.interfaces import Nodetype
from rosbags.serde import SerdeError
from rosbags.serde.cdr import generate_deserialize_cdr
from rosbags.serde.ros1 import generate_deserialize_ros1
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg
from rosbags.typesys import get_typestore as _rosbags_typestore
from rosbags.typesys.base import normalize_fieldname
from rosbags.typesys.store import Typestore

log = logging.getLogger(__name__)

#: serialisation formats: ROS 1 wire format, CDR (ROS 2)
ROS1 = "ros1"
CDR = "cdr"

IDL_SEPARATOR = "=" * 80 + "\nIDL: "

#: ROS 1 md5sums of the shipped standard types that ingest reads (and the images beside them),
#: as the shipped store computes them (checked by the tests)
STANDARD_ROS1_MD5 = {
    "sensor_msgs/msg/JointState": "3066dcd76a6cfaef579bd0f34173e9fd",
    "baxter_core_msgs/msg/EndpointState": "44bea01d596ff699fa1447bec34167ac",
    "baxter_core_msgs/msg/EndEffectorState": "ade777f069d738595bc19e246b8ec7a0",
    "geometry_msgs/msg/PoseStamped": "d3812c3cbc69362b77dc0b19b345f8f5",
    "tf2_msgs/msg/TFMessage": "94810edda583a504dfda3829e70d7eec",
    "sensor_msgs/msg/Image": "060021388200f6f0f447d0fcd9c64743",
    "sensor_msgs/msg/CompressedImage": "8f7a12909da2c9d3332d540a0977563f",
    "sensor_msgs/msg/CameraInfo": "c9a58c1b0b154e0e6da7578cb991d214",
}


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
    _resolve(store, msgtype, set())   # KeyError if a nested type is missing
    return store


def _resolve(store: Typestore, msgtype: str, seen: set[str]) -> None:
    """Look up every type nested in ``msgtype`` (KeyError for one the store lacks)."""
    seen.add(msgtype)
    for _, desc in store.fielddefs[msgtype][1]:
        while desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            desc = desc[1][0]
        if desc[0] == Nodetype.NAME and desc[1] not in seen:
            _resolve(store, desc[1], seen)


class _ReadDef:
    """What generated deserialisers use of one type: its fields, class and, generated when first
    asked for, its own deserialiser in each layout."""

    def __init__(self, readers: _Readers, typename: str) -> None:
        # the generated code asks the store only for get_msgdef and max_sequence_length
        self._store = cast(Typestore, readers)
        self.fields = [(normalize_fieldname(name), desc)
                       for name, desc in readers.store.fielddefs[typename][1]]
        self.cls = readers.store.types[typename]

    @functools.cached_property
    def deserialize_ros1(self) -> Any:
        return generate_deserialize_ros1(self.fields, self._store)

    @functools.cached_property
    def deserialize_cdr_le(self) -> Any:
        return generate_deserialize_cdr(self.fields, self._store, "le")

    @functools.cached_property
    def deserialize_cdr_be(self) -> Any:
        return generate_deserialize_cdr(self.fields, self._store, "be")


class _Readers:
    """The deserialisers of one store's types, each generated when first used.

    rosbags' ``Typestore.get_msgdef`` generates fourteen functions per type (sizes, serialisers,
    conversions) where reading needs one; that was most of the fixed cost of reading a log. This
    stands in for the store in the generated code (which looks nested types up by
    ``get_msgdef``); the checks and errors are ``Typestore.deserialize_ros1``/``_cdr``'s.
    """

    def __init__(self, store: Typestore) -> None:
        self.store = store
        self.max_sequence_length = store.max_sequence_length
        self._defs: dict[str, _ReadDef] = {}

    def get_msgdef(self, typename: str) -> _ReadDef:
        d = self._defs.get(typename)
        if d is None:
            d = self._defs[typename] = _ReadDef(self, typename)
        return d

    def ros1(self, rawdata: bytes | memoryview, typename: str) -> object:
        msgdef = self.get_msgdef(typename)
        try:
            message, pos = msgdef.deserialize_ros1(rawdata, 0, msgdef.cls, self)
        except (struct.error, UnicodeDecodeError, ValueError) as exc:
            raise SerdeError(f"Could not deserialize {typename!r}: {exc}") from exc
        if pos != len(rawdata):
            raise SerdeError(f"ROS1 message size mismatch for {typename!r}.")
        return message

    def cdr(self, rawdata: bytes | memoryview, typename: str) -> object:
        if len(rawdata) < 4 or bytes(rawdata[:2]) not in {b"\x00\x00", b"\x00\x01"}:
            raise SerdeError("Invalid or unsupported CDR encapsulation.")
        msgdef = self.get_msgdef(typename)
        func = msgdef.deserialize_cdr_le if rawdata[1] else msgdef.deserialize_cdr_be
        try:
            message, pos = func(rawdata[4:], 0, msgdef.cls, self)
        except (struct.error, UnicodeDecodeError, ValueError) as exc:
            raise SerdeError(f"Could not deserialize {typename!r}: {exc}") from exc
        if pos + 4 + 3 < len(rawdata):
            raise SerdeError(f"CDR message size mismatch for {typename!r}.")
        return message


@functools.lru_cache(maxsize=256)
def _readers(store: Typestore) -> _Readers:
    return _Readers(store)


def _digest(store: Typestore, msgtype: str, serialization: str) -> str:
    if serialization == ROS1:
        return store.generate_msgdef(msgtype)[1]
    return store.hash_rihs01(msgtype)


@dataclass(frozen=True, eq=False)
class Decoder:
    """Turns one connection's raw bytes into a message object.

    ``resolve`` gives the type store and where the definition came from (``source``: ``log``
    or ``shipped``); it runs once, when the store is first needed. ``standard``: the log's
    digest says the type is the shipped standard one (:data:`STANDARD_ROS1_MD5`).
    """

    msgtype: str
    serialization: str
    resolve: Callable[[], tuple[Typestore, str]]
    standard: bool = False

    @functools.cached_property
    def _resolved(self) -> tuple[Typestore, str]:
        return self.resolve()

    @property
    def store(self) -> Typestore:
        return self._resolved[0]

    @property
    def source(self) -> str:
        return self._resolved[1]

    def __call__(self, data: bytes | memoryview) -> object:
        if self.serialization == ROS1:
            return _readers(self.store).ros1(data, self.msgtype)
        return _readers(self.store).cdr(data, self.msgtype)


def _resolved(store: Typestore, source: str) -> Callable[[], tuple[Typestore, str]]:
    return lambda: (store, source)


def _standard_store(msgtype: str, definition: str, fmt: str) -> tuple[Typestore, str]:
    """The store of a standard ROS 1 type: the log's definition, else the shipped one (the
    digest matched it)."""
    if definition.strip():
        try:
            return _store_from_definition(msgtype, definition, fmt), "log"
        except (TypesysError, ValueError, KeyError) as err:
            log.debug("%s: definition in the log does not parse: %s", msgtype, err)
    return shipped_typestore(ROS1), "shipped"


def make_decoder(msgtype: str, serialization: str, definition: str = "", fmt: str = "msg",
                 digest: str = "") -> tuple[Decoder | None, str]:
    """A decoder for one connection, and why there is none when it is ``None`` (one line; the
    parser's own text goes to the debug log, ``-vv``).

    The log's ``definition`` is used when it parses; otherwise the shipped type of that name,
    unless ``digest`` (ROS 1 md5sum or RIHS01 hash) shows the log's type is a different one.
    A ROS 1 ``digest`` of :data:`STANDARD_ROS1_MD5` defers all of that to the first use.
    """
    msgtype = normalize_msgtype(msgtype)
    if serialization not in (ROS1, CDR):
        return None, f"message encoding {serialization!r} is not ros1 or cdr"
    if serialization == ROS1 and digest and STANDARD_ROS1_MD5.get(msgtype) == digest:
        log.debug("%s: the standard type by its md5sum; its definition is parsed when first "
                  "needed", msgtype)
        return Decoder(msgtype, ROS1, functools.partial(_standard_store, msgtype, definition,
                                                        fmt), standard=True), ""
    reason = "no definition in the log"
    if definition.strip():
        try:
            store = _store_from_definition(msgtype, definition, fmt)
            return Decoder(msgtype, serialization, _resolved(store, "log")), ""
        except (TypesysError, ValueError, KeyError) as err:
            reason = "definition does not parse"
            log.debug("%s: definition in the log does not parse: %s", msgtype, err)
    store = shipped_typestore(serialization)
    if msgtype not in store.fielddefs:
        return None, f"{reason}, and {msgtype} is not a shipped type"
    if digest and _digest(store, msgtype, serialization) != digest:
        return None, f"{reason}, and the shipped {msgtype} has another hash"
    return Decoder(msgtype, serialization, _resolved(store, "shipped")), ""
