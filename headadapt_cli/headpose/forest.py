"""The regression forest: node arrays and vectorised evaluation of many patches at once.

All trees live in one set of node arrays. An internal node ``i`` holds a binary test (two
rectangles ``rects[i]`` in patch units and a threshold ``thr[i]`` [mm]: go right when
``mean(R1) − mean(R2) ≥ thr``); its children are ``left[i]`` and ``left[i] + 1``. A leaf has
``left[i] = −1`` and keeps what its training patches agreed on: the fraction of head patches
``p_head``, the mean offset to the head centre in the patch's line-of-sight frame ``offset_m``
(3,) [m], the mean head rotation relative to the line-of-sight frontal ``rotvec`` (3,) [rad]
(:mod:`headadapt_cli.headpose.frames`), and the spreads ``var_offset_m2`` / ``var_rot_rad2``
(traces of the covariances) of the head patches.

Evaluation walks all (patch, tree) pairs down level by level with numpy fancy indexing (one
gather of a (10, N) node table per level), dropping the pairs that have reached a leaf.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.headpose.features import RECT_ROWS, RangeImage, rect_feature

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

    def __post_init__(self) -> None:
        # one (10, N) float32 table per node: rectangle rows, threshold, left child (exact)
        table = np.empty((10, self.left.size), np.float32)
        table[:8] = self.rects.T[RECT_ROWS]
        table[8] = self.thr
        table[9] = self.left
        object.__setattr__(self, "_table", table)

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
        roots = self.roots if trees is None else self.roots[np.asarray(trees)]
        P, T = uc.size, roots.size
        out = np.empty(P * T, np.int32)
        node = np.tile(roots, P).astype(np.intp)
        slot = np.arange(P * T, dtype=np.intp)
        pid = np.repeat(np.arange(P, dtype=np.intp), T)
        a_uc, a_vc, a_unit = uc[pid], vc[pid], unit[pid]
        row, W, H = ri.width + 1, ri.width, ri.height
        table, left = self._table, self.left
        internal = left[node] >= 0
        while True:
            if not internal.all():               # pairs at a leaf leave the active set
                done = ~internal
                out[slot[done]] = node[done]
                node, slot = node[internal], slot[internal]
                a_uc, a_vc, a_unit = a_uc[internal], a_vc[internal], a_unit[internal]
            if node.size == 0:
                break
            t = np.take(table, node, axis=1)
            f = rect_feature(ri.ii, row, W, H, a_uc, a_vc, a_unit, t[:8])
            nxt = t[9] + (f >= t[8])
            node = nxt.astype(np.intp)
            internal = np.take(left, node) >= 0
        return out.reshape(P, T)
