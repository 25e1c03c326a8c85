"""Settings of ``headadapt ingest``: :class:`IngestOptions` (its defaults and their checks) and
:func:`load_options`, which reads a TOML config (``[ingest]`` settings, ``[topics]`` roles) and
lets the command line override it; ``--split`` ranges (:func:`parse_ranges`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from headadapt_cli.clock import ALIGN_MODES, DEFAULT_ALIGN
from headadapt_cli.errors import UsageError
from headadapt_cli.logs.base import DEFAULT_MAX_MESSAGE_MB
from headadapt_cli.robot import RobotSpec, baxter_robot, preset_robot
from headadapt_cli.tomlfile import read_toml

CLOCKS = ("header", "log")
HEAD_SOURCES = ("auto", "topic", "tf", "depth")


@dataclass(frozen=True)
class IngestOptions:
    """Settings of ``ingest`` (and of reading a head track from a log). Units: Hz, s."""

    rate_hz: float = 20.0
    alpha: float = 0.2
    max_gap_s: float = 0.5
    arm: str = "auto"
    task: str | None = None
    head_source: str = "auto"
    head_topic: str | None = None
    head_frame: str | None = None
    base_frame: str = "base"
    extrinsics: str | None = None
    clock: str = "header"
    topics: tuple[tuple[str, str], ...] = ()
    salvage: bool = False
    split: str | None = None
    split_pad_s: float = 0.5
    min_duration_s: float = 1.0
    urdf: str | None = None
    head_time_offset_s: float = 0.0
    align: str = DEFAULT_ALIGN
    max_message_mb: float = DEFAULT_MAX_MESSAGE_MB
    #: the robot (None: Baxter); a config file's ``robot = "jaco"`` names a preset
    robot: RobotSpec | None = None

    @property
    def robot_spec(self) -> RobotSpec:
        return baxter_robot() if self.robot is None else self.robot

    def __post_init__(self) -> None:
        from headadapt_cli.ranges import ALPHA, INGEST_RATE_HZ, POSITIVE, check_fields

        if isinstance(self.robot, str):
            object.__setattr__(self, "robot", preset_robot(self.robot))
        elif self.robot is not None and not isinstance(self.robot, RobotSpec):
            raise UsageError(f"robot = {self.robot!r}: expected a preset's name")
        if self.urdf is not None and Path(self.urdf) != self.robot_spec.urdf_path:
            object.__setattr__(self, "robot", self.robot_spec.with_urdf(Path(self.urdf)))
        if self.robot is not None and self.base_frame == IngestOptions.base_frame:
            # the default base frame is the robot's
            object.__setattr__(self, "base_frame", self.robot.base_frame)
        arms = self.robot_spec.arm_names
        if self.arm != "auto" and self.arm not in arms:
            raise UsageError(f"--arm {self.arm}: robot {self.robot_spec.name} has "
                             + ("one arm; --arm is for Baxter's left and right arms"
                                if self.robot_spec.single_arm
                                else f"the arms {', '.join(arms)}"))

        check_fields(self, {"rate_hz": ("--rate", INGEST_RATE_HZ), "alpha": ("--alpha", ALPHA),
                            "max_gap_s": ("--max-gap", POSITIVE)})
        checks = [
            (self.head_source in HEAD_SOURCES,
             f"--head-source must be one of {', '.join(HEAD_SOURCES)}"),
            (self.clock in CLOCKS, f"--clock must be one of {', '.join(CLOCKS)}"),
            (self.split_pad_s >= 0, "--split-pad must not be negative"),
            (0 < self.max_message_mb < float("inf"),
             f"--max-message-mb must be a positive number of MB, not {self.max_message_mb}"),
        ]
        checks.append((self.head_source != "tf" or bool(self.head_frame),
                       "--head-source tf needs --head-frame FRAME"))
        for ok, msg in checks:
            if not ok:
                raise UsageError(msg)
        if self.split not in (None, "gripper"):
            parse_ranges(self.split)
        if self.align not in ALIGN_MODES:
            raise UsageError(f"--align must be one of {', '.join(ALIGN_MODES)}")
        if not np.isfinite(self.head_time_offset_s):
            raise UsageError("--head-time-offset must be a finite number of seconds")

    def head_log_options(self) -> dict[str, Any]:
        """The options that read a head track from a log given with ``--head-track``: the head
        source, topic and frames, and the topic roles that carry the head (not the arm's)."""
        roles = ("head", "tf", "tf_static", "depth", "camera_info")
        return {"head_source": self.head_source, "head_topic": self.head_topic,
                "head_frame": self.head_frame, "base_frame": self.base_frame,
                "extrinsics": self.extrinsics, "clock": self.clock, "salvage": self.salvage,
                "topics": tuple((r, t) for r, t in self.topics if r in roles)}

    @property
    def topic_overrides(self) -> dict[str, str]:
        out = dict(self.topics)
        if self.head_topic:
            out["head"] = self.head_topic
        return out

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(dataclasses.replace(self, robot=None))
        d["topics"] = dict(self.topics)
        if self.robot is None:
            del d["robot"]
        else:
            d["robot"] = self.robot.name
        return d


def load_options(config: str | Path | None = None, **given: Any) -> IngestOptions:
    """Options from a TOML file (``[ingest]`` keys = field names, ``[topics]`` role = topic),
    overridden by the ``given`` values that are not ``None``."""
    values: dict[str, Any] = {}
    topics: dict[str, str] = {}
    path = None
    if config is not None:
        path = Path(config)
        data = read_toml(path, "config", ("ingest", "topics"), error=UsageError)
        table = data.get("ingest", {})
        if not isinstance(table, dict):
            raise UsageError("ingest must be a table ([ingest])", path=path)
        _check_config_types(table, path)
        values.update(table)
        if not isinstance(data.get("topics", {}), dict):
            raise UsageError("topics must be a table ([topics])", path=path)
        topics.update({str(k): str(v) for k, v in data.get("topics", {}).items()})
    topics.update(dict(given.pop("topics", None) or ()))
    values.update({k: v for k, v in given.items() if v is not None})
    names = {f.name for f in dataclasses.fields(IngestOptions)} - {"topics"}
    unknown = set(values) - names
    if unknown:
        raise UsageError(f"unknown ingest setting(s) {', '.join(sorted(unknown))}; known: "
                         f"{', '.join(sorted(names))}")
    from headadapt_cli.logs.topics import ROLES

    bad = set(topics) - set(ROLES)
    if bad:
        raise UsageError(f"unknown topic role(s) {', '.join(sorted(bad))}; roles: "
                         f"{', '.join(ROLES)}")
    try:
        return IngestOptions(topics=tuple(sorted(topics.items())), **values)
    except TypeError as err:
        raise UsageError(f"bad ingest setting ({err})", path=path) from err
    except UsageError as err:
        field = err.field
        if path is not None and field is not None and given.get(field) is None \
                and field in (data.get("ingest") or {}):
            # the value came from the config file, not from the command line: say so
            raise UsageError(f"[ingest] {field} = {err.value!r}: {err.problem}",
                             path=path) from None
        raise


def _check_config_types(table: dict[str, Any], path: Path) -> None:
    """Each ``[ingest]`` value of a config file of its field's type: one line naming the file,
    the key, the value and the type expected (unknown keys are reported by the caller)."""
    expected = {f.name: str(f.type) for f in dataclasses.fields(IngestOptions)}
    for key, value in table.items():
        kind = expected.get(key)
        if kind is None or key == "topics":
            continue
        if kind == "float":
            ok, want = isinstance(value, (int, float)) and not isinstance(value, bool), "a number"
        elif kind == "bool":
            ok, want = isinstance(value, bool), "true or false"
        elif kind in ("str", "str | None"):
            ok, want = isinstance(value, str), "a string"
        else:
            continue
        if not ok:
            raise UsageError(f"[ingest] {key} = {value!r}: expected {want}, not "
                             f"{type(value).__name__}", path=path)


def parse_ranges(text: str) -> list[tuple[float, float]]:
    """``"0:12.5,12.5:30,40:"`` -> ``[(0, 12.5), (12.5, 30), (40, inf)]`` [s]."""
    out = []
    for part in text.split(","):
        a, sep, b = part.strip().partition(":")
        try:
            lo = float(a) if a.strip() else 0.0
            hi = float(b) if b.strip() else np.inf
        except ValueError:
            lo = hi = np.nan
        if not sep or not lo < hi:
            raise UsageError(f"--split {text!r}: expected 'gripper' or ranges START:END[,...] "
                             "in seconds")
        out.append((lo, hi))
    return out

