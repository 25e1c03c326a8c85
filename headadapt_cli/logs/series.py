"""Time series gathered from a log: growable row buffers and their cleaning.

Readers hand out messages in log-time order; the samples' own stamps may be out of order or
repeated. :func:`clean` sorts by stamp and drops exact duplicates, and says how many of each.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


class Rows:
    """Rows ``(t_ns, values[k])`` appended one at a time: gathered in lists (an append costs a
    fraction of a numpy row write) and moved into numpy blocks every ``BLOCK`` rows, so memory
    stays that of the arrays."""

    BLOCK = 1024

    def __init__(self, width: int) -> None:
        self.width = width
        self._t: list[int] = []
        self._v: list[ArrayLike] = []
        self._blocks: list[tuple[NDArray[np.int64], NDArray[np.float64]]] = []
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def append(self, t_ns: int, values: ArrayLike) -> None:
        self._t.append(t_ns)
        self._v.append(values)
        self._n += 1
        if len(self._t) >= self.BLOCK:
            self._flush()

    def extend(self, t_ns: NDArray[np.int64], values: NDArray[np.float64]) -> None:
        """Rows already in arrays: stamps (N,) and values (N, k)."""
        self._flush()
        self._blocks.append((np.asarray(t_ns, dtype=np.int64),
                             np.asarray(values, dtype=np.float64).reshape(len(t_ns), self.width)))
        self._n += len(t_ns)

    def _flush(self) -> None:
        if self._t:
            t = np.array(self._t, dtype=np.int64)
            self._blocks.append((t, np.array(self._v, dtype=np.float64).reshape(len(t),
                                                                               self.width)))
            self._t, self._v = [], []

    def clear(self) -> None:
        self._t, self._v, self._blocks, self._n = [], [], [], 0

    def arrays(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Copies of the stamps (N,) [ns] and values (N, k)."""
        self._flush()
        if not self._blocks:
            return np.empty(0, dtype=np.int64), np.empty((0, self.width), dtype=np.float64)
        if len(self._blocks) > 1:
            self._blocks = [(np.concatenate([t for t, _ in self._blocks]),
                             np.concatenate([v for _, v in self._blocks]))]
        t, v = self._blocks[0]
        return t.copy(), v.copy()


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
