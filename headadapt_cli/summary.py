"""The run summary (``summary.json``, schema ``headadapt.summary/1``) as one typed value.

``adapt`` produces a :class:`RunSummary` and writes :meth:`RunSummary.to_json`; ``report`` reads
it back with :meth:`RunSummary.from_json`. The sections a program reads field by field
(inputs, settings, clock) are dataclasses; the figures (``metrics``: flat name -> number, the
names ``report --fail-on`` uses; ``task_metrics``; IK, head-track, waypoint and timing counts)
stay mappings keyed by figure name.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from headadapt_cli.errors import HeadadaptError, SchemaError

SUMMARY_SCHEMA = "headadapt.summary/1"


@dataclass(frozen=True)
class RunInputs:
    """What a run read: absolute paths, the options that read the head, the demonstrations."""

    index: str | None = None
    head_track: str | None = None
    truth: str | None = None
    head_topic: str | None = None
    head_source: str | None = None
    truth_topic: str | None = None
    urdf: str | None = None
    demonstrations: tuple[str, ...] = ()


@dataclass(frozen=True)
class RunClock:
    """How the run's times relate to its inputs' clocks: outputs are stamped in the head
    track's clock from ``head_track_origin_ns``; ``truth_alignment`` how the truth was put in it
    (:meth:`headadapt_cli.clock.Alignment.to_dict`), or ``None``."""

    stamps: str = "head track"
    head_track_origin_ns: int = 0
    truth_alignment: dict[str, Any] | None = None


@dataclass(frozen=True)
class RunSummary:
    """Everything summary.json says of one adapted run (see the README's data model)."""

    metrics: dict[str, Any]
    task_metrics: dict[str, Any] | None = None
    head_track: dict[str, Any] = field(default_factory=dict)
    ik: dict[str, Any] = field(default_factory=dict)
    joint_speed_max_fraction: dict[str, Any] = field(default_factory=dict)
    waypoints: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, Any] = field(default_factory=dict)
    person: dict[str, Any] = field(default_factory=dict)   # the person check ({} : older file)
    version: str = ""
    inputs: RunInputs = field(default_factory=RunInputs)
    arm: str = "left"
    #: the robot (:meth:`~headadapt_cli.robot.RobotSpec.record`: name, URDF, its SHA-256, arms)
    robot: dict[str, Any] | None = None
    task: str = "generic"
    settings: Any = None  # headadapt_cli.adapt.AdaptSettings (None: the file had none)
    clock: RunClock = field(default_factory=RunClock)
    plots: tuple[str, ...] = ()
    #: a baseline's run: its name, demonstration and own settings (None: the method's run)
    baseline: dict[str, Any] | None = None

    @property
    def spec(self):
        """The run's TaskSpec, or None for a task this headadapt does not define."""
        from headadapt_cli.tasks import TASKS

        return TASKS.get(self.task)

    @property
    def params(self):
        """The task parameters the run used (a TaskParams; the task's defaults if unknown)."""
        from headadapt_cli.tasks import TaskParams

        if self.settings is not None:
            return self.settings.params
        return self.spec.params if self.spec is not None else TaskParams(name=self.task)

    def replace(self, **changes: Any) -> RunSummary:
        return dataclasses.replace(self, **changes)

    def to_json(self) -> dict[str, Any]:
        """The summary.json object (keys in the order the file has always had them)."""
        out: dict[str, Any] = {
            "schema": SUMMARY_SCHEMA, "metrics": self.metrics, "task_metrics": self.task_metrics,
            "head_track": self.head_track, "ik": self.ik,
            "joint_speed_max_fraction": self.joint_speed_max_fraction,
            "waypoints": self.waypoints, "timing": self.timing, "person": self.person,
            "version": self.version,
            "inputs": {**dataclasses.asdict(self.inputs),
                       "demonstrations": list(self.inputs.demonstrations)},
            "arm": self.arm,
            **({"robot": self.robot} if self.robot is not None else {}),
            "settings": ({**dataclasses.asdict(self.settings), "task": self.task}
                         if self.settings is not None else {"task": self.task}),
            "clock": dataclasses.asdict(self.clock),
        }
        if self.plots:
            out["plots"] = list(self.plots)
        if self.baseline is not None:
            out["baseline"] = self.baseline
        return out

    @classmethod
    def from_json(cls, obj: Any, source: object = "summary.json") -> RunSummary:
        """Read a summary.json object; a file of another schema or shape is a SchemaError
        naming ``source``. Sections a /1 file written by an older headadapt lacks take their
        defaults."""
        if not isinstance(obj, dict) or obj.get("schema") != SUMMARY_SCHEMA:
            got = obj.get("schema") if isinstance(obj, dict) else type(obj).__name__
            raise SchemaError(f"summary schema is {got!r}, expected {SUMMARY_SCHEMA!r}",
                              path=source)
        if not isinstance(obj.get("metrics"), dict):
            raise SchemaError("summary.json has no 'metrics' object", path=source)
        try:
            raw_settings = dict(obj.get("settings") or {})
            task = str(raw_settings.pop("task", "generic"))
            return cls(
                metrics=obj["metrics"], task_metrics=obj.get("task_metrics"),
                head_track=dict(obj.get("head_track") or {}), ik=dict(obj.get("ik") or {}),
                joint_speed_max_fraction=dict(obj.get("joint_speed_max_fraction") or {}),
                waypoints=dict(obj.get("waypoints") or {}),
                timing=dict(obj.get("timing") or {}), person=dict(obj.get("person") or {}),
                version=str(obj.get("version", "")),
                inputs=_inputs(obj.get("inputs") or {}), arm=str(obj.get("arm", "left")),
                robot=obj.get("robot"),
                task=task, settings=_settings(raw_settings, task),
                clock=RunClock(**(obj.get("clock") or {})),
                plots=tuple(obj.get("plots") or ()),
                baseline=dict(obj["baseline"]) if obj.get("baseline") is not None else None)
        except HeadadaptError as err:
            raise SchemaError(f"summary.json settings out of range ({err})", path=source) from err
        except (TypeError, ValueError, AttributeError) as err:
            raise SchemaError(f"summary.json is not of its schema ({err})", path=source) from err


def _inputs(raw: dict) -> RunInputs:
    names = {f.name for f in dataclasses.fields(RunInputs)}
    given = {k: v for k, v in raw.items() if k in names}
    given["demonstrations"] = tuple(given.get("demonstrations") or ())
    return RunInputs(**given)


def _settings(raw: dict, task: str):
    """The AdaptSettings of the file (``None`` when it has no parameters)."""
    from headadapt_cli.adapt import AdaptSettings
    from headadapt_cli.tasks import TaskParams

    if "params" not in raw:
        return None
    fields = {f.name for f in dataclasses.fields(TaskParams)}
    params: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v
                              for k, v in raw.pop("params").items() if k in fields}
    settings = {f.name for f in dataclasses.fields(AdaptSettings)} - {"params"}
    return AdaptSettings(params=TaskParams(**{"name": task, **params}),
                         **{k: v for k, v in raw.items() if k in settings})
