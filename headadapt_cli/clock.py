"""Clocks of recorded streams: times are used as given, in one clock, never re-based.

Two sources that must share a clock (a joint log and its head track, a head track and its
ground truth) are aligned on their overlap. Where their time ranges do not overlap (e.g. epoch
stamps against a recorder's relative time), that is an error naming both sources and both
ranges, unless the user states the offset (added to the second source's times) or asks to line
up the starts (``align="start"``) on purpose.
"""

from __future__ import annotations

from dataclasses import dataclass

from headadapt_cli.errors import InputError, UsageError

#: ``clock``: times as given (the default); ``start``: the second source's first time is moved
#: onto the first source's first time, then the offset is added
ALIGN_MODES = ("clock", "start")
DEFAULT_ALIGN = ALIGN_MODES[0]
NS = 1_000_000_000


def span_text(start_ns: int, end_ns: int) -> str:
    """``'12.480–20.000 s'``: a time range of a clock [ns], for messages."""
    return f"{int(start_ns) / NS:.3f}–{int(end_ns) / NS:.3f} s"


@dataclass(frozen=True)
class Alignment:
    """How a source's times were put into the reference's clock: ``shift_ns`` added to its
    stamps (``mode`` and the user's ``offset_s``), and the overlap [ns] that results."""

    mode: str
    offset_s: float
    shift_ns: int
    overlap_start_ns: int
    overlap_end_ns: int

    def to_dict(self) -> dict:
        return {"mode": self.mode, "offset_s": self.offset_s, "shift_ns": self.shift_ns,
                "shift_s": self.shift_ns / NS,
                "overlap_s": [self.overlap_start_ns / NS, self.overlap_end_ns / NS]}


def align(ref: tuple[int, int], ref_name: str, other: tuple[int, int], other_name: str, *,
          mode: str = DEFAULT_ALIGN, offset_s: float = 0.0, offset_option: str = "--time-offset",
          align_option: str = "--align start", min_overlap_ns: int = 1) -> Alignment:
    """Put ``other`` (start, end) [ns] into the clock of ``ref`` (start, end) [ns].

    Raises :class:`InputError` naming both sources and ranges when they do not overlap by at
    least ``min_overlap_ns`` once shifted."""
    if mode not in ALIGN_MODES:
        raise UsageError(f"--align {mode!r}: expected one of {', '.join(ALIGN_MODES)}")
    shift = round(offset_s * NS) + (ref[0] - other[0] if mode == "start" else 0)
    lo, hi = max(ref[0], other[0] + shift), min(ref[1], other[1] + shift)
    if hi - lo < min_overlap_ns:
        shifted = (f" ({span_text(other[0] + shift, other[1] + shift)} once shifted by "
                   f"{shift / NS:+.3f} s)" if shift else "")
        raise InputError(
            f"{other_name} spans {span_text(*other)}{shifted} and {ref_name} spans "
            f"{span_text(*ref)}: they do not overlap in time (times are used as given, in one "
            f"clock); state the offset with {offset_option} S (added to the times of "
            f"{other_name}) or line up the starts with {align_option}")
    return Alignment(mode, float(offset_s), int(shift), int(lo), int(hi))
