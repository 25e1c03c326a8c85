"""Frozen values that flow between stages, and the demonstration-set file (Parquet).

Units: metres, radians, seconds, gripper position in % (0 closed … 100 open).
Poses are ``(…, 7)`` arrays ``x, y, z, qx, qy, qz, qw`` named ``T_<frame>_<frame>``.

Demonstration-set file, schema ``headadapt.demoset/2``: one row per sample, columns
``demo`` (str id), ``task``, ``source`` (log path), ``arm`` (Baxter's ``left``/``right``, a
single-arm robot's ``arm``), ``t_s`` (seconds from the demonstration's start),
``head_{x,y,z,qx,qy,qz,qw}`` (``T_base_head``), ``ee_{x,y,z,qx,qy,qz,qw}`` (``T_base_ee``, ``ee``
the arm's tool frame, Baxter's ``<arm>_gripper``), the robot's arm joints by name [rad] (Baxter:
``left_s0 … right_w2``; NaN where not recorded) and one gripper column per arm [%] (Baxter's
``left_gripper``, ``right_gripper``; ``gripper``). The schema string is stored in the Parquet
key-value metadata under ``headadapt.schema``, the robot (name, URDF file name, SHA-256 of its
text, arms and joints) under ``headadapt.robot``. Files of schema ``headadapt.demoset/1`` (no
robot entry) are Baxter's.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.atomic import OutputKind, schema_prefix
from headadapt_cli.errors import InputError, SchemaError
from headadapt_cli.ranges import WORKSPACE_M
from headadapt_cli.robot import (
    BAXTER_ARMS,
    BAXTER_JOINT_SUFFIXES,
    RobotChoice,
    RobotSpec,
    baxter_robot,
    robot_of_record,
    v1_robot,
)

DEMOSET_SCHEMA = "headadapt.demoset/2"
#: the first version: Baxter's 14 joints, no robot entry (still read, as Baxter)
DEMOSET_SCHEMA_V1 = "headadapt.demoset/1"
SCHEMA_KEY = b"headadapt.schema"
#: Parquet key-value metadata of the robot (:meth:`RobotSpec.record`, JSON)
ROBOT_KEY = b"headadapt.robot"

# Baxter's names, from its robot description (files of schema version 1 are Baxter's)
ARMS = tuple(a.name for a in BAXTER_ARMS)
ARM_JOINT_SUFFIXES = BAXTER_JOINT_SUFFIXES
ARM_JOINTS = {a.name: a.joint_names for a in BAXTER_ARMS}
ALL_ARM_JOINTS = tuple(j for a in BAXTER_ARMS for j in a.joint_names)
POSE_FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw")
HEAD_COLUMNS = tuple(f"head_{f}" for f in POSE_FIELDS)
EE_COLUMNS = tuple(f"ee_{f}" for f in POSE_FIELDS)
GRIPPER_COLUMNS = tuple(f"{a}_gripper" for a in ARMS)
#: the EndEffectorId written with gripper states (baxter_core_msgs/EndEffectorState)
GRIPPER_ID = 65538

Array = NDArray[np.float64]


#: Baxter's untucked neutral posture of the left arm [rad]; the right arm mirrors s0, e0, w0, w2
NEUTRAL_LEFT_RAD = np.array(BAXTER_ARMS[0].q_neutral_rad)


def neutral_arm_rad(arm: str, robot: RobotSpec | None = None) -> np.ndarray:
    """The neutral posture [rad] of ``robot``'s (default Baxter's) ``arm``, in its joint order."""
    if robot is None:
        return np.array(next(a for a in BAXTER_ARMS if a.name == arm).q_neutral_rad)
    return np.array(robot.arm(arm).q_neutral_rad)


def arm_slice(arm: str) -> slice:
    """Columns of Baxter's ``arm``'s seven joints in an ``ALL_ARM_JOINTS``-ordered array (for any
    robot: :meth:`RobotSpec.arm_slice`)."""
    start = ARMS.index(arm) * len(ARM_JOINT_SUFFIXES)
    return slice(start, start + len(ARM_JOINT_SUFFIXES))


@dataclass(frozen=True)
class Demonstration:
    """One kinesthetic demonstration on one clock, by arm ``arm`` of ``robot``.

    ``t_s`` (T,) seconds from the start; ``T_base_head``, ``T_base_ee`` (T, 7) in the robot's
    base frame; ``q_rad`` (T, J) in ``robot.all_joint_names`` order (Baxter: the 14 joints
    ``ALL_ARM_JOINTS``); ``gripper_pct`` (T, A), one column per arm (Baxter: left, right).
    """

    name: str
    task: str
    source: str
    arm: str
    t_s: Array
    T_base_head: Array
    T_base_ee: Array
    q_rad: Array
    gripper_pct: Array
    robot: RobotSpec = field(default_factory=baxter_robot)

    def __post_init__(self) -> None:
        n = len(self.t_s)
        shapes = {"T_base_head": (n, 7), "T_base_ee": (n, 7),
                  "q_rad": (n, len(self.robot.all_joint_names)),
                  "gripper_pct": (n, len(self.robot.arms))}
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"{name} has shape {np.shape(getattr(self, name))}, want {shape}")
        if self.arm not in self.robot.arm_names:
            raise ValueError(f"arm must be one of {self.robot.arm_names}, not {self.arm!r}")

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) else 0.0

    @property
    def q_arm_rad(self) -> Array:
        """(T, n) joints of the demonstrating arm, in its chain order."""
        return self.q_rad[:, self.robot.arm_slice(self.arm)]


@dataclass(frozen=True)
class HeadTrack:
    """A head track in the robot base frame.

    ``t_s`` (N,) seconds from the first row, increasing; ``t_origin_ns`` the first row's time in
    the track's own clock (a file's time column as given, a log's stamps: never re-based), so
    ``t_origin_ns * 1e-9 + t_s`` are the times as recorded. ``T_base_head`` (N, 7), rows of NaN
    where the head was not detected. ``counts`` says what cleaning did (missing, normalised,
    duplicates dropped, ...).
    """

    t_s: Array
    T_base_head: Array
    source: str = ""
    counts: dict[str, int] = field(default_factory=dict)
    t_origin_ns: int = 0

    @property
    def t_clock_ns(self) -> NDArray[np.int64]:
        """(N,) the rows' times in the track's own clock [ns]."""
        return self.t_origin_ns + np.round(np.asarray(self.t_s) * 1e9).astype(np.int64)

    @property
    def span_ns(self) -> tuple[int, int]:
        """(first, last) row time in the track's own clock [ns]."""
        t = self.t_clock_ns
        return int(t[0]), int(t[-1])

    def in_clock(self, shift_ns: int, origin_ns: int) -> HeadTrack:
        """The track with ``shift_ns`` added to its times (put into another clock), ``t_s``
        counted from ``origin_ns`` of that clock (may be negative)."""
        offset_s = (int(self.t_origin_ns) + int(shift_ns) - int(origin_ns)) * 1e-9
        return replace(self, t_s=np.asarray(self.t_s) + offset_s, t_origin_ns=int(origin_ns))

    @property
    def valid(self) -> NDArray[np.bool_]:
        return np.all(np.isfinite(self.T_base_head), axis=1)


def demos_to_frame(demos: Sequence[Demonstration]):
    """The demonstration-set table (pandas DataFrame) of ``demos`` (all of one robot)."""
    import pandas as pd

    parts = []
    for d in demos:
        cols: dict[str, object] = {
            "demo": d.name, "task": d.task, "source": d.source, "arm": d.arm, "t_s": d.t_s}
        cols.update(dict(zip(HEAD_COLUMNS, d.T_base_head.T)))
        cols.update(dict(zip(EE_COLUMNS, d.T_base_ee.T)))
        cols.update(dict(zip(d.robot.all_joint_names, d.q_rad.T)))
        cols.update(dict(zip(d.robot.gripper_columns, d.gripper_pct.T)))
        parts.append(pd.DataFrame(cols))
    return pd.concat(parts, ignore_index=True)


def _is_demoset(path: Path) -> str | None:
    """None if ``path`` is a demonstration set headadapt wrote, else why not."""
    import pyarrow.parquet as pq

    try:
        meta = pq.read_schema(path).metadata or {}
    except Exception:  # pyarrow raises several types for a file that is not Parquet
        return "not a Parquet file"
    schema = meta.get(SCHEMA_KEY, b"").decode(errors="replace")
    if not schema.startswith(schema_prefix(DEMOSET_SCHEMA)):
        return f"its Parquet metadata has no {SCHEMA_KEY.decode()} {DEMOSET_SCHEMA!r}"
    return None


#: the demonstration set as an output: replaced by ``--force`` only when headadapt wrote it
DEMOSET = OutputKind("a demonstration set", recognise=_is_demoset)


def write_demoset(path: str | Path, demos: Sequence[Demonstration],
                  settings: dict | None = None) -> None:
    """Write ``demos`` to a Parquet demonstration set at ``path`` (atomically)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from headadapt_cli.atomic import atomic_file

    if not demos:
        raise InputError("no demonstration to write", path=path)
    names = [d.name for d in demos]
    if len(set(names)) != len(names):
        raise InputError(f"demonstration names are not unique: {names}", path=path)
    robot = demos[0].robot
    other = next((d for d in demos if d.robot.record() != robot.record()), None)
    if other is not None:
        raise InputError(f"demonstrations of two robots ({robot.name} and {other.robot.name}, "
                         f"{other.name!r}): write one set per robot", path=path)
    table = pa.Table.from_pandas(demos_to_frame(demos), preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[SCHEMA_KEY] = DEMOSET_SCHEMA.encode()
    meta[ROBOT_KEY] = json.dumps(robot.record()).encode()
    meta[b"headadapt.settings"] = json.dumps(settings or {}).encode()
    table = table.replace_schema_metadata(meta)
    with atomic_file(path, kind=DEMOSET) as tmp:
        pq.write_table(table, tmp)


def read_demoset(path: str | Path, robot: RobotSpec | RobotChoice | None = None
                 ) -> list[Demonstration]:
    """Read a demonstration set; refuse another schema version or a damaged file. ``robot``:
    the robot the command line names (``None``: the one the file records, a preset); a file
    recorded with another robot or URDF is refused (:func:`robot_of_record`). Files of schema
    version 1 are Baxter's."""
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.is_file():
        raise InputError("no such demonstration-set file", path=path)
    try:
        table = pq.read_table(path)
    except Exception as err:  # pyarrow raises several types for damaged files
        raise SchemaError(f"not a readable Parquet demonstration set ({err})", path=path) from err
    meta = table.schema.metadata or {}
    schema = meta.get(SCHEMA_KEY, b"").decode()
    if schema == DEMOSET_SCHEMA_V1:
        spec = v1_robot(robot, path)
    elif schema == DEMOSET_SCHEMA:
        try:
            record = json.loads(meta.get(ROBOT_KEY, b"").decode())
            if not isinstance(record, dict):
                raise ValueError("not a JSON object")
        except (ValueError, UnicodeDecodeError) as err:
            raise SchemaError(f"metadata {ROBOT_KEY.decode()} is not a robot entry ({err})",
                              path=path) from err
        spec = robot_of_record(record, robot, path)
    else:
        raise SchemaError(f"schema is {schema or 'missing'!r}, expected {DEMOSET_SCHEMA!r}",
                          path=path)
    df = table.to_pandas()
    joints, grippers = spec.all_joint_names, spec.gripper_columns
    required = ("demo", "task", "source", "arm", "t_s", *HEAD_COLUMNS, *EE_COLUMNS,
                *joints, *grippers)
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise SchemaError(f"columns missing: {', '.join(missing)}", path=path)
    if len(df) == 0:
        raise InputError("holds no demonstration (no rows)", path=path)
    df = df.reset_index(drop=True)
    demos = []
    for name, g in df.groupby("demo", sort=False):
        _check_demo_rows(str(name), g, path, spec)
        t = g["t_s"].to_numpy(float)
        if len(t) < 2 or np.any(np.diff(t) <= 0):
            raise SchemaError(f"demonstration {name!r}: time is not increasing", path=path)
        try:
            demos.append(Demonstration(
                name=str(name), task=str(g["task"].iloc[0]), source=str(g["source"].iloc[0]),
                arm=str(g["arm"].iloc[0]), t_s=t,
                T_base_head=g[list(HEAD_COLUMNS)].to_numpy(float),
                T_base_ee=g[list(EE_COLUMNS)].to_numpy(float),
                q_rad=g[list(joints)].to_numpy(float),
                gripper_pct=g[list(grippers)].to_numpy(float), robot=spec))
        except ValueError as err:
            raise SchemaError(f"demonstration {name!r}: {err}", path=path) from err
    return demos


def _check_demo_rows(name: str, g, path: Path, robot: RobotSpec) -> None:
    """Refuse what would make one demonstration of the rows ``g`` wrong, naming the Parquet
    file, the row (1-based, in the file) and the column: rows of one id that are not one run
    (two demonstrations sharing an id), rows that disagree on task, source or arm, times that
    are not finite, and missing, infinite, far (beyond ``WORKSPACE_M``) or zero-quaternion poses
    or joints of the demonstrating arm."""
    rows = g.index.to_numpy()
    if rows[-1] - rows[0] + 1 != len(rows):
        gap = int(np.flatnonzero(np.diff(rows) > 1)[0])
        raise SchemaError(f"demonstration id {name!r} is used by two runs of rows (rows "
                          f"{rows[0] + 1}–{rows[gap] + 1} and from {rows[gap + 1] + 1}): "
                          "demonstration ids must be unique", path=path)
    for col in ("task", "source", "arm"):
        values = g[col].astype(str).unique()
        if len(values) > 1:
            raise SchemaError(f"demonstration id {name!r}: rows disagree on {col} "
                              f"({', '.join(map(repr, values[:3]))}): demonstration ids must be "
                              "unique", path=path)
    arm = str(g["arm"].iloc[0])
    arm_joints = (robot.arm(arm).joint_names if arm in robot.arm_names else ())
    columns = ["t_s", *HEAD_COLUMNS, *EE_COLUMNS, *arm_joints]
    values = g[columns].to_numpy(float)
    wrong = ~np.isfinite(values)
    if wrong.any():
        i, j = np.argwhere(wrong)[0]
        raise SchemaError(f"demonstration {name!r}, row {rows[i] + 1}, column {columns[j]}: "
                          f"{values[i, j]} (every sample needs a time, finite head and tool "
                          f"poses and the {arm} arm's joints)", path=path)
    for prefix, cols in (("head", HEAD_COLUMNS), ("ee", EE_COLUMNS)):
        T = g[list(cols)].to_numpy(float)
        dist = np.hypot(np.hypot(T[:, 0], T[:, 1]), T[:, 2])
        far = np.flatnonzero(dist > WORKSPACE_M)
        if far.size:
            i = int(far[0])
            raise SchemaError(f"demonstration {name!r}, row {rows[i] + 1}, columns "
                              f"{prefix}_x…{prefix}_z: {dist[i]:.3g} m from the base, beyond "
                              f"{WORKSPACE_M:g} m", path=path)
        zero = np.flatnonzero(np.linalg.norm(T[:, 3:], axis=1) < 1e-6)
        if zero.size:
            i = int(zero[0])
            raise SchemaError(f"demonstration {name!r}, row {rows[i] + 1}, columns "
                              f"{prefix}_qx…{prefix}_qw: zero quaternion (not a rotation)",
                              path=path)
