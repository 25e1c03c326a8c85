"""Partial decoders for the hot message types: only the leading fields a consumer reads.

Ingest reads ~400 small messages per second of log (joint states, endpoint states); decoding
them fully costs more than reading a depth-heavy file. These decoders parse the wire bytes of
ROS 1 and little-endian CDR directly and return light objects with the same attribute paths as
the full messages, for the fields listed:

- ``sensor_msgs/JointState``: ``header``, ``name``, ``position``;
- ``baxter_core_msgs/EndpointState`` and ``geometry_msgs/PoseStamped``: ``header``, ``pose``;
- ``baxter_core_msgs/EndEffectorState`` (ROS 1): ``timestamp``, ``position``;
- ``tf2_msgs/TFMessage`` (ROS 1): every transform's ``header``, ``child_frame_id`` and
  ``transform``.

They are used only for connections whose type is the standard one (see :func:`applies`: by
the digest, else by the fields of the definition); anything else, including big-endian CDR,
takes the full decoder.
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


class Vector3(NamedTuple):
    x: float
    y: float
    z: float


class Transform(NamedTuple):
    translation: Vector3
    rotation: Quaternion


class TransformStamped(NamedTuple):
    header: Header
    child_frame_id: str
    transform: Transform


class TFMessage(NamedTuple):
    transforms: list[TransformStamped]


class EndEffectorState(NamedTuple):
    timestamp: Time
    position: float


class JointState(NamedTuple):
    header: Header
    name: tuple[str, ...]
    position: np.ndarray


class PoseStamped(NamedTuple):
    """The leading fields of ``PoseStamped`` and of Baxter's ``EndpointState``."""

    header: Header
    pose: Pose


_U32 = struct.Struct("<I")
_I32U32 = struct.Struct("<iI")
_SEQ_TIME = struct.Struct("<III")
_POSE = struct.Struct("<7d")
_TIME_F32 = struct.Struct("<iI12xf")  # EndEffectorState: timestamp, id and 8 flags, position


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

def _ros1_string(data: bytes, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(data, pos)
    end = pos + 4 + n
    if end > len(data):
        raise ValueError("string runs past the message")
    return bytes(data[pos + 4:end]).decode(), end


def _ros1_header(data: bytes, pos: int = 0) -> tuple[Header, int]:
    _, sec, nsec = _SEQ_TIME.unpack_from(data, pos)
    frame, pos = _ros1_string(data, pos + _SEQ_TIME.size)
    return Header(Time(sec, nsec), frame), pos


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


def ros1_pose_stamped(data: bytes) -> PoseStamped:
    header, pos = _ros1_header(data)
    return PoseStamped(header, _pose(data, pos))


def ros1_end_effector_state(data: bytes) -> EndEffectorState:
    sec, nsec, position = _TIME_F32.unpack_from(data, 0)
    return EndEffectorState(Time(sec, nsec), position)


def ros1_tf_message(data: bytes) -> TFMessage:
    (count,) = _U32.unpack_from(data, 0)
    pos = 4
    out = []
    for _ in range(count):
        header, pos = _ros1_header(data, pos)
        child, pos = _ros1_string(data, pos)
        x, y, z, qx, qy, qz, qw = _POSE.unpack_from(data, pos)
        pos += _POSE.size
        out.append(TransformStamped(header, child,
                                    Transform(Vector3(x, y, z), Quaternion(qx, qy, qz, qw))))
    return TFMessage(out)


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


def cdr_pose_stamped(data: bytes) -> PoseStamped:
    header, pos = _cdr_header(data)
    return PoseStamped(header, _pose(data, _align(pos, 8)))


#: (message type, serialisation) -> partial decoder
PARTIAL: dict[tuple[str, str], Callable[[bytes], object]] = {
    ("sensor_msgs/msg/JointState", ROS1): ros1_joint_state,
    ("sensor_msgs/msg/JointState", CDR): cdr_joint_state,
    ("baxter_core_msgs/msg/EndpointState", ROS1): ros1_pose_stamped,
    ("baxter_core_msgs/msg/EndpointState", CDR): cdr_pose_stamped,
    ("geometry_msgs/msg/PoseStamped", ROS1): ros1_pose_stamped,
    ("geometry_msgs/msg/PoseStamped", CDR): cdr_pose_stamped,
    ("baxter_core_msgs/msg/EndEffectorState", ROS1): ros1_end_effector_state,
    ("tf2_msgs/msg/TFMessage", ROS1): ros1_tf_message,
}
CDR_LE = b"\x00\x01"  # encapsulation id of little-endian plain CDR


_HEADER = (("header.stamp.sec", "int32"), ("header.stamp.nanosec", "uint32"),
           ("header.frame_id", "string"))
_POSE_FIELDS = tuple((f"pose.{part}.{c}", "float64")
                     for part, axes in (("position", "xyz"), ("orientation", "xyzw"))
                     for c in axes)
_TRANSFORM = tuple((f"transforms[].transform.{part}.{c}", "float64")
                   for part, axes in (("translation", "xyz"), ("rotation", "xyzw")) for c in axes)
#: the leading fields each partial decoder reads, as (path, type) after ROS 1's Header.seq
#: (fields of a sequence's elements follow it, as ``name[].field``)
LAYOUTS = {
    "sensor_msgs/msg/JointState": _HEADER + (("name", "string[]"), ("position", "float64[]")),
    "baxter_core_msgs/msg/EndpointState": _HEADER + _POSE_FIELDS,
    "geometry_msgs/msg/PoseStamped": _HEADER + _POSE_FIELDS,
    "baxter_core_msgs/msg/EndEffectorState": (
        ("timestamp.sec", "int32"), ("timestamp.nanosec", "uint32"), ("id", "uint32"),
        *((flag, "uint8") for flag in ("enabled", "calibrated", "ready", "moving", "gripping",
                                       "missed", "error", "reverse")),
        ("position", "float32")),
    "tf2_msgs/msg/TFMessage": (
        ("transforms", "geometry_msgs/msg/TransformStamped[]"), ("transforms[].header.seq",
                                                                 "uint32"),
        *((f"transforms[].{path}", kind) for path, kind in _HEADER),
        ("transforms[].child_frame_id", "string"), *_TRANSFORM),
}


def _flat(store: Typestore, msgtype: str, prefix: str = "") -> list[tuple[str, str]]:
    """Fields of ``msgtype`` flattened depth first as (path, base type); a sequence or array
    of messages is followed by the fields of its element type (``path[].field``)."""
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
            if sub[0] == Nodetype.NAME:
                out += _flat(store, sub[1], path + "[].")
    return out


def applies(decoder: Decoder) -> bool:
    """Whether a connection's type starts with the fields its partial decoder reads: its
    digest says it is the standard type, or its definition's fields say so."""
    if (decoder.msgtype, decoder.serialization) not in PARTIAL:
        return False
    if decoder.standard:
        return True
    fields = _flat(decoder.store, decoder.msgtype)
    want = LAYOUTS[decoder.msgtype]
    if decoder.serialization == ROS1 and want[0][0].startswith("header."):
        if fields[:1] != [("header.seq", "uint32")]:
            return False
        fields = fields[1:]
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
