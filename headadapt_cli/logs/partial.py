"""Partial decoders for the hot message types: only the leading fields a consumer reads.

Ingest reads ~400 small messages per second of log (joint states, endpoint states); decoding
them fully costs more than reading a depth-heavy file. These decoders parse the wire bytes of
ROS 1 and little-endian CDR directly and return light objects with the same attribute paths as
the full messages, for the fields listed:

- ``sensor_msgs/JointState``: ``header``, ``name``, ``position``;
- ``baxter_core_msgs/EndpointState``: ``header``, ``pose``.

They are used only for connections whose definition is the standard one (see
:func:`applies`); anything else, including big-endian CDR, takes the full decoder.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys.store import Typestore

from headadapt_cli.logs.types import CDR, ROS1, Decoder


class Time(NamedTuple):
    sec: int
    nanosec: int


class Header(NamedTuple):
    stamp: Time
    frame_id: str


class Point(NamedTuple):
    x: float
    y: float
    z: float


class Quaternion(NamedTuple):
    x: float
    y: float
    z: float
    w: float


class Pose(NamedTuple):
    position: Point
    orientation: Quaternion


class JointState(NamedTuple):
    header: Header
    name: tuple[str, ...]
    position: np.ndarray


class EndpointState(NamedTuple):
    header: Header
    pose: Pose


_U32 = struct.Struct("<I")
_I32U32 = struct.Struct("<iI")
_SEQ_TIME = struct.Struct("<III")
_POSE = struct.Struct("<7d")


#: decoded name lists by their wire bytes (a log repeats the same few lists in every message)
_NAMES: dict[bytes, tuple[str, ...]] = {}
_NAMES_KEPT = 256


def _remember(key: bytes, names: tuple[str, ...]) -> tuple[str, ...]:
    if len(_NAMES) >= _NAMES_KEPT:
        _NAMES.clear()
    _NAMES[key] = names
    return names


def _pose(data: bytes, pos: int) -> Pose:
    x, y, z, qx, qy, qz, qw = _POSE.unpack_from(data, pos)
    return Pose(Point(x, y, z), Quaternion(qx, qy, qz, qw))


# --- ROS 1: no alignment, strings without terminator ------------------------------------------

def _ros1_header(data: bytes) -> tuple[Header, int]:
    _, sec, nsec = _SEQ_TIME.unpack_from(data, 0)
    (n,) = _U32.unpack_from(data, 12)
    return Header(Time(sec, nsec), bytes(data[16:16 + n]).decode()), 16 + n


def _ros1_strings(data: bytes, pos: int) -> tuple[tuple[str, ...], int]:
    (count,) = _U32.unpack_from(data, pos)
    start = pos = pos + 4
    for _ in range(count):
        (n,) = _U32.unpack_from(data, pos)
        pos += 4 + n
    key = bytes(data[start - 4:pos])
    names = _NAMES.get(key)
    if names is None:
        out = []
        at = start
        for _ in range(count):
            (n,) = _U32.unpack_from(data, at)
            out.append(bytes(data[at + 4:at + 4 + n]).decode())
            at += 4 + n
        names = _remember(key, tuple(out))
    return names, pos


def ros1_joint_state(data: bytes) -> JointState:
    header, pos = _ros1_header(data)
    names, pos = _ros1_strings(data, pos)
    (count,) = _U32.unpack_from(data, pos)
    return JointState(header, names, np.frombuffer(data, "<f8", count, pos + 4))


def ros1_endpoint_state(data: bytes) -> EndpointState:
    header, pos = _ros1_header(data)
    return EndpointState(header, _pose(data, pos))


# --- CDR little endian: 4-byte encapsulation header, alignment from there, strings with NUL --

def _align(pos: int, n: int) -> int:
    """Next multiple of ``n`` counted from the end of the encapsulation header (offset 4)."""
    return pos + (-(pos - 4) % n)


def _cdr_header(data: bytes) -> tuple[Header, int]:
    sec, nsec = _I32U32.unpack_from(data, 4)
    (n,) = _U32.unpack_from(data, 12)
    return Header(Time(sec, nsec), bytes(data[16:16 + n - 1]).decode()), 16 + n


def _cdr_strings(data: bytes, pos: int) -> tuple[tuple[str, ...], int]:
    pos = _align(pos, 4)
    (count,) = _U32.unpack_from(data, pos)
    start = pos = pos + 4
    for _ in range(count):
        pos = _align(pos, 4)
        (n,) = _U32.unpack_from(data, pos)
        pos += 4 + n
    key = bytes(data[start - 4:pos])  # the strings start 4-aligned: the bytes fix the names
    names = _NAMES.get(key)
    if names is None:
        out = []
        at = start
        for _ in range(count):
            at = _align(at, 4)
            (n,) = _U32.unpack_from(data, at)
            out.append(bytes(data[at + 4:at + 4 + n - 1]).decode())
            at += 4 + n
        names = _remember(key, tuple(out))
    return names, pos


def cdr_joint_state(data: bytes) -> JointState:
    header, pos = _cdr_header(data)
    names, pos = _cdr_strings(data, pos)
    pos = _align(pos, 4)
    (count,) = _U32.unpack_from(data, pos)
    pos = _align(pos + 4, 8)
    return JointState(header, names, np.frombuffer(data, "<f8", count, pos))


def cdr_endpoint_state(data: bytes) -> EndpointState:
    header, pos = _cdr_header(data)
    return EndpointState(header, _pose(data, _align(pos, 8)))


#: (message type, serialisation) -> partial decoder
PARTIAL: dict[tuple[str, str], Callable[[bytes], object]] = {
    ("sensor_msgs/msg/JointState", ROS1): ros1_joint_state,
    ("sensor_msgs/msg/JointState", CDR): cdr_joint_state,
    ("baxter_core_msgs/msg/EndpointState", ROS1): ros1_endpoint_state,
    ("baxter_core_msgs/msg/EndpointState", CDR): cdr_endpoint_state,
}
CDR_LE = b"\x00\x01"  # encapsulation id of little-endian plain CDR


_HEADER = (("header.stamp.sec", "int32"), ("header.stamp.nanosec", "uint32"),
           ("header.frame_id", "string"))
_POSE_FIELDS = tuple((f"pose.{part}.{c}", "float64")
                     for part, axes in (("position", "xyz"), ("orientation", "xyzw"))
                     for c in axes)
#: the leading fields each partial decoder reads, as (path, type) after ROS 1's Header.seq
LAYOUTS = {
    "sensor_msgs/msg/JointState": _HEADER + (("name", "string[]"), ("position", "float64[]")),
    "baxter_core_msgs/msg/EndpointState": _HEADER + _POSE_FIELDS,
}


def _flat(store: Typestore, msgtype: str, prefix: str = "") -> list[tuple[str, str]]:
    """Fields of ``msgtype`` flattened depth first as (path, base type)."""
    out: list[tuple[str, str]] = []
    for name, desc in store.fielddefs[msgtype][1]:
        path = prefix + name
        if desc[0] == Nodetype.BASE:
            out.append((path, desc[1][0]))
        elif desc[0] == Nodetype.NAME:
            out += _flat(store, desc[1], path + ".")
        else:
            sub, size = desc[1]
            inner = sub[1][0] if sub[0] == Nodetype.BASE else sub[1]
            out.append((path, f"{inner}[{size if desc[0] == Nodetype.ARRAY else ''}]"))
    return out


def applies(decoder: Decoder) -> bool:
    """Whether a connection's type starts with the fields its partial decoder reads."""
    if (decoder.msgtype, decoder.serialization) not in PARTIAL:
        return False
    fields = _flat(decoder.store, decoder.msgtype)
    if decoder.serialization == ROS1:
        if fields[:1] != [("header.seq", "uint32")]:
            return False
        fields = fields[1:]
    want = LAYOUTS[decoder.msgtype]
    return tuple(fields[:len(want)]) == want


def partial_decoder(decoder: Decoder) -> Callable[[bytes], object] | None:
    """The partial decoder of a connection, or ``None`` when the full one must be used.

    The CDR decoders check the encapsulation and fall back to the full decoder for big-endian
    messages."""
    if not applies(decoder):
        return None
    fast = PARTIAL[(decoder.msgtype, decoder.serialization)]
    if decoder.serialization == ROS1:
        return fast

    def cdr(data: bytes) -> object:
        return fast(data) if bytes(data[:2]) == CDR_LE else decoder(data)

    return cdr
