"""Compare two logs message by message, decoded: numbers within a tolerance, the rest exactly.

Not a test module: the shared comparator of the sample-log tests. Topics, message types, log
stamps, header stamps, counts, strings, integers and array shapes must be equal; floating-point
values may differ by ``rel`` of their scale (the largest magnitude of that field in the message,
at least 1), so that another numpy, scipy or pinocchio build, rounding the last bit otherwise,
regenerates the same samples.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterator
from functools import cache
from pathlib import Path

import numpy as np

REL_TOL = 1e-9


@cache
def _field_names(cls: type) -> tuple[str, ...] | None:
    """The fields of a dataclass type (``None``: not a dataclass), looked up once per type:
    a log holds tens of thousands of messages of a handful of types."""
    if not dataclasses.is_dataclass(cls):
        return None
    return tuple(f.name for f in dataclasses.fields(cls))


def leaves(obj: object, where: str = "") -> Iterator[tuple[str, object]]:
    """(field path, value) of every scalar or array inside a decoded message."""
    out: list[tuple[str, object]] = []
    _collect(obj, where, out)
    return iter(out)


def _collect(obj: object, where: str, out: list[tuple[str, object]]) -> None:
    names = None if isinstance(obj, type) else _field_names(type(obj))
    if names is not None:
        for name in names:
            _collect(getattr(obj, name), f"{where}.{name}", out)
    elif isinstance(obj, (list, tuple)):
        out.append((f"{where}#len", len(obj)))
        if all(type(item) is str for item in obj):          # names: compared exactly, at once
            out.append((f"{where}[:]", tuple(obj)))
            return
        for i, item in enumerate(obj):
            _collect(item, f"{where}[{i}]", out)
    else:
        out.append((where, obj))


def _close(x, y, atol: float) -> bool:
    """``np.isclose(x, y, rtol=0, atol=atol, equal_nan=True)`` of two scalars, in plain Python
    (numpy's costs microseconds per call, and the logs hold hundreds of thousands)."""
    if x == y:
        return True
    if math.isnan(x) and math.isnan(y):
        return True
    if math.isinf(x) or math.isinf(y):         # an infinity equals only itself
        return False
    return abs(x - y) <= atol


def difference(a: object, b: object, rel: float = REL_TOL, skip_arrays: bool = False) -> str:
    """Where two decoded messages differ beyond the tolerance ('' when they agree)."""
    la, lb = list(leaves(a)), list(leaves(b))
    if [k for k, _ in la] != [k for k, _ in lb]:
        return "different fields"
    for (key, x), (_, y) in zip(la, lb):
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            x, y = np.asarray(x), np.asarray(y)
            if x.shape != y.shape or x.dtype != y.dtype:
                return f"{key}: shape/dtype {x.shape} {x.dtype} vs {y.shape} {y.dtype}"
            if skip_arrays or x.tobytes() == y.tobytes():    # the same bits: equal
                continue
            if x.dtype.kind == "f":
                scale = max(1.0, float(np.max(np.abs(x), initial=0.0)))
                if not np.allclose(x, y, rtol=0.0, atol=rel * scale, equal_nan=True):
                    worst = float(np.nanmax(np.abs(x - y)))
                    return f"{key}: differs by {worst:.3g} (tolerance {rel * scale:.3g})"
            else:
                return f"{key}: integer array differs"
        elif isinstance(x, float) or isinstance(y, float):
            if not _close(x, y, rel * max(1.0, abs(x))):
                return f"{key}: {x!r} vs {y!r}"
        elif x != y:
            return f"{key}: {x!r} vs {y!r}"
    return ""


def compare_logs(a: Path, b: Path, rel: float = REL_TOL,
                 image_prefix: str = "/camera/") -> str:
    """The first difference between two logs ('' when they agree). Rendered images (topics under
    ``image_prefix``) are compared by stamps, shapes and layout only: their float32 ray casting
    may round otherwise on another build."""
    from headadapt_cli.logs import open_log

    with open_log(a) as la, open_log(b) as lb:
        n = 0
        for x, y in itertools.zip_longest(la.messages(), lb.messages()):
            n += 1
            if x is None or y is None:
                return f"message counts differ: message {n} is in one log only"
            head = (x.topic, x.msgtype, x.log_time_ns)
            if head != (y.topic, y.msgtype, y.log_time_ns):
                return f"message {n}: {head} vs {(y.topic, y.msgtype, y.log_time_ns)}"
            why = difference(x.msg, y.msg, rel, skip_arrays=x.topic.startswith(image_prefix))
            if why:
                return f"message {n} ({x.topic} at {x.log_time_ns} ns): {why}"
        for stats in (la.stats, lb.stats):
            if stats.undecodable or stats.no_definition:
                return f"messages that do not decode: {dict(stats.undecodable)}"
    return ""
