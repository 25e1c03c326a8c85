"""The regression forest: node arrays and the evaluation of many patches at once.

All trees live in one set of node arrays. An internal node ``i`` holds a binary test (two
rectangles ``rects[i]`` in patch units and a threshold ``thr[i]`` [mm]: go right when
``mean(R1) − mean(R2) ≥ thr``); its children are ``left[i]`` and ``left[i] + 1``. A leaf has
``left[i] = −1`` and keeps what its training patches agreed on: the fraction of head patches
``p_head``, the mean offset to the head centre in the patch's line-of-sight frame ``offset_m``
(3,) [m], the mean head rotation relative to the line-of-sight frontal ``rotvec`` (3,) [rad]
(:mod:`headadapt_cli.headpose.frames`), and the spreads ``var_offset_m2`` / ``var_rot_rad2``
(traces of the covariances) of the head patches.

Evaluation (:func:`headadapt_cli.headpose.kernels.forest_leaves`, compiled) walks each patch
down all trees, the trees in lockstep, reading one 16-byte record per node (its rectangles,
threshold and left child: one cache line).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.headpose.features import (
    COUNT_SCALE,
    EMPTY_MM,
    INV_COUNT_SCALE,
    RECT_ROWS,
    RangeImage,
)

F32 = NDArray[np.float32]


@dataclass(frozen=True, eq=False)
class Forest:
    """Node arrays of all trees (see the module docstring); ``roots`` (T,) the root of each."""

    roots: NDArray[np.int32]
    left: NDArray[np.int32]
    rects: NDArray[np.int8]
    thr: F32
    p_head: F32
    offset_m: F32
    rotvec: F32
    var_offset_m2: F32
    var_rot_rad2: F32
    n_samples: NDArray[np.int32]
    #: derived in __post_init__: per node one 16-byte record (nodes, 4) int32: its rectangle
    #: rows (8 int8), threshold (float32 bits) and left child, read together
    records: NDArray[np.int32] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        rec = np.zeros((self.left.size, 4), np.int32)
        rec.view(np.int8)[:, :8] = self.rects[:, RECT_ROWS]
        rec.view(np.float32)[:, 2] = self.thr
        rec[:, 3] = self.left
        object.__setattr__(self, "records", rec)

    @property
    def n_trees(self) -> int:
        return int(self.roots.size)

    @property
    def n_nodes(self) -> int:
        return int(self.left.size)

    def depths(self) -> NDArray[np.int32]:
        """(N,) depth of every node (root 0)."""
        d = np.zeros(self.n_nodes, np.int32)
        for i in range(self.n_nodes):      # children always follow their parent
            c = self.left[i]
            if c >= 0:
                d[c] = d[c + 1] = d[i] + 1
        return d

    def apply(self, ri: RangeImage, uc: F32, vc: F32, unit: F32,
              trees: NDArray[np.intp] | None = None) -> NDArray[np.int32]:
        """(P, T') leaf reached by each patch in each tree of ``trees`` (default all).

        ``uc, vc`` (P,) patch centres in cell coordinates, ``unit`` (P,) cells per patch unit.
        """
        from headadapt_cli.headpose.kernels import forest_leaves

        roots = self.roots if trees is None else self.roots[np.asarray(trees)]
        return forest_leaves(ri.ii, ri.width, ri.height, np.ascontiguousarray(uc, np.float32),
                             np.ascontiguousarray(vc, np.float32),
                             np.ascontiguousarray(unit, np.float32),
                             np.ascontiguousarray(roots, np.int32),
                             self.records.view(np.int8), self.records.view(np.float32),
                             self.records, COUNT_SCALE, INV_COUNT_SCALE, float(EMPTY_MM))
