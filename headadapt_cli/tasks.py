"""Task presets (book, video, bottle): selection, translation-factor and limit parameters.

Every field can be overridden from the command line. The translation factor (eq. 8) is evaluated
on the distance between a *task point* on the tool (``task_point_ee_m``, in the ``ee`` frame) and
a task point on the head (``task_point_head_m``, in the ``head`` frame): with both at the origin
this is the paper's end-effector-to-head-centre distance. Presets choose ``d̂`` and ``k`` so that TF
is 0.9975 where the task is performed (book 0.35 m from the eyes, camera 0.5 m from the face,
bottle 1 cm from the mouth) and about 0.1 some 20 cm farther out, where the approach starts:
the arm leaves as demonstrated and follows the head ever more closely as it nears it, over the
whole approach rather than in a sudden sweep.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from headadapt_cli import taskmetrics
from headadapt_cli.errors import UsageError
from headadapt_cli.ranges import (
    ANY_FINITE,
    FRACTION,
    KNN_K,
    NON_NEGATIVE,
    POSITIVE,
    Range,
    check_fields,
    check_point,
)
from headadapt_cli.taskmetrics import TaskMetric

#: field of :class:`TaskParams` -> (command-line option, accepted range)
PARAM_RANGES: dict[str, tuple[str, Range]] = {
    "beta_m_per_rad": ("--beta", NON_NEGATIVE),
    "knn_k": ("--k", KNN_K),
    "hysteresis_m": ("--hysteresis", NON_NEGATIVE),
    "tf_slope_per_m": ("--tf-slope", ANY_FINITE),
    "tf_midpoint_m": ("--tf-midpoint", ANY_FINITE),
    "accel_limit_rad_s2": ("--accel-limit", POSITIVE),
    "speed_fraction": ("--speed-fraction", FRACTION),
    "densify_step_m": ("densify_step_m", POSITIVE),
    "densify_step_rad": ("densify_step_rad", POSITIVE),
}
#: task points are on the tool or the head: within this distance of its frame's origin [m]
TASK_POINT_LIMIT_M = 2.0


@dataclass(frozen=True)
class TaskParams:
    """Parameters of one adaptation. Units: m, rad, s."""

    name: str
    beta_m_per_rad: float = 0.1
    knn_k: int = 1
    hysteresis_m: float = 0.0
    tf_slope_per_m: float = 40.0
    tf_midpoint_m: float = 0.6
    task_point_ee_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    task_point_head_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_limit_rad_s2: float = 8.0
    speed_fraction: float = 0.9
    densify_step_m: float = 0.01
    densify_step_rad: float = 0.05
    description: str = ""

    def __post_init__(self) -> None:
        """Every value within its range (:data:`PARAM_RANGES`), else a UsageError naming it."""
        check_fields(self, PARAM_RANGES)
        check_point("--task-point-ee", self.task_point_ee_m, TASK_POINT_LIMIT_M)
        check_point("--task-point-head", self.task_point_head_m, TASK_POINT_LIMIT_M)

    def replace(self, **overrides: Any) -> TaskParams:
        """A copy with the non-``None`` overrides applied (checked as any TaskParams)."""
        changes = {k: v for k, v in overrides.items() if v is not None}
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise UsageError(f"unknown task parameter(s): {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **changes)

    @property
    def task_point_ee(self) -> np.ndarray:
        return np.asarray(self.task_point_ee_m, dtype=float)

    @property
    def task_point_head(self) -> np.ndarray:
        return np.asarray(self.task_point_head_m, dtype=float)


@dataclass(frozen=True)
class TaskSpec:
    """One task, defined once: its adaptation parameters (task points, TF, β, k: ``params``, the
    defaults every option overrides), how it is judged (``metric``: figures with numeric
    targets, whether they need the hand camera; ``None``: no task metric) and, for the
    simulator, how far the tool's task point is from the head's along the gaze when the task
    is done (``sim_distance_m``; ``None``: not simulated). Adapt, metrics, report and simulator
    all derive from it: a new task is one entry of :data:`TASKS`."""

    params: TaskParams
    metric: TaskMetric | None = None
    sim_distance_m: float | None = None

    @property
    def name(self) -> str:
        return self.params.name

    @property
    def needs_hand_camera(self) -> bool:
        return self.metric is not None and self.metric.needs_hand_camera


#: The paper's three tasks. Task points: book centre 10 cm along the gripper's z and the eyes'
#: centre; Baxter's hand camera (``<side>_hand_camera_link`` in the gripper frame) and the face
#: centre; the bottle's mouth 15 cm along z and the mouth.
TASKS: dict[str, TaskSpec] = {spec.name: spec for spec in (
    TaskSpec(TaskParams(
        name="book", tf_midpoint_m=0.50, tf_slope_per_m=40.0,
        task_point_ee_m=(0.0, 0.0, 0.10), task_point_head_m=(0.085, 0.0, 0.03),
        description="hold a book open at reading distance, facing the eyes"),
        taskmetrics.BOOK, sim_distance_m=0.35),
    TaskSpec(TaskParams(
        name="video", tf_midpoint_m=0.65, tf_slope_per_m=40.0,
        task_point_ee_m=(0.0383, 0.012, -0.1423), task_point_head_m=(0.09, 0.0, 0.0),
        description="keep the wrist camera pointed at the face"),
        taskmetrics.VIDEO, sim_distance_m=0.50),
    TaskSpec(TaskParams(
        name="bottle", tf_midpoint_m=0.165, tf_slope_per_m=40.0,
        task_point_ee_m=(0.0, 0.0, 0.15), task_point_head_m=(0.09, 0.0, -0.05),
        description="bring the bottle's mouth close to the person's mouth"),
        taskmetrics.BOTTLE, sim_distance_m=0.010),
    TaskSpec(TaskParams(name="generic", description="head-centre distance, d̂ = 0.6 m")),
)}
#: task -> its default parameters
PRESETS: dict[str, TaskParams] = {name: spec.params for name, spec in TASKS.items()}
#: the tasks the simulator can teach
SIM_TASKS: tuple[str, ...] = tuple(n for n, s in TASKS.items() if s.sim_distance_m is not None)


def task_spec(name: str) -> TaskSpec:
    """The task called ``name``."""
    try:
        return TASKS[name]
    except KeyError:
        raise UsageError(f"unknown task {name!r}; presets: {', '.join(TASKS)}") from None


def task_params(name: str) -> TaskParams:
    """The default parameters of the task called ``name``."""
    return task_spec(name).params
