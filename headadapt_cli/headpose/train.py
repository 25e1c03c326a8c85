"""Growing the regression forest (Fanelli et al., IJCV 2013) from labelled patches.

Each node tries ``n_features`` random rectangle pairs with ``n_thresholds`` thresholds each and
keeps the test that minimises the children's uncertainty

``U = Σ_c n_c·H_class(c) + w(d)·Σ_c n_head,c·H_reg(c)``, with
``w(d) = reg_weight·(1 − exp(−d/reg_depth))``,

where ``H_class`` is the entropy of head / not head, ``H_reg`` the differential entropy of a
diagonal Gaussian fitted to the head patches' offsets [m] and rotation vectors [rad]
(``½ Σ log(σ² + floor²)``), and ``d`` the node's depth: classification decides near the root,
regression deeper down. A node becomes a leaf at ``max_depth``, below ``2·min_leaf`` patches or
without head patches. Large nodes score the candidates on a random subset of ``n_eval`` patches.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.headpose.features import UNITS
from headadapt_cli.headpose.forest import Forest

#: Floors [m], [rad] of the standard deviations in the regression entropy.
OFFSET_FLOOR_M = 0.004
ROT_FLOOR_RAD = 0.015


@dataclass(frozen=True)
class TrainParams:
    """Forest hyper-parameters (see the module docstring)."""

    n_trees: int = 10
    max_depth: int = 20
    min_leaf: int = 10
    n_features: int = 200
    n_thresholds: int = 8
    n_eval: int = 3000
    reg_weight: float = 1.0
    reg_depth: float = 3.0
    frame_fraction: float = 0.7


@dataclass(frozen=True, eq=False)
class TrainingPatches:
    """Labelled patches with their features over a fixed pool of rectangle pairs.

    ``pool`` (F, 8) int8 rectangle pairs (patch units); ``X`` (P, F) int16 the feature of every
    pool entry on every patch [mm, rounded]; per patch (P,): ``is_head``, targets ``offset_m``
    (P, 3) [m] and ``rotvec`` (P, 3) [rad] (meaningful where ``is_head``), ``frame``.
    """

    pool: NDArray[np.int8]
    X: NDArray[np.int16]
    is_head: NDArray[np.bool_]
    offset_m: NDArray[np.float32]
    rotvec: NDArray[np.float32]
    frame: NDArray[np.int32]
    info: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.is_head.size)


def random_rects(rng: np.random.Generator, k: int, max_units: int,
                 centre_fraction: float = 0.0) -> NDArray[np.int8]:
    """(k, 8) random rectangle pairs ``x0, x1, y0, y1`` inside the patch (patch units); in a
    fraction ``centre_fraction`` of them the second rectangle is the patch's centre cell."""
    half = UNITS // 2
    size = rng.integers(1, max_units + 1, size=(k, 2, 2))
    lo = rng.integers(0, UNITS - size + 1) - half
    r = np.empty((k, 2, 2, 2), np.int64)
    r[..., 0], r[..., 1] = lo, lo + size
    r[rng.random(k) < centre_fraction, 1] = 0
    return r.reshape(k, 8).astype(np.int8)


def _entropies(stats: NDArray[np.float64], w_reg: float) -> NDArray[np.float64]:
    """Uncertainty ``n·H_class + w·n_head·H_reg`` of child statistics ``(..., 14)``:
    n, n_head, Σx (6), Σx² (6) over the head patches."""
    n, nh = stats[..., 0], stats[..., 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(n > 0, nh / np.maximum(n, 1), 0.0)
        hc = -(np.where(p > 0, p * np.log(np.maximum(p, 1e-300)), 0.0)
               + np.where(p < 1, (1 - p) * np.log(np.maximum(1 - p, 1e-300)), 0.0))
        u = n * hc
        if w_reg > 0:
            m = np.maximum(nh, 1)[..., None]
            var = np.maximum(stats[..., 8:14] / m - (stats[..., 2:8] / m) ** 2, 0.0)
            floor = np.array([OFFSET_FLOOR_M ** 2] * 3 + [ROT_FLOOR_RAD ** 2] * 3)
            hr = 0.5 * np.log(var + floor).sum(-1)
            u = u + w_reg * np.where(nh > 0, nh * hr, 0.0)
    return u


def _node_stats(is_head: NDArray, y: NDArray) -> NDArray[np.float64]:
    """(n, 14) per-patch contributions to the child statistics."""
    h = is_head.astype(np.float64)[:, None]
    yy = y.astype(np.float64) * h
    return np.concatenate([np.ones_like(h), h, yy, yy * y], axis=1)


@dataclass
class _Tree:
    left: list[int] = field(default_factory=list)
    rects: list[NDArray] = field(default_factory=list)
    thr: list[float] = field(default_factory=list)
    leaf: list[tuple] = field(default_factory=list)

    def add(self) -> int:
        self.left.append(-1)
        self.rects.append(np.zeros(8, np.int8))
        self.thr.append(0.0)
        self.leaf.append((0.0, np.zeros(3), np.zeros(3), 0.0, 0.0, 0))
        return len(self.left) - 1


def _leaf_values(tp: TrainingPatches, idx: NDArray) -> tuple:
    h = idx[tp.is_head[idx]]
    if h.size == 0:
        return (0.0, np.zeros(3), np.zeros(3), 0.0, 0.0, int(idx.size))
    off, rv = tp.offset_m[h].astype(float), tp.rotvec[h].astype(float)
    return (h.size / idx.size, off.mean(0), rv.mean(0), float(off.var(0).sum()),
            float(rv.var(0).sum()), int(idx.size))


def grow_tree(tp: TrainingPatches, idx: NDArray[np.intp], rng: np.random.Generator,
              params: TrainParams) -> _Tree:
    """One tree grown breadth-first over patches ``idx`` (children get consecutive ids)."""
    y = np.concatenate([tp.offset_m, tp.rotvec], axis=1)
    tree = _Tree()
    queue = [(tree.add(), np.asarray(idx), 0)]
    head = 0
    while head < len(queue):
        node, ix, depth = queue[head]
        head += 1
        split = None
        nh = int(np.count_nonzero(tp.is_head[ix]))
        if depth < params.max_depth and ix.size >= 2 * params.min_leaf and nh > 0:
            split = _best_split(tp, ix, y, depth, rng, params)
        if split is None:
            tree.leaf[node] = _leaf_values(tp, ix)
            continue
        rects, thr, go_right = split
        left = tree.add()
        tree.add()
        tree.left[node], tree.rects[node], tree.thr[node] = left, rects, thr
        queue.append((left, ix[~go_right], depth + 1))
        queue.append((left + 1, ix[go_right], depth + 1))
    return tree


def _best_split(tp: TrainingPatches, ix: NDArray, y: NDArray, depth: int,
                rng: np.random.Generator, params: TrainParams):
    sub = ix if ix.size <= params.n_eval else np.sort(rng.choice(ix, params.n_eval,
                                                                 replace=False))
    K, T = min(params.n_features, tp.pool.shape[0]), params.n_thresholds
    feats = np.sort(rng.choice(tp.pool.shape[0], K, replace=False))
    V = np.ascontiguousarray(np.take(np.take(tp.X, sub, axis=0), feats, axis=1).T)  # (K, n)
    thr = np.take_along_axis(V, rng.integers(0, sub.size, size=(K, T)), axis=1)
    hs = tp.is_head[sub]
    if not hs.any():
        return None
    ys = y[sub] - y[sub][hs].mean(0)          # centred: sums of squares stay accurate
    S = _node_stats(hs, ys)                                                # (n, 14)
    right = (V[:, None, :] >= thr[:, :, None]).reshape(K * T, -1)
    sr = (right.astype(np.float32) @ S.astype(np.float32)).astype(np.float64)
    sl = S.sum(0)[None, :] - sr
    w_reg = params.reg_weight * (1.0 - np.exp(-depth / params.reg_depth))
    u = _entropies(sl, w_reg) + _entropies(sr, w_reg)
    frac = ix.size / sub.size
    small = (np.minimum(sl[:, 0], sr[:, 0]) * frac) < params.min_leaf
    u[small] = np.inf
    best = int(np.argmin(u))
    if not np.isfinite(u[best]):
        return None
    k, t = divmod(best, T)
    th = int(thr[k, t])
    v = V[k] if sub is ix else tp.X[ix, feats[k]]
    go_right = v >= th
    if go_right.all() or not go_right.any():
        return None
    # the test runs on float features at inference: x ≥ th − 0.5 matches the rounded x ≥ th
    return tp.pool[feats[k]], th - 0.5, go_right


def train_forest(tp: TrainingPatches, params: TrainParams, seed: int,
                 progress: Callable[[int, int], None] | None = None) -> Forest:
    """A forest of ``params.n_trees`` trees, each over the patches of a random
    ``frame_fraction`` of the frames; deterministic for ``seed``."""
    frames = np.unique(tp.frame)
    trees = []
    for t in range(params.n_trees):
        rng = np.random.default_rng([int(seed), t])
        pick = rng.random(frames.size) < params.frame_fraction
        idx = np.flatnonzero(np.isin(tp.frame, frames[pick]))
        trees.append(grow_tree(tp, idx, rng, params))
        if progress is not None:
            progress(t + 1, params.n_trees)
    return _assemble(trees)


def _assemble(trees: list[_Tree]) -> Forest:
    sizes = [len(t.left) for t in trees]
    offs = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int32)
    left = np.concatenate([np.where(np.array(t.left) >= 0, np.array(t.left) + o, -1)
                           for t, o in zip(trees, offs, strict=True)]).astype(np.int32)
    leaf = [v for t in trees for v in t.leaf]
    return Forest(
        roots=offs,
        left=left,
        rects=np.concatenate([np.stack(t.rects) for t in trees]).astype(np.int8),
        thr=np.concatenate([np.array(t.thr, np.float32) for t in trees]),
        p_head=np.array([v[0] for v in leaf], np.float32),
        offset_m=np.array([v[1] for v in leaf], np.float32).reshape(-1, 3),
        rotvec=np.array([v[2] for v in leaf], np.float32).reshape(-1, 3),
        var_offset_m2=np.array([v[3] for v in leaf], np.float32),
        var_rot_rad2=np.array([v[4] for v in leaf], np.float32),
        n_samples=np.array([v[5] for v in leaf], np.int32),
    )
