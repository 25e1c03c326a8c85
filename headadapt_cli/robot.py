"""The robot as a parameter: which URDF, which frames, which joints make an arm.

A :class:`RobotSpec` is everything headadapt needs to know about a robot: its URDF, the frame
poses are expressed in (``base_frame``), and one :class:`ArmSpec` per arm (its chain's joint
names in solver order, the tool frame the task is taught at, the gripper and how logs state it,
a neutral posture, optional velocity/acceleration limits overriding the URDF's). Baxter has two
arms (``left``, ``right``); every other preset one (``arm``).

Robots come from a preset (:data:`PRESETS`: the arms that ``example-robot-data`` ships), from a
TOML robot file (:func:`robot_from_toml`) or from command-line pieces (:func:`custom_robot`).
The URDF's identity (its file name and the SHA-256 of its text) is recorded in demonstration
sets and indexes so that one built for one robot is never used with another.

This module only describes; loading the kinematic model is :mod:`headadapt_cli.kinematics`'.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from headadapt_cli.errors import InputError, UsageError
from headadapt_cli.tomlfile import read_toml

log = logging.getLogger(__name__)

DEFAULT_ROBOT = "baxter"
#: the arm name of a single-arm robot
SINGLE_ARM = "arm"

#: how a log states the gripper: Baxter's ``EndEffectorState`` topics (position in %), a joint in
#: the joint states (mapped linearly from ``gripper_closed``…``gripper_open`` to 0…100 %), or not
GRIPPER_SOURCES = ("end-effector-state", "joint", "none")


@dataclass(frozen=True)
class ArmSpec:
    """One arm: its chain ``joint_names`` (solver order, base to tool), the ``tool_frame``, the
    ``q_neutral_rad`` posture, the gripper and how logs state it, and optional limits overriding
    the URDF's (``None``: the URDF's velocity limits; the settings' acceleration limit)."""

    name: str
    joint_names: tuple[str, ...]
    tool_frame: str
    q_neutral_rad: tuple[float, ...]
    gripper_source: str = "none"
    gripper_joints: tuple[str, ...] = ()
    #: joint position [rad or m] of the gripper closed and open (``gripper_source == "joint"``)
    gripper_closed: float = 0.0
    gripper_open: float = 1.0
    camera_frame: str | None = None
    velocity_limit_rad_s: tuple[float, ...] | None = None
    acceleration_limit_rad_s2: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        if n == 0:
            raise ValueError(f"arm {self.name}: no joints")
        if len(set(self.joint_names)) != n:
            raise ValueError(f"arm {self.name}: a joint is named twice")
        if len(self.q_neutral_rad) != n:
            raise ValueError(f"arm {self.name}: neutral posture has {len(self.q_neutral_rad)} "
                             f"values for {n} joints")
        for what in ("velocity_limit_rad_s", "acceleration_limit_rad_s2"):
            v = getattr(self, what)
            if v is not None and (len(v) != n or not all(x > 0 and math.isfinite(x) for x in v)):
                raise ValueError(f"arm {self.name}: {what} must be {n} positive numbers")
        if self.gripper_source not in GRIPPER_SOURCES:
            raise ValueError(f"arm {self.name}: gripper_source must be one of {GRIPPER_SOURCES}")
        if self.gripper_source == "joint" and not self.gripper_joints:
            raise ValueError(f"arm {self.name}: gripper_source 'joint' needs gripper_joints")

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    def gripper_position(self, pct: float) -> float:
        """The gripper joint's position [rad or m] at ``pct`` % open (inverse of
        :meth:`gripper_pct`)."""
        return self.gripper_closed + (self.gripper_open - self.gripper_closed) * pct / 100.0

    def gripper_pct(self, position: float) -> float:
        """The gripper joint's position mapped to % (0 closed … 100 open), clipped."""
        span = self.gripper_open - self.gripper_closed
        return float(min(100.0, max(0.0, 100.0 * (position - self.gripper_closed) / span)))


@dataclass(frozen=True)
class RobotSpec:
    """A robot: ``name`` (a preset's, or ``custom``), ``urdf_path``, the ``base_frame`` every pose
    is expressed in, and its ``arms`` (the first is the default)."""

    name: str
    urdf_path: Path
    base_frame: str
    arms: tuple[ArmSpec, ...]
    #: the ROS package the URDF comes from, for messages (``baxter_description``)
    description: str = ""
    _sha256: list[str] = field(default_factory=list, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.arms:
            raise ValueError(f"robot {self.name}: no arm")
        names = [a.name for a in self.arms]
        if len(set(names)) != len(names):
            raise ValueError(f"robot {self.name}: an arm is named twice")

    @property
    def arm_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.arms)

    @property
    def default_arm(self) -> ArmSpec:
        return self.arms[0]

    @property
    def single_arm(self) -> bool:
        return len(self.arms) == 1

    def arm(self, name: str | None = None) -> ArmSpec:
        """The arm named ``name`` (``None``: the default arm); a :class:`UsageError` names the
        robot's arms otherwise."""
        if name is None:
            return self.default_arm
        for a in self.arms:
            if a.name == name:
                return a
        raise self._no_arm(name)

    @property
    def all_joint_names(self) -> tuple[str, ...]:
        """Every arm's joints, arms in order (Baxter: ``left_s0 … right_w2``)."""
        return tuple(j for a in self.arms for j in a.joint_names)

    def arm_slice(self, name: str) -> slice:
        """The columns of arm ``name``'s joints in an ``all_joint_names``-ordered array."""
        start = 0
        for a in self.arms:
            if a.name == name:
                return slice(start, start + a.dof)
            start += a.dof
        raise self._no_arm(name)

    def arm_index(self, name: str) -> int:
        """The position of arm ``name`` in :attr:`arms` (its gripper column)."""
        if name not in self.arm_names:
            raise self._no_arm(name)
        return self.arm_names.index(name)

    @property
    def gripper_columns(self) -> tuple[str, ...]:
        """The gripper column [%] of each arm in files: ``<arm>_gripper`` (Baxter's
        ``left_gripper``, ``right_gripper``), ``gripper`` for a single-arm robot."""
        return tuple("gripper" if self.single_arm else f"{a.name}_gripper" for a in self.arms)

    @property
    def joint_csv_columns(self) -> tuple[str, ...]:
        """The joint CSV header: ``time``, then each arm's joints and gripper column [%] (for
        Baxter the SDK's ``time,left_s0,…,left_w2,left_gripper,right_s0,…,right_gripper``)."""
        cols = ["time"]
        for a, g in zip(self.arms, self.gripper_columns, strict=True):
            cols += [*a.joint_names, g]
        return tuple(cols)

    @property
    def is_baxter(self) -> bool:
        """Whether the robot has Baxter's arms and joints (its topics and messages apply)."""
        return [(a.name, a.joint_names) for a in self.arms] == [(a.name, a.joint_names)
                                                                for a in BAXTER_ARMS]

    def _no_arm(self, name: str) -> UsageError:
        return UsageError(f"robot {self.name} has no arm {name!r}; its arms: "
                          f"{', '.join(self.arm_names)}")

    @property
    def urdf_name(self) -> str:
        return self.urdf_path.name

    @property
    def urdf_sha256(self) -> str:
        """SHA-256 of the URDF's text (read once)."""
        if not self._sha256:
            try:
                data = self.urdf_path.read_bytes()
            except OSError as err:
                raise InputError(f"cannot read URDF: {err.strerror}", path=self.urdf_path) from err
            self._sha256.append(hashlib.sha256(data).hexdigest())
        return self._sha256[0]

    def identity(self) -> dict[str, str]:
        """What files record of the robot: ``name``, ``urdf`` (file name), ``urdf_sha256``."""
        return {"name": self.name, "urdf": self.urdf_name, "urdf_sha256": self.urdf_sha256}

    def record(self) -> dict[str, Any]:
        """What demonstration sets and indexes record: :meth:`identity` and each arm's name and
        joints (``arms``)."""
        return {**self.identity(),
                "arms": [{"name": a.name, "joints": list(a.joint_names)} for a in self.arms]}

    def with_urdf(self, urdf: Path) -> RobotSpec:
        """The same robot described by another URDF file (``--urdf`` with a preset)."""
        return replace(self, urdf_path=Path(urdf), _sha256=[])


# --- presets ------------------------------------------------------------------------------------

_ERD_ROBOTS = "cmeel.prefix/share/example-robot-data/robots"


def example_robot_data_path(relative: str) -> Path:
    """A file shipped by the ``example-robot-data`` package (``<description>/urdf/<x>.urdf``)."""
    import importlib.metadata

    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as err:
        raise InputError("package example-robot-data is not installed; pass --urdf") from err
    return Path(str(dist.locate_file(f"{_ERD_ROBOTS}/{relative}")))


#: Baxter's joint names are ``<arm>_<suffix>``, base to tool
BAXTER_JOINT_SUFFIXES = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")
#: Baxter's untucked neutral posture of the left arm [rad]; the right arm mirrors s0, e0, w0, w2
_BAXTER_NEUTRAL_LEFT = (0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0)
_BAXTER_MIRROR = (-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0)


def _baxter_arm(side: str) -> ArmSpec:
    sign = (1.0,) * 7 if side == "left" else _BAXTER_MIRROR
    return ArmSpec(
        name=side, joint_names=tuple(f"{side}_{s}" for s in BAXTER_JOINT_SUFFIXES),
        tool_frame=f"{side}_gripper",
        q_neutral_rad=tuple(q * s for q, s in zip(_BAXTER_NEUTRAL_LEFT, sign, strict=True)),
        gripper_source="end-effector-state", camera_frame=f"{side}_hand_camera_link")


#: Baxter's arms, left then right (what files of schema version 1 hold)
BAXTER_ARMS = (_baxter_arm("left"), _baxter_arm("right"))


def _preset_table() -> dict[str, tuple[str, str, str, tuple[ArmSpec, ...]]]:
    """name → (URDF relative to example-robot-data's robots, base frame, ROS package, arms)."""
    pi = math.pi
    return {
        "baxter": ("baxter_description/urdf/baxter.urdf", "base", "baxter_description",
                   BAXTER_ARMS),
        # Kinova JACO2 6-DOF (j2s6s200): joints 1, 4 and 6 are continuous. Neutral: the
        # kinova-ros "home" posture. Fingers: kinova-ros publishes their angle in /joint_states,
        # 0 rad open … about 1.3 rad closed (these joints are fixed in this URDF).
        "jaco": ("kinova_description/robots/kinova.urdf", "base", "kinova_description",
                 (ArmSpec(name=SINGLE_ARM,
                          joint_names=tuple(f"j2s6s200_joint_{i}" for i in range(1, 7)),
                          tool_frame="j2s6s200_end_effector",
                          q_neutral_rad=(4.80, 2.92, 1.00, 4.20, 1.44, 1.32),
                          gripper_source="joint",
                          gripper_joints=("j2s6s200_joint_finger_1", "j2s6s200_joint_finger_2"),
                          gripper_closed=1.3, gripper_open=0.0),)),
        # Franka Panda: franka_ros "ready" posture; the hand's finger opening 0 … 0.04 m.
        "panda": ("panda_description/urdf/panda.urdf", "panda_link0", "franka_description",
                  (ArmSpec(name=SINGLE_ARM,
                           joint_names=tuple(f"panda_joint{i}" for i in range(1, 8)),
                           tool_frame="panda_hand_tcp",
                           q_neutral_rad=(0.0, -pi / 4, 0.0, -3 * pi / 4, 0.0, pi / 2, pi / 4),
                           gripper_source="joint", gripper_joints=("panda_finger_joint1",),
                           gripper_closed=0.0, gripper_open=0.04),)),
        # Universal Robots UR5: planning frame base_link (REP 199's "base" is turned 180° about
        # z from it), tool0 the flange. No gripper in the URDF.
        "ur5": ("ur_description/urdf/ur5_robot.urdf", "base_link", "ur_description",
                (ArmSpec(name=SINGLE_ARM,
                         joint_names=("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                                      "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"),
                         tool_frame="tool0",
                         q_neutral_rad=(0.0, -pi / 2, pi / 2, -pi / 2, -pi / 2, 0.0)),)),
        # UFACTORY xArm7: link_eef the flange. No gripper in the URDF.
        "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_base", "xarm_description",
                  (ArmSpec(name=SINGLE_ARM,
                           joint_names=tuple(f"joint{i}" for i in range(1, 8)),
                           tool_frame="link_eef",
                           q_neutral_rad=(0.0, -0.3, 0.0, 0.8, 0.0, 1.1, 0.0)),)),
        # SO-101 (LeRobot): five arm joints and a gripper joint (about -0.17 rad closed, 1.75 open).
        "so101": ("so_arm_description/urdf/so101.urdf", "base_link", "so_arm_description",
                  (ArmSpec(name=SINGLE_ARM,
                           joint_names=("shoulder_pan", "shoulder_lift", "elbow_flex",
                                        "wrist_flex", "wrist_roll"),
                           tool_frame="gripper_frame_link",
                           q_neutral_rad=(0.0, -0.5, 0.5, 0.8, 0.0),
                           gripper_source="joint", gripper_joints=("gripper",),
                           gripper_closed=-0.17, gripper_open=1.75),)),
    }


#: the preset robots' names, the default first
PRESETS = tuple(_preset_table())


def preset_robot(name: str) -> RobotSpec:
    """The preset robot ``name`` (one of :data:`PRESETS`) with its URDF from example-robot-data."""
    table = _preset_table()
    if name not in table:
        raise UsageError(f"unknown robot {name!r}; presets: {', '.join(PRESETS)} "
                         "(or --urdf with --base-frame, --tool-frame, --arm-joints, or a robot "
                         "TOML file)")
    urdf, base, description, arms = table[name]
    return RobotSpec(name=name, urdf_path=example_robot_data_path(urdf), base_frame=base,
                     arms=arms, description=description)


@functools.lru_cache(maxsize=1)
def baxter_robot() -> RobotSpec:
    """The default robot (Baxter, its URDF from example-robot-data), built once."""
    return preset_robot(DEFAULT_ROBOT)


def custom_robot(urdf: Path, base_frame: str, tool_frame: str, arm_joints: Sequence[str],
                 q_neutral_rad: Sequence[float] | None = None, name: str = "custom") -> RobotSpec:
    """A single-arm robot from command-line pieces; the neutral posture defaults to each joint's
    mid-range, which :mod:`headadapt_cli.kinematics` fills in when ``q_neutral_rad`` is None
    (here: zeros, replaced on load)."""
    joints = tuple(arm_joints)
    q0 = tuple(q_neutral_rad) if q_neutral_rad is not None else (math.nan,) * len(joints)
    return RobotSpec(name=name, urdf_path=Path(urdf), base_frame=base_frame,
                     arms=(ArmSpec(name=SINGLE_ARM, joint_names=joints, tool_frame=tool_frame,
                                   q_neutral_rad=q0),))


_ROBOT_KEYS = {"name", "urdf", "base_frame", "preset", "arm"}
_ARM_KEYS = {"name", "joints", "tool_frame", "neutral_rad", "gripper_source", "gripper_joints",
             "gripper_closed", "gripper_open", "camera_frame", "velocity_limit_rad_s",
             "acceleration_limit_rad_s2"}


def robot_from_toml(path: Path) -> RobotSpec:
    """A robot from a TOML file::

        name = "my_arm"
        urdf = "my_arm.urdf"          # relative to the TOML file
        base_frame = "base_link"
        [[arm]]
        joints = ["j1", "j2", "j3", "j4", "j5", "j6"]
        tool_frame = "tool0"
        neutral_rad = [0, -1.57, 1.57, -1.57, -1.57, 0]     # optional: mid-range
        gripper_source = "joint"                            # optional: "none"
        gripper_joints = ["finger"]
        gripper_closed = 0.0
        gripper_open = 0.04
        velocity_limit_rad_s = [...]                        # optional: the URDF's

    ``preset = "panda"`` starts from a preset; the keys given replace its values.
    """
    path = Path(path)
    data = read_toml(path, "robot file", _ROBOT_KEYS, error=InputError, names="key")
    try:
        return _robot_from_mapping(data, path)
    except (TypeError, ValueError) as err:
        raise InputError(str(err), path=path) from err


def _robot_from_mapping(data: Mapping[str, Any], path: Path) -> RobotSpec:
    base = preset_robot(str(data["preset"])) if "preset" in data else None
    name = str(data.get("name", base.name if base else path.stem))
    if "urdf" in data:
        urdf = Path(str(data["urdf"]))
        urdf = urdf if urdf.is_absolute() else path.parent / urdf
    elif base is not None:
        urdf = base.urdf_path
    else:
        raise ValueError("key 'urdf' missing")
    if "base_frame" in data:
        base_frame = str(data["base_frame"])
    elif base is not None:
        base_frame = base.base_frame
    else:
        raise ValueError("key 'base_frame' missing")
    arm_tables = data.get("arm")
    if arm_tables is None:
        if base is None:
            raise ValueError("no [[arm]] table")
        arms = base.arms
    else:
        if not isinstance(arm_tables, list):
            raise ValueError("'arm' must be an array of tables ([[arm]])")
        arms = tuple(_arm_from_mapping(t, i, base, len(arm_tables))
                     for i, t in enumerate(arm_tables))
    return RobotSpec(name=name, urdf_path=urdf, base_frame=base_frame, arms=arms,
                     description=base.description if base else "")


def _arm_from_mapping(t: Mapping[str, Any], i: int, base: RobotSpec | None,
                      count: int) -> ArmSpec:
    unknown = sorted(set(t) - _ARM_KEYS)
    if unknown:
        raise ValueError(f"[[arm]] {i + 1}: unknown key {unknown[0]!r} "
                         f"(known: {', '.join(sorted(_ARM_KEYS))})")
    default_name = SINGLE_ARM if count == 1 else f"arm{i + 1}"
    name = str(t.get("name", base.arms[min(i, len(base.arms) - 1)].name if base else default_name))
    start = next((a for a in base.arms if a.name == name), None) if base else None
    if start is None:
        for key in ("joints", "tool_frame"):
            if key not in t:
                raise ValueError(f"[[arm]] {i + 1}: key {key!r} missing")
    if "joints" in t:
        joints = tuple(str(j) for j in t["joints"])
    else:
        assert start is not None
        joints = start.joint_names
    neutral: tuple[float, ...]
    if "neutral_rad" in t:
        neutral = tuple(float(x) for x in t["neutral_rad"])
    elif start is not None and start.joint_names == joints:
        neutral = start.q_neutral_rad
    else:
        neutral = (math.nan,) * len(joints)

    def opt(key: str, default: Any) -> Any:
        return t[key] if key in t else default

    def limits(key: str) -> tuple[float, ...] | None:
        v = opt(key, getattr(start, key) if start else None)
        return None if v is None else tuple(float(x) for x in v)

    if "tool_frame" in t:
        tool_frame = str(t["tool_frame"])
    else:
        assert start is not None
        tool_frame = start.tool_frame
    return ArmSpec(
        name=name, joint_names=joints, tool_frame=tool_frame,
        q_neutral_rad=neutral,
        gripper_source=str(opt("gripper_source", start.gripper_source if start else
                               ("joint" if "gripper_joints" in t else "none"))),
        gripper_joints=tuple(str(j) for j in opt("gripper_joints",
                                                  start.gripper_joints if start else ())),
        gripper_closed=float(opt("gripper_closed", start.gripper_closed if start else 0.0)),
        gripper_open=float(opt("gripper_open", start.gripper_open if start else 1.0)),
        camera_frame=opt("camera_frame", start.camera_frame if start else None),
        velocity_limit_rad_s=limits("velocity_limit_rad_s"),
        acceleration_limit_rad_s2=limits("acceleration_limit_rad_s2"))


def resolve_robot(robot: str | None = None, robot_file: Path | None = None,
                  urdf: Path | None = None, base_frame: str | None = None,
                  tool_frame: str | None = None,
                  arm_joints: Sequence[str] | None = None) -> RobotSpec:
    """The robot the command-line options name: a robot TOML file, ``--urdf`` with
    ``--arm-joints`` (and its frames) for any arm, else a preset (default Baxter), optionally with
    another URDF file of the same robot (``--urdf`` alone)."""
    if robot_file is not None:
        if robot is not None or arm_joints:
            raise UsageError("--robot-file cannot be combined with --robot or --arm-joints")
        spec = robot_from_toml(robot_file)
        return spec.with_urdf(urdf) if urdf is not None else spec
    if arm_joints:
        if robot is not None:
            raise UsageError("--arm-joints describes a robot of its own: drop --robot")
        missing = [o for o, v in (("--urdf", urdf), ("--base-frame", base_frame),
                                  ("--tool-frame", tool_frame)) if v is None]
        if missing:
            raise UsageError(f"--arm-joints needs {', '.join(missing)} too")
        assert urdf is not None and base_frame is not None and tool_frame is not None
        return custom_robot(urdf, base_frame, tool_frame, arm_joints)
    spec = preset_robot(robot or DEFAULT_ROBOT)
    if urdf is not None:
        spec = spec.with_urdf(urdf)
    if base_frame is not None:
        spec = replace(spec, base_frame=base_frame)
    if tool_frame is not None:
        if not spec.single_arm:
            raise UsageError(f"--tool-frame: robot {spec.name} has several arms; use a robot file")
        spec = replace(spec, arms=(replace(spec.arms[0], tool_frame=tool_frame),))
    log.debug("robot %s: URDF %s, base frame %s, arms %s", spec.name, spec.urdf_path,
              spec.base_frame, ", ".join(f"{a.name} ({a.dof} joints, tool {a.tool_frame})"
                                         for a in spec.arms))
    return spec


@dataclass(frozen=True)
class RobotChoice:
    """What the command line says of the robot (``--robot``, ``--robot-file``, ``--urdf``,
    ``--base-frame``, ``--tool-frame``, ``--arm-joints``), each ``None``/empty when not given;
    :meth:`resolve` makes the :class:`RobotSpec`."""

    robot: str | None = None
    robot_file: Path | None = None
    urdf: Path | None = None
    base_frame: str | None = None
    tool_frame: str | None = None
    arm_joints: tuple[str, ...] = ()

    @property
    def given(self) -> bool:
        """Whether any robot option was given."""
        return any(v not in (None, ()) for v in (self.robot, self.robot_file, self.urdf,
                                                  self.base_frame, self.tool_frame,
                                                  self.arm_joints))

    def check(self) -> None:
        """Refuse options that do not fit together (a UsageError) before any file is read (those
        that describe a robot by themselves; the rest complete the one a file records)."""
        if self.arm_joints or self.robot_file is not None or self.robot is not None:
            self.resolve()

    def resolve(self, recorded: str | None = None) -> RobotSpec:
        """The robot: :func:`resolve_robot` of the options; without ``--robot`` (or a robot
        description of its own) the preset ``recorded`` (the one a file was written for) if it
        is one, else the default."""
        name = self.robot
        if (name is None and self.robot_file is None and not self.arm_joints
                and recorded in PRESETS):
            name = recorded
        return resolve_robot(name, self.robot_file, self.urdf, self.base_frame,
                             self.tool_frame, self.arm_joints)


def robot_of_record(record: Mapping[str, Any], given: RobotSpec | RobotChoice | None,
                    path: str | Path) -> RobotSpec:
    """The robot a file written for ``record`` (:meth:`RobotSpec.record`) is used with: ``given``
    (the command line's) or, without one, the preset the record names. Refuses, naming ``path``,
    a robot whose arms, joints or URDF text (SHA-256) differ from the recorded ones."""
    name = str(record.get("name", "?"))
    urdf = str(record.get("urdf", "?"))
    sha = str(record.get("urdf_sha256", ""))
    if isinstance(given, RobotChoice):
        given = given.resolve(name) if given.given else None
    if given is None:
        if name not in PRESETS:
            raise UsageError(f"written for robot {name!r} (URDF {urdf}), not a preset: describe "
                             "it again (--robot-file, or --urdf with --base-frame, --tool-frame, "
                             "--arm-joints)")
        given = preset_robot(name)
    arms = [(str(a.get("name")), tuple(str(j) for j in a.get("joints", ())))
            for a in record.get("arms", ())]
    mine = [(a.name, a.joint_names) for a in given.arms]
    if arms != mine:
        def text(a: list[tuple[str, tuple[str, ...]]]) -> str:
            return "; ".join(f"{n}: {', '.join(j)}" for n, j in a)

        raise InputError(f"written for robot {name} with arms {text(arms)}, not robot "
                         f"{given.name}'s {text(mine)}", path=path)
    if sha != given.urdf_sha256:
        raise InputError(f"written for robot {name} with URDF {urdf} (SHA-256 {sha[:12]}…), not "
                         f"{given.urdf_path} (SHA-256 {given.urdf_sha256[:12]}…): pass the URDF "
                         "it was built with (--urdf), or build it again", path=path)
    return given


def v1_robot(given: RobotSpec | RobotChoice | None, path: str | Path) -> RobotSpec:
    """The robot of a file of schema version 1 (no robot entry): Baxter, optionally with another
    URDF of it; any other robot is refused, naming ``path``."""
    if isinstance(given, RobotChoice):
        given = given.resolve(DEFAULT_ROBOT) if given.given else None
    spec = baxter_robot() if given is None else given
    if not spec.is_baxter:
        raise InputError(f"a file of schema version 1 holds Baxter's demonstrations, not robot "
                         f"{spec.name}'s: drop the robot options", path=path)
    return spec
