"""Demonstration set -> phase-aligned index, and the eq. 2 queries on it.

Demonstrations of different lengths are aligned by phase ``s = (t − t0) / duration`` in [0, 1]
and resampled on one phase grid of ``P`` points (P = the longest demonstration's sample count).

Index file, schema ``headadapt.index/1``: a NumPy ``.npz`` with the arrays of :class:`DemoIndex`
and a ``meta`` JSON string (schema, names, arm, tasks, sources, parameters and a SHA-256 of the
arrays, so a damaged file is refused rather than half-read).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from headadapt_cli.errors import InputError, SchemaError, UsageError
from headadapt_cli.geometry import head_distance, pose_interp, resample_poses
from headadapt_cli.model import Demonstration, arm_slice

INDEX_SCHEMA = "headadapt.index/1"
_ARRAYS = ("phase", "duration_s", "T_base_head", "T_base_ee", "q_rad", "gripper_pct")


@dataclass(frozen=True)
class DemoIndex:
    """N demonstrations on a phase grid of P points (frames: ``base``; units m, rad, s, %).

    ``T_base_head``, ``T_base_ee`` (N, P, 7); ``q_rad`` (N, P, 14) both arms; ``gripper_pct``
    (N, P, 2); ``duration_s`` (N,); ``phase`` (P,) from 0 to 1.
    """

    names: tuple[str, ...]
    tasks: tuple[str, ...]
    sources: tuple[str, ...]
    arm: str
    phase: np.ndarray
    duration_s: np.ndarray
    T_base_head: np.ndarray
    T_base_ee: np.ndarray
    q_rad: np.ndarray
    gripper_pct: np.ndarray
    beta_m_per_rad: float
    knn_k: int

    @property
    def n_demos(self) -> int:
        return len(self.names)

    @property
    def q_arm_rad(self) -> np.ndarray:
        """(N, P, 7) joints of the demonstrating arm."""
        return self.q_rad[..., arm_slice(self.arm)]

    def _bracket(self, s: float) -> tuple[int, float]:
        x = float(np.clip(s, 0.0, 1.0)) * (len(self.phase) - 1)
        i = min(int(x), len(self.phase) - 2)
        return i, x - i

    def heads_at_phase(self, s: float) -> np.ndarray:
        """Every demonstration's ``T_base_head`` (N, 7) at phase ``s`` (lerp/slerp)."""
        i, u = self._bracket(s)
        return pose_interp(self.T_base_head[:, i], self.T_base_head[:, i + 1], u)

    def at_phase(self, s: float, ids: np.ndarray | slice = slice(None)
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Demonstrations ``ids`` at phase ``s``: heads (n,7), ee (n,7), q (n,14), gripper (n,2).

        Between grid points poses are lerped/slerped, joints and gripper lerped.
        """
        i, u = self._bracket(s)
        head = pose_interp(self.T_base_head[ids, i], self.T_base_head[ids, i + 1], u)
        ee = pose_interp(self.T_base_ee[ids, i], self.T_base_ee[ids, i + 1], u)
        q = (1 - u) * self.q_rad[ids, i] + u * self.q_rad[ids, i + 1]
        g = (1 - u) * self.gripper_pct[ids, i] + u * self.gripper_pct[ids, i + 1]
        return head, ee, q, g


def build_index(demos: Sequence[Demonstration], beta_m_per_rad: float = 0.1,
                knn_k: int = 1, n_phase: int | None = None) -> DemoIndex:
    """Align ``demos`` by phase; all must be of one arm and have valid poses."""
    if not demos:
        raise InputError("no demonstrations to index")
    arms = sorted({d.arm for d in demos})
    if len(arms) > 1:
        raise UsageError(f"demonstrations use both arms ({', '.join(arms)}); index each arm's "
                         "demonstrations separately")
    if knn_k < 1 or knn_k > len(demos):
        raise UsageError(f"--k must be between 1 and the number of demonstrations "
                         f"({len(demos)}), not {knn_k}")
    for d in demos:
        for name in ("T_base_head", "T_base_ee"):
            if not np.isfinite(getattr(d, name)).all():
                raise InputError(f"demonstration {d.name!r} has missing {name} samples",
                                 path=d.source)
        if not np.isfinite(d.q_arm_rad).all():
            raise InputError(f"demonstration {d.name!r} has missing {d.arm}-arm joints",
                             path=d.source)
    P = n_phase or max(len(d.t_s) for d in demos)
    phase = np.linspace(0.0, 1.0, P)
    heads, ees, qs, gs = [], [], [], []
    for d in demos:
        s_demo = (d.t_s - d.t_s[0]) / d.duration_s
        heads.append(resample_poses(s_demo, d.T_base_head, phase))
        ees.append(resample_poses(s_demo, d.T_base_ee, phase))
        qs.append(np.column_stack([np.interp(phase, s_demo, c) for c in d.q_rad.T]))
        gs.append(np.column_stack([np.interp(phase, s_demo, c) for c in d.gripper_pct.T]))
    return DemoIndex(
        names=tuple(d.name for d in demos), tasks=tuple(d.task for d in demos),
        sources=tuple(d.source for d in demos), arm=arms[0], phase=phase,
        duration_s=np.array([d.duration_s for d in demos]), T_base_head=np.stack(heads),
        T_base_ee=np.stack(ees), q_rad=np.stack(qs), gripper_pct=np.stack(gs),
        beta_m_per_rad=float(beta_m_per_rad), knn_k=int(knn_k))


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in _ARRAYS:
        h.update(np.ascontiguousarray(arrays[name]).tobytes())
    return h.hexdigest()


def write_index(path: str | Path, index: DemoIndex) -> None:
    """Write ``index`` atomically (schema ``headadapt.index/1``)."""
    from headadapt_cli.atomic import atomic_file

    arrays = {name: np.asarray(getattr(index, name)) for name in _ARRAYS}
    meta = {"schema": INDEX_SCHEMA, "names": index.names, "tasks": index.tasks,
            "sources": index.sources, "arm": index.arm, "beta_m_per_rad": index.beta_m_per_rad,
            "knn_k": index.knn_k, "sha256": _digest(arrays)}
    with atomic_file(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)


def read_index(path: str | Path) -> DemoIndex:
    """Read an index; refuse another schema version or a damaged file."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such index file", path=path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("schema") != INDEX_SCHEMA:
                raise SchemaError(f"index schema is {meta.get('schema')!r}, expected "
                                  f"{INDEX_SCHEMA!r}; rebuild it with `headadapt index`",
                                  path=path)
            arrays = {name: z[name] for name in _ARRAYS}
    except SchemaError:
        raise
    except Exception as err:  # zipfile, zlib, KeyError, ValueError: all mean "damaged"
        raise SchemaError(f"not a readable headadapt index ({type(err).__name__}: {err})",
                          path=path) from err
    if meta.get("sha256") != _digest(arrays):
        raise SchemaError("index content does not match its checksum (damaged file)", path=path)
    return DemoIndex(names=tuple(meta["names"]), tasks=tuple(meta["tasks"]),
                     sources=tuple(meta["sources"]), arm=meta["arm"],
                     beta_m_per_rad=float(meta["beta_m_per_rad"]), knn_k=int(meta["knn_k"]),
                     **arrays)


@dataclass(frozen=True)
class Selection:
    """The k nearest demonstrations at one step: indices, weights (sum 1), eq. 2 distances [m]."""

    ids: np.ndarray
    weights: np.ndarray
    distances_m: np.ndarray


def select(T_base_head_demos: np.ndarray, T_base_head_now: np.ndarray, beta_m_per_rad: float,
           knn_k: int = 1, current: int | None = None, hysteresis_m: float = 0.0) -> Selection:
    """Eq. 2 KNN over the demonstrations' head poses (N, 7) at one phase.

    ``k = 1``: the nearest, except that the ``current`` choice is kept unless another is nearer
    by more than ``hysteresis_m``. ``k > 1``: the k nearest with weights ∝ 1/(d + 1 mm).
    """
    d = head_distance(T_base_head_demos, T_base_head_now[None, :], beta_m_per_rad)
    if knn_k == 1:
        best = int(np.argmin(d))
        if current is not None and d[current] <= d[best] + hysteresis_m:
            best = current
        return Selection(np.array([best]), np.ones(1), d)
    ids = np.argsort(d, kind="stable")[:knn_k]
    w = 1.0 / (d[ids] + 1e-3)
    return Selection(ids, w / w.sum(), d)
