"""``--fail-on`` expressions: ``METRIC OP VALUE``, e.g. ``final_error_mm>2``, ``completed==false``.

OP is one of ``> >= < <= == !=``; VALUE a number or ``true``/``false`` (booleans compare as 1/0).
An expression *fails* a run when it holds for that run's metric, or when the run's value is
``n/a`` (a figure that could not be measured is not taken as a pass). Every expression is applied
to every run that has the metric; a run without it (a task figure of another task, e.g.
``task_face_offset_pct_width_max`` on a ``book`` run) is skipped, and a metric that no run has
is a usage error.

With baselines (``adapt --baseline``), a metric may name whose it is: ``method.task_error_mm``
(the run itself, as a bare name), ``replay.task_error_mm``, ``dmp.task_pass``; and VALUE may be
such a name, comparing the method with a baseline on the same run:
``method.hold_error_mm > dmp.hold_error_mm`` fails a run where the method is worse than its DMP
baseline. A run without that baseline is skipped.
"""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass

from headadapt_cli.errors import HeadadaptError, UsageError

EXIT_CHECK_FAILED = 4

OPERATORS: dict[str, Callable[[float, float], bool]] = {
    ">=": operator.ge, "<=": operator.le, "==": operator.eq, "!=": operator.ne,
    ">": operator.gt, "<": operator.lt,
}
_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_EXPR = re.compile(rf"^\s*({_NAME}(?:\.{_NAME})?)\s*(>=|<=|==|!=|>|<)\s*(\S+)\s*$")
#: a qualified metric on the right-hand side: ``dmp.task_error_mm``
_QUALIFIED = re.compile(rf"^{_NAME}\.{_NAME}$")
_BOOLS = {"true": True, "false": False}


class CheckFailedError(HeadadaptError):
    """One or more ``--fail-on`` expressions held (exit 4); the report is written."""

    exit_code = EXIT_CHECK_FAILED


@dataclass(frozen=True)
class Check:
    """One parsed expression: fail when ``metric op threshold`` (``threshold`` the value of the
    metric ``other`` of the same run when that is set)."""

    text: str
    metric: str
    op: str
    threshold: float | bool
    other: str | None = None

    def holds(self, value: float | int | bool, other: float | int | bool | None = None) -> bool:
        threshold = self.threshold if other is None else other
        return bool(OPERATORS[self.op](float(value), float(threshold)))


@dataclass(frozen=True)
class CheckResult:
    """A check applied to one run; ``value`` ``None`` is n/a; ``applies`` False: the run has no
    such metric (skipped, never failed)."""

    check: Check
    run: str
    value: float | int | bool | None
    failed: bool
    applies: bool = True
    other_value: float | int | bool | None = None

    @property
    def status(self) -> str:
        return "skipped" if not self.applies else ("failed" if self.failed else "passed")

    def line(self) -> str:
        shown = "n/a" if self.value is None else _show(self.value)
        if self.check.other is not None:
            other = "n/a" if self.other_value is None else _show(self.other_value)
            shown += f", {self.check.other} = {other}"
        return f"{self.run}: {self.check.metric} = {shown} (--fail-on '{self.check.text}')"

    def to_json(self) -> dict:
        out = {"expr": self.check.text, "run": self.run, "metric": self.check.metric,
               "value": self.value, "failed": self.failed, "status": self.status}
        if self.check.other is not None:
            out.update(other=self.check.other, other_value=self.other_value)
        return out


def _show(x: float | int | bool) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    return str(x) if isinstance(x, int) else f"{x:.6g}"


def parse_check(text: str) -> Check:
    """Parse ``text``; a malformed expression is a UsageError (exit 2)."""
    m = _EXPR.match(text)
    if m is None:
        raise UsageError(f"--fail-on {text!r}: expected METRIC OP VALUE with OP one of "
                         f"{' '.join(sorted(OPERATORS, key=len))}, e.g. 'final_error_mm>2'")
    name, op, raw = m.groups()
    threshold: float | bool
    if raw.lower() in _BOOLS:
        threshold = _BOOLS[raw.lower()]
    elif _QUALIFIED.match(raw):
        return Check(text=text.strip(), metric=name, op=op, threshold=0.0, other=raw)
    else:
        try:
            threshold = float(raw)
        except ValueError:
            raise UsageError(f"--fail-on {text!r}: {raw!r} is not a number, true/false or a "
                             "metric of the method or a baseline (e.g. dmp.task_error_mm)"
                             ) from None
        if not math.isfinite(threshold):
            raise UsageError(f"--fail-on {text!r}: the value must be finite")
    return Check(text=text.strip(), metric=name, op=op, threshold=threshold)


def check_names(checks: Collection[Check], known: Collection[str]) -> None:
    """Refuse (UsageError) a check on a metric no run has, listing the metric names."""
    named = {c.metric for c in checks} | {c.other for c in checks if c.other is not None}
    unknown = sorted(named - set(known))
    if unknown:
        raise UsageError(f"--fail-on: unknown metric(s) {', '.join(unknown)}; metrics: "
                         f"{', '.join(known)}")


def evaluate(checks: Collection[Check],
             metrics_by_run: Mapping[str, Mapping[str, float | int | bool | None]]
             ) -> list[CheckResult]:
    """Every check on every run, in the order given."""
    out = []
    for check in checks:
        for run, metrics in metrics_by_run.items():
            if check.metric not in metrics or (check.other is not None
                                               and check.other not in metrics):
                out.append(CheckResult(check, run, None, failed=False, applies=False))
                continue
            value = metrics[check.metric]
            other = metrics[check.other] if check.other is not None else None
            na = value is None or (check.other is not None and other is None)
            out.append(CheckResult(check, run, value,
                                   failed=na or check.holds(value, other),  # type: ignore[arg-type]
                                   other_value=other))
    return out


def failure_message(results: Collection[CheckResult]) -> str | None:
    """One line naming every failed metric and its value, or ``None`` when all passed."""
    failed = [r for r in results if r.failed]
    if not failed:
        return None
    return f"{len(failed)} check(s) failed: " + "; ".join(r.line() for r in failed)
