"""Build message objects of one type store from messages of another, or from plain dicts.

Callers build a message once (a rosbags object of any store, or a nested ``dict``) and
:func:`to_store` makes the object a given store serialises.
Fields are matched by name, case-insensitively, which covers the ROS 1 / ROS 2 differences
(``CameraInfo`` ``D,K,R,P`` vs ``d,k,r,p``); fields the source lacks take ROS defaults (zero,
empty), e.g. ROS 1 ``Header.seq``. ``Time``/``Duration`` fields also accept integer nanoseconds.
A dict key that matches no field is an error.
"""

from __future__ import annotations

import dataclasses
import keyword
from collections.abc import Mapping
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys.store import Typestore

TIME_TYPES = ("builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")
#: fields that exist in one ROS version only; a dict may carry them for either
VERSION_ONLY_FIELDS = frozenset({"seq"})

_DTYPES = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}


def to_store(store: Typestore, msgtype: str, value: Any) -> object:
    """``value`` as an instance of ``store.types[msgtype]`` (returned as is when it already is)."""
    cls = store.types[msgtype]
    if type(value) is cls:
        return value
    if msgtype in TIME_TYPES and isinstance(value, (int, np.integer)):
        sec, nanosec = divmod(int(value), 1_000_000_000)
        return cls(sec=sec, nanosec=nanosec)
    fields = store.fielddefs[msgtype][1]
    source = _fields_of(value)
    lower = {k.lower(): k for k in source}
    args = {}
    used = set()
    for name, desc in fields:
        key = _match(name, source, lower)
        attr = _attr_name(name)
        if key is None:
            args[attr] = _default(store, desc)
        else:
            used.add(key)
            args[attr] = _convert(store, desc, source[key], f"{msgtype}.{name}")
    if isinstance(value, Mapping):
        unknown = set(source) - used - VERSION_ONLY_FIELDS
        if unknown:
            raise ValueError(f"{msgtype} has no field(s) {', '.join(sorted(unknown))}")
    return cls(**args)


def _attr_name(name: str) -> str:
    return f"{name}_" if keyword.iskeyword(name) else name


def _fields_of(value: Any) -> dict[str, Any]:
    if isinstance(value, Mapping):
        return dict(value)
    if dataclasses.is_dataclass(value):  # rosbags messages of any store
        return {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    raise TypeError(f"a message must be a dict or a rosbags message, not {type(value).__name__}")


def _match(name: str, source: dict[str, Any], lower: dict[str, str]) -> str | None:
    for cand in (name, _attr_name(name)):
        if cand in source:
            return cand
    return lower.get(name.lower())


def _default(store: Typestore, desc: tuple) -> Any:
    kind, arg = desc
    if kind == Nodetype.BASE:
        base = arg[0]
        if base == "string":
            return ""
        return False if base == "bool" else (0.0 if base.startswith("float") else 0)
    if kind == Nodetype.NAME:
        return to_store(store, arg, {})
    (sub_kind, sub_arg), size = arg
    n = size if kind == Nodetype.ARRAY else 0
    if sub_kind == Nodetype.BASE and sub_arg[0] != "string":
        return np.zeros(n, dtype=_DTYPES[sub_arg[0]])
    return [_default(store, (sub_kind, sub_arg)) for _ in range(n)]


def _convert(store: Typestore, desc: tuple, value: Any, where: str) -> Any:
    kind, arg = desc
    if kind == Nodetype.BASE:
        base = arg[0]
        if base == "string":
            return str(value)
        return bool(value) if base == "bool" else (
            float(value) if base.startswith("float") else int(value))
    if kind == Nodetype.NAME:
        return to_store(store, arg, value)
    (sub_kind, sub_arg), size = arg
    out: np.ndarray | list[Any]
    if sub_kind == Nodetype.BASE and isinstance(value, (bytes, bytearray, memoryview)):
        out = np.frombuffer(value, dtype=np.uint8).view(_DTYPES[sub_arg[0]])  # image data
    elif sub_kind == Nodetype.BASE and sub_arg[0] != "string":
        out = np.asarray(value, dtype=_DTYPES[sub_arg[0]]).reshape(-1)
    elif sub_kind == Nodetype.BASE:
        out = [str(v) for v in value]
    else:
        out = [to_store(store, sub_arg, v) for v in value]
    if kind == Nodetype.ARRAY and len(out) != size:
        raise ValueError(f"{where} needs {size} values, got {len(out)}")
    return out
