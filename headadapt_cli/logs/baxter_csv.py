"""The Baxter SDK joint CSV of ``joint_recorder.py`` (read and write), and the same layout for
any robot.

Header ``time,left_s0,…,left_w2,left_gripper,right_s0,…,right_w2,right_gripper``: time [s] from
the start of the recording, joint angles [rad], gripper position [%] (0 closed … 100 open). For
another robot ``time,<joint names>…[,gripper]`` (:attr:`RobotSpec.joint_csv_columns`). Columns
are found by name; an arm or gripper whose columns are absent is NaN.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.errors import InputError
from headadapt_cli.model import ARM_JOINTS
from headadapt_cli.robot import RobotSpec, baxter_robot

CSV_COLUMNS = ("time", *ARM_JOINTS["left"], "left_gripper", *ARM_JOINTS["right"],
               "right_gripper")


@dataclass(frozen=True)
class JointCsv:
    """Rows of a joint CSV: ``t_s`` (N,) [s], ``q_rad`` (N, J) in the robot's
    ``all_joint_names`` order (Baxter: 14), ``gripper_pct`` (N, A) one per arm (Baxter: left,
    right); ``columns`` as found in the header."""

    t_s: NDArray[np.float64]
    q_rad: NDArray[np.float64]
    gripper_pct: NDArray[np.float64]
    columns: tuple[str, ...]


def read_joint_csv(path: str | Path, robot: RobotSpec | None = None) -> JointCsv:
    """Read a joint CSV of ``robot`` (default Baxter); a bad header or a non-numeric cell is an
    error naming the row."""
    path = Path(path)
    robot = baxter_robot() if robot is None else robot
    joints, grippers = robot.all_joint_names, robot.gripper_columns
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise InputError(f"cannot read joint CSV ({err})", path=path) from err
    if not rows:
        raise InputError("joint CSV is empty", path=path)
    header = tuple(c.strip() for c in rows[0])
    if not header or header[0] != "time":
        raise InputError(f"joint CSV header must start with 'time', not {header[:1]}",
                         path=path)
    index = {name: i for i, name in enumerate(header)}
    if not any(j in index for j in joints):
        raise InputError(f"joint CSV has no arm joint column of robot {robot.name} (expected "
                         f"{','.join(robot.joint_csv_columns)})", path=path)
    wanted = ("time", *joints, *grippers)
    cols = [index.get(name) for name in wanted]
    data = np.full((len(rows) - 1, len(wanted)), np.nan)
    for r, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise InputError(f"row {r + 2} has {len(row)} cells, the header {len(header)}",
                             path=path)
        for k, c in enumerate(cols):
            if c is None:
                continue
            try:
                data[r, k] = float(row[c])
            except ValueError:
                raise InputError(f"row {r + 2}, column {header[c]}: {row[c]!r} is not a "
                                 "number", path=path) from None
    if len(data) == 0:
        raise InputError("joint CSV has a header but no rows", path=path)
    if not np.isfinite(data[:, 0]).all():
        raise InputError("joint CSV has non-finite times", path=path)
    n = len(joints)
    return JointCsv(data[:, 0], data[:, 1:1 + n], data[:, 1 + n:], header)


def write_joint_csv(path: str | Path, t_s: NDArray[np.float64], q_rad: NDArray[np.float64],
                    gripper_pct: NDArray[np.float64]) -> None:
    """Write rows (``q_rad`` (N, 14) ``ALL_ARM_JOINTS`` order, ``gripper_pct`` (N, 2)) in the
    column order of ``joint_recorder.py``, atomically."""
    from headadapt_cli.atomic import JOINT_CSV, atomic_file

    q = np.asarray(q_rad, dtype=float)
    g = np.asarray(gripper_pct, dtype=float)
    table = np.column_stack([t_s, q[:, :7], g[:, 0], q[:, 7:], g[:, 1]])
    with atomic_file(path, kind=JOINT_CSV) as tmp, tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        w.writerows([[repr(float(v)) for v in row] for row in table])
