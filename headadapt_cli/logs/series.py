"""Time series gathered from a log: growable row buffers and their cleaning.

Readers hand out messages in log-time order; the samples' own stamps may be out of order or
repeated. :func:`clean` sorts by stamp and drops exact duplicates, and says how many of each.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


class Rows:
    """Rows ``(t_ns, values[k])`` appended one at a time into numpy arrays (amortised O(1))."""

    def __init__(self, width: int, capacity: int = 256) -> None:
        self.width = width
        self._t = np.empty(capacity, dtype=np.int64)
        self._v = np.empty((capacity, width), dtype=np.float64)
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def append(self, t_ns: int, values: ArrayLike) -> None:
        if self._n == len(self._t):
            self._t = np.resize(self._t, 2 * len(self._t))
            self._v = np.resize(self._v, (2 * len(self._v), self.width))
        self._t[self._n] = t_ns
        self._v[self._n] = values
        self._n += 1

    def clear(self) -> None:
        self._n = 0

    def arrays(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Copies of the stamps (N,) [ns] and values (N, k)."""
        return self._t[:self._n].copy(), self._v[:self._n].copy()


@dataclass(frozen=True)
class Series:
    """A cleaned stream: stamps ``t_ns`` (N,) increasing, ``values`` (N, k); counts of what
    cleaning did (``out_of_order``, ``duplicates``, ``same_stamp``)."""

    topic: str
    t_ns: NDArray[np.int64]
    values: NDArray[np.float64]
    counts: dict[str, int]

    def __len__(self) -> int:
        return len(self.t_ns)


def clean(topic: str, t_ns: NDArray[np.int64], values: NDArray[np.float64],
          counts: dict[str, int] | None = None) -> Series:
    """Sort by stamp (stable) and drop exact duplicates.

    ``out_of_order``: samples stamped before an earlier-arriving one. ``duplicates``: same stamp
    and same values (NaN equal to NaN), dropped. ``same_stamp``: same stamp, other values; the
    later-arriving sample is kept, so the stamps become strictly increasing.
    """
    counts = dict(counts or {})
    t_ns = np.asarray(t_ns, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64).reshape(len(t_ns), -1)
    if len(t_ns):
        running_max = np.maximum.accumulate(t_ns)
        counts["out_of_order"] = counts.get("out_of_order", 0) + int(
            np.count_nonzero(t_ns[1:] < running_max[:-1]))
    order = np.argsort(t_ns, kind="stable")
    t_ns, values = t_ns[order], values[order]
    same_t = np.zeros(len(t_ns), dtype=bool)
    same_t[:-1] = t_ns[1:] == t_ns[:-1]  # row i has the same stamp as row i + 1
    same_v = np.zeros(len(t_ns), dtype=bool)
    if len(t_ns) > 1:
        a, b = values[:-1], values[1:]
        same_v[:-1] = ((a == b) | (np.isnan(a) & np.isnan(b))).all(axis=1)
    dup = same_t & same_v
    counts["duplicates"] = counts.get("duplicates", 0) + int(np.count_nonzero(dup))
    counts["same_stamp"] = counts.get("same_stamp", 0) + int(np.count_nonzero(same_t & ~same_v))
    keep = ~same_t  # of equal stamps keep the last to arrive
    return Series(topic, t_ns[keep], values[keep], counts)
