"""Demonstration set -> phase-aligned index, and the eq. 2 queries on it.

Demonstrations of different lengths are aligned by phase ``s = (t − t0) / duration`` in [0, 1]
and resampled on one phase grid of ``P`` points (P = the longest demonstration's sample count).

Index file, schema ``headadapt.index/2``: a NumPy ``.npz`` with the arrays of :class:`DemoIndex`
and a ``meta`` JSON string (schema, names, arm, tasks, sources, parameters, the ``robot`` — name,
URDF file name, SHA-256 of its text, arms and joints — and a SHA-256 of the arrays and of the rest
of ``meta``, so a damaged file is refused rather than half-read). An index is used only with the
robot and URDF it was built with; one of schema ``headadapt.index/1`` (no robot) is Baxter's.
Reading also checks every value: shapes against the names, finite poses within the workspace,
β and k in their ranges, so a file edited with its checksum recomputed is refused too.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import EllipsisType

import numpy as np

from headadapt_cli.atomic import OutputKind, npz_meta, schema_prefix
from headadapt_cli.errors import InputError, SchemaError, UsageError
from headadapt_cli.geometry import head_distance, pose_interp, resample_poses
from headadapt_cli.model import Demonstration
from headadapt_cli.ranges import WORKSPACE_M, fmt_value
from headadapt_cli.robot import RobotChoice, RobotSpec, baxter_robot, robot_of_record, v1_robot

INDEX_SCHEMA = "headadapt.index/2"
#: the first version: Baxter's, no robot entry (still read)
INDEX_SCHEMA_V1 = "headadapt.index/1"
_ARRAYS = ("phase", "duration_s", "T_base_head", "T_base_ee", "q_rad", "gripper_pct")
_META_KEYS = ("schema", "names", "tasks", "sources", "arm", "beta_m_per_rad", "knn_k")
#: quaternions of an index are unit to within this (they are normalised when it is built)
UNIT_QUAT_TOL = 1e-3


@dataclass(frozen=True)
class DemoIndex:
    """N demonstrations by arm ``arm`` of ``robot`` on a phase grid of P points (frames: the
    robot's base; units m, rad, s, %).

    ``T_base_head``, ``T_base_ee`` (N, P, 7); ``q_rad`` (N, P, J) every arm's joints in
    ``robot.all_joint_names`` order (Baxter: 14); ``gripper_pct`` (N, P, A) one per arm;
    ``duration_s`` (N,); ``phase`` (P,) from 0 to 1.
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
    robot: RobotSpec = dataclasses.field(default_factory=baxter_robot)

    @property
    def n_demos(self) -> int:
        return len(self.names)

    @property
    def q_arm_rad(self) -> np.ndarray:
        """(N, P, n) joints of the demonstrating arm."""
        return self.q_rad[..., self.robot.arm_slice(self.arm)]

    def _bracket(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.clip(np.asarray(s, dtype=float), 0.0, 1.0) * (len(self.phase) - 1)
        i = np.minimum(x.astype(int), len(self.phase) - 2)
        return i, x - i

    def heads_at_phase(self, s: np.ndarray) -> np.ndarray:
        """Every demonstration's ``T_base_head`` (N, M, 7) at phases ``s`` (M,) (lerp/slerp)."""
        i, u = self._bracket(s)
        return pose_interp(self.T_base_head[:, i], self.T_base_head[:, i + 1], u)

    def at_phase(self, s: np.ndarray, ids: np.ndarray, heads_at_s: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Demonstrations ``ids`` (M, k) at phases ``s`` (M,): heads and ee (M, k, 7), q
        (M, k, J), gripper (M, k, A). Poses are lerped/slerped between grid points; the heads
        are taken from ``heads_at_s`` (N, M, 7), :meth:`heads_at_phase` of ``s``, if given."""
        i, u = self._bracket(s)
        i0, i1, uu = i[:, None], i[:, None] + 1, u[:, None]
        if heads_at_s is None:
            head = pose_interp(self.T_base_head[ids, i0], self.T_base_head[ids, i1], uu)
        else:
            head = heads_at_s[ids, np.arange(len(i))[:, None]]
        ee = pose_interp(self.T_base_ee[ids, i0], self.T_base_ee[ids, i1], uu)
        q = (1 - uu[..., None]) * self.q_rad[ids, i0] + uu[..., None] * self.q_rad[ids, i1]
        g = ((1 - uu[..., None]) * self.gripper_pct[ids, i0]
             + uu[..., None] * self.gripper_pct[ids, i1])
        return head, ee, q, g


def build_index(demos: Sequence[Demonstration], beta_m_per_rad: float = 0.1,
                knn_k: int = 1, n_phase: int | None = None) -> DemoIndex:
    """Align ``demos`` by phase; all must be of one arm and have valid poses."""
    from headadapt_cli.tasks import PARAM_RANGES

    if not demos:
        raise InputError("no demonstrations to index")
    for name, value in (("beta_m_per_rad", beta_m_per_rad), ("knn_k", knn_k)):
        option, accepted = PARAM_RANGES[name]
        problem = accepted.problem(value)
        if problem is not None:
            raise UsageError(f"{option} {fmt_value(value)}: {problem}")
    seen: dict[str, Demonstration] = {}
    for d in demos:
        if d.name in seen:
            raise InputError(f"demonstration id {d.name!r} is given twice (from "
                             f"{seen[d.name].source} and {d.source}): ids must be unique; "
                             "rename one or index the sets separately")
        seen[d.name] = d
    robot = demos[0].robot
    other = next((d for d in demos if d.robot.record() != robot.record()), None)
    if other is not None:
        raise InputError(f"demonstrations of two robots ({robot.name}, {other.robot.name} in "
                         f"{other.source}): index each robot's demonstrations separately")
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
        beta_m_per_rad=float(beta_m_per_rad), knn_k=int(knn_k), robot=robot)


def _digest(arrays: dict[str, np.ndarray], meta: dict) -> str:
    """SHA-256 of the arrays (dtype, shape, bytes) and of ``meta`` without its checksum."""
    h = hashlib.sha256()
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    core = {k: v for k, v in meta.items() if k != "sha256"}
    h.update(json.dumps(core, sort_keys=True, separators=(",", ":")).encode())
    return h.hexdigest()


def _is_index(path: Path) -> str | None:
    """None if ``path`` is an index headadapt wrote, else why not."""
    meta = npz_meta(path) or {}
    if not str(meta.get("schema", "")).startswith(schema_prefix(INDEX_SCHEMA)):
        return f"not an .npz whose meta has schema {INDEX_SCHEMA!r}"
    return None


#: the index as an output: replaced by ``--force`` only when headadapt wrote it
INDEX = OutputKind("an index", recognise=_is_index)


def write_index(path: str | Path, index: DemoIndex) -> None:
    """Write ``index`` atomically (schema ``headadapt.index/2``)."""
    from headadapt_cli.atomic import atomic_file

    arrays = {name: np.asarray(getattr(index, name)) for name in _ARRAYS}
    meta = {"schema": INDEX_SCHEMA, "names": list(index.names), "tasks": list(index.tasks),
            "sources": list(index.sources), "arm": index.arm,
            "beta_m_per_rad": float(index.beta_m_per_rad), "knn_k": int(index.knn_k),
            "robot": index.robot.record()}
    meta["sha256"] = _digest(arrays, json.loads(json.dumps(meta)))
    with atomic_file(path, kind=INDEX) as tmp, open(tmp, "wb") as f:
        # numpy's stub matches **arrays against allow_pickle: bool as well
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)  # type: ignore[arg-type]


def read_index(path: str | Path, robot: RobotSpec | RobotChoice | None = None) -> DemoIndex:
    """Read an index; refuse another schema version, a damaged file, or values out of range
    (:func:`check_index_values`), each as a one-line SchemaError naming the file. ``robot``: the
    robot the command line names (``None``: the one the index records, a preset); an index built
    for another robot or URDF is refused (:func:`~headadapt_cli.robot.robot_of_record`)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such index file", path=path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if not isinstance(meta, dict):
                raise SchemaError("index meta is not a JSON object; rebuild it with "
                                  "`headadapt index`", path=path)
            if meta.get("schema") not in (INDEX_SCHEMA, INDEX_SCHEMA_V1):
                raise SchemaError(f"index schema is {meta.get('schema')!r}, expected "
                                  f"{INDEX_SCHEMA!r}; rebuild it with `headadapt index`",
                                  path=path)
            arrays = {name: z[name] for name in _ARRAYS}
    except SchemaError:
        raise
    except Exception as err:  # zipfile, zlib, KeyError, ValueError: all mean "damaged"
        raise SchemaError(f"not a readable headadapt index ({type(err).__name__}: {err})",
                          path=path) from err
    if meta.get("sha256") != _digest(arrays, meta):
        raise SchemaError("checksum mismatch (damaged or edited file, or written by an older "
                          "headadapt): rebuild with `headadapt index`", path=path)
    if meta["schema"] == INDEX_SCHEMA_V1:
        spec = v1_robot(robot, path)
    else:
        record = meta.get("robot")
        if not isinstance(record, dict):
            raise SchemaError("index meta lacks its robot entry; rebuild it with "
                              "`headadapt index`", path=path)
        spec = robot_of_record(record, robot, path)
    check_index_values(meta, arrays, path, spec)
    return DemoIndex(names=tuple(meta["names"]), tasks=tuple(meta["tasks"]),
                     sources=tuple(meta["sources"]), arm=meta["arm"],
                     beta_m_per_rad=float(meta["beta_m_per_rad"]), knn_k=int(meta["knn_k"]),
                     robot=spec, **{k: np.asarray(v, dtype=float) for k, v in arrays.items()})


def check_index_values(meta: dict, arrays: dict[str, np.ndarray], path: str | Path,
                       robot: RobotSpec | None = None) -> None:
    """Refuse an index whose meta or arrays do not fit together (and with ``robot``, default
    Baxter) or hold values out of range: one SchemaError naming the file, the entry, the value
    and what was expected."""
    robot = baxter_robot() if robot is None else robot
    from headadapt_cli.tasks import PARAM_RANGES

    def bad(message: str) -> SchemaError:
        return SchemaError(f"{message}; rebuild it with `headadapt index`", path=path)

    missing = [k for k in _META_KEYS if k not in meta]
    if missing:
        raise bad(f"index meta lacks {', '.join(missing)}")
    for key in ("names", "tasks", "sources"):
        v = meta[key]
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise bad(f"meta {key} is not a list of strings")
    N = len(meta["names"])
    if N < 1:
        raise bad("index has no demonstration names")
    if len(set(meta["names"])) != N:
        raise bad("meta names are not unique")
    for key in ("tasks", "sources"):
        if len(meta[key]) != N:
            raise bad(f"meta {key} has {len(meta[key])} entries for {N} demonstration names")
    if meta["arm"] not in robot.arm_names:
        raise bad(f"meta arm = {meta['arm']!r}: must be one of {', '.join(robot.arm_names)}")
    for key, field in (("beta_m_per_rad", "beta_m_per_rad"), ("knn_k", "knn_k")):
        problem = PARAM_RANGES[field][1].problem(meta[key])
        if problem is None and key == "knn_k" and meta[key] > N:
            problem = f"must be at most the {N} demonstrations"
        if problem is not None:
            short = "β" if key == "beta_m_per_rad" else "k"
            raise bad(f"index {short} = {fmt_value(meta[key])}: {problem}")
    P = int(np.shape(arrays["phase"])[0]) if np.ndim(arrays["phase"]) == 1 else -1
    shapes = {"phase": (P,), "duration_s": (N,), "T_base_head": (N, P, 7),
              "T_base_ee": (N, P, 7), "q_rad": (N, P, len(robot.all_joint_names)),
              "gripper_pct": (N, P, len(robot.arms))}
    for name, shape in shapes.items():
        a = arrays[name]
        if not np.issubdtype(a.dtype, np.floating) or a.shape != shape or P < 2:
            raise bad(f"array {name} is {a.dtype} {a.shape}, expected float "
                      f"{(*shape[:-1], 'P ≥ 2') if name == 'phase' else shape} "
                      f"for {N} demonstration names")
    phase = arrays["phase"]
    if (not np.isfinite(phase).all() or np.any(np.diff(phase) <= 0)
            or abs(phase[0]) > 1e-9 or abs(phase[-1] - 1.0) > 1e-9):
        raise bad("array phase is not increasing from 0 to 1")
    dur = arrays["duration_s"]
    if not (np.isfinite(dur) & (dur > 0)).all():
        i = int(np.flatnonzero(~(np.isfinite(dur) & (dur > 0)))[0])
        raise bad(f"duration_s[{i}] = {dur[i]:g}: must be finite and positive")
    active = robot.arm_slice(meta["arm"])
    checks: tuple[tuple[str, _Columns], ...] = (
        ("T_base_head", np.s_[...]), ("T_base_ee", np.s_[...]), ("q_rad", np.s_[..., active]))
    for name, cols in checks:
        a = arrays[name]
        _first_bad(name, ~np.isfinite(a) & _mask(a, cols), a, "must be finite", bad)
    # what may be NaN (an idle arm or a gripper not recorded) must not be infinite
    for name in ("q_rad", "gripper_pct"):
        _first_bad(name, np.isinf(arrays[name]), arrays[name], "must be finite or NaN", bad)
    for name in ("T_base_head", "T_base_ee"):
        a = arrays[name]
        dist = np.hypot(np.hypot(a[..., 0], a[..., 1]), a[..., 2])
        far = dist > WORKSPACE_M
        if far.any():
            i, j = np.argwhere(far)[0]
            raise bad(f"{name}[{i}, {j}] is {dist[i, j]:.3g} m from the base, beyond "
                      f"{WORKSPACE_M:g} m")
        n = np.linalg.norm(a[..., 3:], axis=-1)
        off = np.abs(n - 1.0) > UNIT_QUAT_TOL
        if off.any():
            i, j = np.argwhere(off)[0]
            raise bad(f"{name}[{i}, {j}] has a quaternion of norm {n[i, j]:.6g}, expected 1")


#: An index of the columns of an array that are checked (all of them, or a slice of the last axis).
_Columns = EllipsisType | tuple[EllipsisType, slice]


def _mask(a: np.ndarray, cols: _Columns) -> np.ndarray:
    m = np.zeros(a.shape, dtype=bool)
    m[cols] = True
    return m


def _first_bad(name: str, wrong: np.ndarray, a: np.ndarray, expected: str, bad) -> None:
    if wrong.any():
        where = tuple(int(x) for x in np.argwhere(wrong)[0])
        raise bad(f"{name}[{', '.join(map(str, where))}] = {a[where]}: {expected}")


@dataclass(frozen=True)
class Selection:
    """The k nearest demonstrations per step: indices and weights (M, k), weights summing to 1;
    the eq. 2 distances (N, M) [m]."""

    ids: np.ndarray
    weights: np.ndarray
    distances_m: np.ndarray


def select(T_base_head_demos: np.ndarray, T_base_head_now: np.ndarray, beta_m_per_rad: float,
           knn_k: int = 1, current: int | None = None, hysteresis_m: float = 0.0) -> Selection:
    """Eq. 2 KNN over the demonstrations' head poses (N, M, 7) for M successive steps.

    ``T_base_head_now`` (M, 7). ``k = 1``: the nearest, except that the current choice (``current``
    before the first step, then the previous step's) is kept unless another is nearer by more
    than ``hysteresis_m``. ``k > 1``: the k nearest with weights ∝ 1/(d + 1 mm).
    """
    d = head_distance(T_base_head_demos, T_base_head_now[None], beta_m_per_rad)  # (N, M)
    M = d.shape[1]
    if knn_k == 1:
        best = np.argmin(d, axis=0)
        if current is not None or hysteresis_m > 0:
            # sequential (each step's choice is the next one's current): on Python floats
            rows, chosen = d.T.tolist(), best.tolist()
            for m in range(M):
                if current is not None and rows[m][current] <= rows[m][chosen[m]] + hysteresis_m:
                    chosen[m] = current
                current = chosen[m]
            best = np.array(chosen, dtype=best.dtype)
        return Selection(best[:, None], np.ones((M, 1)), d)
    ids = np.argsort(d, axis=0, kind="stable")[:knn_k].T                        # (M, k)
    w = 1.0 / (np.take_along_axis(d.T, ids, axis=1) + 1e-3)
    return Selection(ids, w / w.sum(axis=1, keepdims=True), d)
