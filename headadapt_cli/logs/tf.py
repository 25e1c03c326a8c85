"""A transform tree from ``/tf_static`` and ``/tf``, looked up at many times at once.

Edges ``T_parent_child`` are static (the latest one wins) or dynamic (time series, interpolated
with lerp/slerp and held at the ends). Memory stays bounded: a dynamic edge keeps its history
only once it is on the chain of a frame someone asked for (:meth:`TfTree.require`); until then
only its latest sample is kept, so a tree with many moving links costs nothing per sample.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.errors import InputError
from headadapt_cli.geometry import IDENTITY_POSE, normalize_poses, pose_mul, resample_poses
from headadapt_cli.logs.series import Rows


class TfTree:
    """Frames and the edges between them; ``lookup(root, frame, t_ns)`` composes a chain."""

    def __init__(self) -> None:
        self.parent: dict[str, str] = {}
        self.static: dict[str, NDArray[np.float64]] = {}
        self.dynamic: dict[str, Rows] = {}
        self.required: set[str] = set()
        self.fixed: set[str] = set()
        self._kept: set[str] = set()

    def fix(self, parent: str, child: str, T_parent_child: list[float]) -> None:
        """A static edge that the log's transforms do not replace (a calibration file)."""
        self.add(parent, child, 0, T_parent_child, static=True)
        self.fixed.add(child)

    def require(self, frame: str) -> None:
        """Keep the history of every dynamic edge between ``frame`` and the root from now on."""
        self.required.add(frame)
        self._update_kept()

    def _update_kept(self) -> None:
        kept = set()
        for frame in self.required:
            seen = set()
            while frame in self.parent and frame not in seen:
                seen.add(frame)
                kept.add(frame)
                frame = self.parent[frame]
        self._kept = kept

    def add(self, parent: str, child: str, t_ns: int, T_parent_child: list[float],
            static: bool) -> None:
        """One transform of a TFMessage."""
        if child in self.fixed:
            return
        new_edge = self.parent.get(child) != parent
        self.parent[child] = parent
        if static:
            self.static[child] = np.asarray(T_parent_child, dtype=float)
            self.dynamic.pop(child, None)
        else:
            rows = self.dynamic.get(child)
            if rows is None or new_edge:
                rows = self.dynamic[child] = Rows(7)
            elif child not in self._kept and len(rows) > 0:
                rows.clear()
            rows.append(t_ns, T_parent_child)
        if new_edge and self.required:
            self._update_kept()

    def frames(self) -> list[str]:
        return sorted(set(self.parent) | set(self.parent.values()))

    def chain(self, root: str, frame: str) -> list[str]:
        """Frames from ``frame`` up to (not including) ``root``; error if not connected."""
        out = []
        seen = set()
        while frame != root:
            if frame in seen or frame not in self.parent:
                raise InputError(f"frame {frame!r} is not connected to {root!r} by /tf_static "
                                 f"or /tf (frames: {', '.join(self.frames()) or 'none'}); give "
                                 "--extrinsics FILE")
            seen.add(frame)
            out.append(frame)
            frame = self.parent[frame]
        return out

    def lookup(self, root: str, frame: str, t_ns: NDArray[np.int64]) -> NDArray[np.float64]:
        """``T_root_frame`` (N, 7) at times ``t_ns`` (N,) [ns]."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        T = np.repeat(IDENTITY_POSE[None], len(t_ns), axis=0)
        for child in self.chain(root, frame):  # compose from the frame upwards
            T = pose_mul(self._edge(child, t_ns), T)
        return T

    def _edge(self, child: str, t_ns: NDArray[np.int64]) -> NDArray[np.float64]:
        if child in self.static:
            T, _ = normalize_poses(self.static[child])
            return np.broadcast_to(T, (len(t_ns), 7))
        rows = self.dynamic[child]
        t_src, T_src = rows.arrays()
        order = np.argsort(t_src, kind="stable")
        t_src, T_src = t_src[order], T_src[order]
        T_src, _ = normalize_poses(T_src)
        ok = np.isfinite(T_src).all(axis=1)
        if not ok.any():
            raise InputError(f"tf edge {self.parent[child]!r} -> {child!r} has no valid "
                             "transform")
        t_src, T_src = t_src[ok], T_src[ok]
        keep = np.ones(len(t_src), dtype=bool)
        keep[:-1] = np.diff(t_src) > 0
        base = t_src[0]
        return resample_poses((t_src[keep] - base) * 1e-9, T_src[keep], (t_ns - base) * 1e-9)
