"""Accepted ranges of the numbers a user gives, defined once for the options and the files.

A :class:`Range` says what it accepts (``in (0, 1]``, ``at least 1``) and checks a value;
the caller names where the value came from (``--alpha 5: ...`` or ``index x.index: k = 0 ...``).
NaN is outside every range; infinities only where a bound is infinite and ``finite`` is off.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class Range:
    """Numbers from ``lo`` to ``hi``; ``lo_open``/``hi_open`` exclude the bound itself."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False
    finite: bool = True
    unit: str = ""

    def describe(self) -> str:
        """What is accepted, e.g. ``in (0, 1]``, ``at least 1``, ``a finite number``."""
        u = f" {self.unit}" if self.unit else ""
        has_lo, has_hi = math.isfinite(self.lo), math.isfinite(self.hi)
        if has_lo and has_hi:
            return (f"in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
                    f"{')' if self.hi_open else ']'}{u}")
        if has_lo:
            return f"{'greater than' if self.lo_open else 'at least'} {self.lo:g}{u}"
        if has_hi:
            return f"{'less than' if self.hi_open else 'at most'} {self.hi:g}{u}"
        return "an integer" if self.integer else "a finite number"

    def problem(self, value: object) -> str | None:
        """``None`` if ``value`` is accepted, else what was expected (``must be in (0, 1]``)."""
        kind = "an integer" if self.integer else "a number"
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return f"must be {kind}, not {type(value).__name__}"
        x = float(value)
        what = self.describe()
        if math.isnan(x):
            return f"must be {what}"
        if self.finite and math.isinf(x):
            return f"must be {what}" if what == "a finite number" else f"must be finite and {what}"
        if x < self.lo or x > self.hi or (self.lo_open and x == self.lo) \
                or (self.hi_open and x == self.hi):
            return f"must be {what}"
        if self.integer and math.isfinite(x) and x != int(x):
            return "must be an integer"
        return None


def fmt_value(value: object) -> str:
    """A value as the user would have typed it (``5``, ``nan``, ``0.001``, ``(1, 2, 3)``)."""
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):
        return " ".join(fmt_value(v) for v in value)
    return str(value)


#: EMA weight of the newest head sample (METHOD.md eq. 1): 0 would ignore every new sample
ALPHA = Range(0.0, 1.0, lo_open=True)
#: a positive time, distance, limit or step
POSITIVE = Range(0.0, lo_open=True)
#: a weight, distance or margin that may be zero
NON_NEGATIVE = Range(0.0)
ANY_FINITE = Range()
#: demonstrations blended per step
KNN_K = Range(1.0, integer=True)
#: fraction of the URDF velocity limits
FRACTION = Range(0.0, 1.0, lo_open=True)
#: ``adapt``'s output trajectory rate and control-step rate
OUTPUT_RATE_HZ = Range(1.0, 10_000.0, unit="Hz")
CONTROL_RATE_HZ = Range(1.0, 1_000.0, unit="Hz")
#: ``ingest``'s resampling clock
INGEST_RATE_HZ = Range(1.0, 1_000.0, unit="Hz")
#: how far from the robot base a head (or a camera) may be: the arm reaches about 1.3 m
WORKSPACE_M = 100.0


def check_fields(obj: object, table: dict[str, tuple[str, Range]]) -> None:
    """Raise :class:`~headadapt_cli.errors.UsageError` for the first field of ``obj`` outside its
    range, named by its option: ``--alpha 5: must be in (0, 1]``."""
    from headadapt_cli.errors import UsageError

    for name, (option, accepted) in table.items():
        value = getattr(obj, name)
        problem = accepted.problem(value)
        if problem is not None:
            err = UsageError(f"{option} {fmt_value(value)}: {problem}")
            err.field, err.value, err.problem = name, value, problem  # for callers to rephrase
            raise err


def check_point(option: str, value: object, limit_m: float = WORKSPACE_M) -> None:
    """A point ``(x, y, z)`` [m]: three finite numbers within ``limit_m`` of the origin."""
    from headadapt_cli.errors import UsageError

    try:
        xyz = [float(v) for v in value] if isinstance(value, Iterable) else []
    except (TypeError, ValueError):
        xyz = []
    if len(xyz) != 3 or not all(math.isfinite(v) for v in xyz):
        raise UsageError(f"{option} {fmt_value(value)}: must be three finite numbers [m]")
    if math.hypot(*xyz) > limit_m:
        raise UsageError(f"{option} {fmt_value(value)}: must lie within {limit_m:g} m")
