"""The adapted execution: the control loop over selection, transfer, densify, IK and the phase
hold, then timing and measurement; the settings that decide it.

The execution is simulated on a control clock (default 20 Hz, the demonstrations' rate). At each
step the head pose the robot would see is taken from the filtered track, the phase advances by
``dt / T`` (``T`` the mean demonstration duration), the demonstration(s) nearest to the head at that
phase give the waypoint (eq. 2), the waypoint is moved with the head (eqs. 3–10), densified when
it jumps, and solved by IK warm-started from the previous solution and pulled toward the
demonstrated posture at that phase (:mod:`headadapt_cli.waypoint`). If the resulting joint step
would exceed a joint's velocity limit (times ``speed_fraction``) or its acceleration limit, the
phase advance is cut back (Fig. 1: keeping the pose relative to the head has priority over
progressing along the demonstration); if even holding the phase is too fast — the head moved
quicker than the arm can follow — the arm moves toward the target as fast as its limits allow
and the step is flagged ``lagging``.

The steps themselves are pure functions over values in :mod:`headadapt_cli.control`;
:func:`plan_execution` is the loop over them. The steps that take the full advance as they are
(most of a run) are solved and recorded in batches of up to :data:`FULL_RUN_MAX`
(:func:`~headadapt_cli.control.full_steps`), with the person check cut before the first step that
would enter the person's keep-out (:func:`~headadapt_cli.control.clear_full_steps`), the others
one at a time (the phase hold near the person among them): the plan is the step-by-step one.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from headadapt_cli.control import (
    POSTURE_STEP_RAD,
    FarWatch,
    PlanRows,
    StepContext,
    StepLimits,
    StepState,
    choose_step,
    clear_full_steps,
    first_solution,
    full_steps,
    keep_clear,
    next_state,
    record_full_steps,
    record_step,
    try_step,
)
from headadapt_cli.errors import UsageError
from headadapt_cli.headtrack import HeadSampler
from headadapt_cli.index import DemoIndex
from headadapt_cli.metrics import RunSamples
from headadapt_cli.model import HeadTrack, neutral_arm_rad
from headadapt_cli.plan import (
    FLAG_DENSIFIED,
    FLAG_HEAD_STALE,
    FLAG_KEEP_OUT,
    FLAG_LAGGING,
    FLAG_PHASE_HOLD,
    FLAG_UNREACHABLE,
    Plan,
)
from headadapt_cli.ranges import (
    ALPHA,
    CONTROL_RATE_HZ,
    OUTPUT_RATE_HZ,
    POSITIVE,
    Range,
    check_fields,
)
from headadapt_cli.safety import PersonCheck, PersonReport
from headadapt_cli.tasks import TaskParams
from headadapt_cli.timing import TimedTrajectory, time_parameterize
from headadapt_cli.waypoint import Lookahead, waypoint_at

log = logging.getLogger(__name__)

#: phase-hold and lagging spans are logged one line each, at most this many per kind; spans
#: less than ``SPAN_GAP_S`` apart are logged as one
LOGGED_SPANS = 10
SPAN_GAP_S = 0.5
#: steps solved ahead in one batch at first, and at most (the batch doubles while its steps
#: all take the full advance, and shrinks to a quarter after one that does not)
FULL_RUN_FIRST = 8
FULL_RUN_MAX = 64


@dataclass(frozen=True)
class AdaptSettings:
    """Everything that decides an adaptation besides the data. Units: Hz, s, m, rad."""

    params: TaskParams
    control_rate_hz: float = 20.0
    output_rate_hz: float = 100.0
    alpha: float = 0.2
    max_gap_s: float = 0.5
    pos_tol_m: float = 1e-3
    rot_tol_rad: float = 0.01
    max_duration_factor: float = 10.0

    def __post_init__(self) -> None:
        """Every value within its range (:data:`SETTING_RANGES`), else a UsageError naming it."""
        if not isinstance(self.params, TaskParams):
            raise UsageError(f"params must be TaskParams, not {type(self.params).__name__}")
        check_fields(self, SETTING_RANGES)
        if self.control_rate_hz > self.output_rate_hz:
            raise UsageError(f"--control-rate {self.control_rate_hz:g}: must be at most the "
                             f"output rate (--rate {self.output_rate_hz:g} Hz)")


#: field of :class:`AdaptSettings` -> (command-line option, accepted range)
SETTING_RANGES: dict[str, tuple[str, Range]] = {
    "control_rate_hz": ("--control-rate", CONTROL_RATE_HZ),
    "output_rate_hz": ("--rate", OUTPUT_RATE_HZ),
    "alpha": ("--alpha", ALPHA),
    "max_gap_s": ("--max-gap", POSITIVE),
    "pos_tol_m": ("pos_tol_m", POSITIVE),
    "rot_tol_rad": ("rot_tol_rad", POSITIVE),
    "max_duration_factor": ("max_duration_factor", Range(1.0, 1000.0)),
}


@dataclass(frozen=True)
class AdaptOverrides:
    """What a user chose for one run; ``None`` keeps the task preset's value (the index's for β
    and k) or :class:`AdaptSettings`' default. Field names and units as in :class:`TaskParams`
    and :class:`AdaptSettings`."""

    beta_m_per_rad: float | None = None
    knn_k: int | None = None
    hysteresis_m: float | None = None
    tf_midpoint_m: float | None = None
    tf_slope_per_m: float | None = None
    task_point_ee_m: tuple[float, float, float] | None = None
    task_point_head_m: tuple[float, float, float] | None = None
    accel_limit_rad_s2: float | None = None
    speed_fraction: float | None = None
    alpha: float | None = None
    max_gap_s: float | None = None
    output_rate_hz: float | None = None
    control_rate_hz: float | None = None

    def or_defaults(self, **defaults: Any) -> AdaptOverrides:
        """A copy with ``defaults`` for the fields left ``None`` (e.g. the index's β and k)."""
        return dataclasses.replace(self, **{name: value for name, value in defaults.items()
                                            if getattr(self, name) is None})

    def task_params(self, preset: TaskParams) -> TaskParams:
        """``preset`` with the task-parameter overrides applied (checked as any TaskParams)."""
        return preset.replace(**{name: getattr(self, name) for name in _PARAM_OVERRIDES})

    def settings(self, params: TaskParams) -> AdaptSettings:
        """:class:`AdaptSettings` for ``params`` with the setting overrides applied (checked)."""
        chosen = {name: getattr(self, name) for name in _SETTING_OVERRIDES}
        return AdaptSettings(params=params, **{k: v for k, v in chosen.items() if v is not None})


_SETTING_OVERRIDES = ("alpha", "max_gap_s", "output_rate_hz", "control_rate_hz")
_PARAM_OVERRIDES = tuple(f.name for f in dataclasses.fields(AdaptOverrides)
                         if f.name not in _SETTING_OVERRIDES)


def step_context(index: DemoIndex, settings: AdaptSettings, kin) -> StepContext:
    """The shared values of one plan's control steps (``kin`` an ArmKinematics)."""
    params = settings.params
    dt = 1.0 / settings.control_rate_hz
    a_lim = kin.accel_limit_rad_s2(params.accel_limit_rad_s2)
    limits = StepLimits(dt, kin.velocity_limit_rad_s * params.speed_fraction, a_lim, a_lim * dt,
                        kin.lower_rad, kin.upper_rad)
    ik_options = {"pos_tol_m": settings.pos_tol_m, "rot_tol_rad": settings.rot_tol_rad,
                  "posture_step_rad": POSTURE_STEP_RAD}
    return StepContext(index, params, kin, ik_options, dt / float(np.mean(index.duration_s)),
                       limits)


def plan_execution(index: DemoIndex, sampler: HeadSampler, settings: AdaptSettings, kin,
                   progress: Callable[[float], None] | None = None, source: str = "",
                   person: PersonCheck | None = None) -> Plan:
    """Simulate the adapted execution (see the module docstring); ``kin`` is an ArmKinematics.
    With ``person``, a step that would enter the person's keep-out holds the phase instead
    where that keeps out of it, and is flagged ``keep_out`` where it does not.

    Raises UnreachableError (naming ``source``, the head track) when the target stays farther
    than :data:`~headadapt_cli.control.FAR_OUTSIDE_M` beyond the arm's reach for
    :data:`~headadapt_cli.control.GIVE_UP_S`: the head left the workspace, and following it would
    only cost time."""
    ctx = step_context(index, settings, kin)
    dt = ctx.limits.dt_s
    T_nom = float(np.mean(index.duration_s))
    last_step = int(math.ceil(settings.max_duration_factor * T_nom / dt))
    # the head the robot sees at every control step, and how old that sample is [s]
    heads, ages = sampler.at(np.arange(last_step + 1) * dt)
    stale = np.where(ages > settings.max_gap_s, FLAG_HEAD_STALE, 0)
    first = waypoint_at(index, 0.0, heads[0], ctx.params)
    ik = first_solution(kin, first, pos_tol_m=settings.pos_tol_m,
                         rot_tol_rad=settings.rot_tol_rad)
    rows = PlanRows()
    rows.add(0.0, 0.0, ik.q_rad, first, heads[0], ik, int(stale[0]), 0)
    state = StepState(phase=0.0, T_base_head=heads[0], current=int(first.ids[0]),
                      prev_target=first.T_base_ee_target, q_rad=ik.q_rad,
                      v_rad_s=np.zeros(kin.n_joints))
    ahead = Lookahead(index, heads, ctx.params, ctx.phase_step, last_step)
    far, completed = FarWatch(), False
    run = FULL_RUN_FIRST
    batched = batches = cut = 0
    step = 1
    while step <= last_step:
        # the steps that take the full advance as they are, in one batch, up to the first that
        # would enter the person's keep-out
        batch, phases, k = ahead.ahead(step, state.phase, state.current)
        taken = full_steps(ctx, state, batch, phases, k, run)
        if person is not None and taken.count:
            solved = taken.count
            taken = clear_full_steps(taken, batch, heads[step:step + taken.count],
                                     person.steps_clear)
            cut += taken.count < solved
        if taken.count:
            steps = np.arange(step, step + taken.count)
            state = record_full_steps(state, taken, batch, phases, rows, steps * dt,
                                      heads[steps], stale[steps])
            if progress is not None:
                for phase in phases[k:k + taken.count]:
                    progress(float(phase))
            step += taken.count
            batched, batches = batched + taken.count, batches + 1
            if state.phase >= 1.0:
                completed = True
                break
        # longer batches while they hold, shorter after a deviation (its IK is redone)
        run = (min(FULL_RUN_MAX, 2 * run) if taken.count == taken.solved
               else max(1, run // 4))
        if taken.count and taken.count == taken.solved:
            continue
        if step > last_step:
            break
        # the step after the batch deviates (or none was taken): one at a time
        t = step * dt
        state = dataclasses.replace(state, T_base_head=heads[step])
        full = try_step(ctx, state, 1.0, *ahead.get(step, state.phase, state.current))
        chosen, held = choose_step(ctx, state, full)
        if person is not None:
            chosen, held, inside = keep_clear(ctx, state, chosen, held,
                                              person.step_clear_for(chosen.waypoint))
        else:
            inside = False
        flags = (int(stale[step]) | (FLAG_PHASE_HOLD if held else 0)
                 | (FLAG_KEEP_OUT if inside else 0))
        chosen, worst, lagging = record_step(ctx, state, chosen, flags, rows, t, heads[step])
        far = far.after(worst, t, source)
        state = next_state(state, chosen, far=far.since_s is not None)
        if progress is not None:
            progress(state.phase)
        step += 1
        if state.phase >= 1.0 and not lagging:
            completed = True
            break
    plan = rows.plan(completed)
    log.debug("%d of %d control step(s) taken in %d batch(es) at the full advance, the others "
              "one at a time%s", batched, len(plan.t_s) - 1, batches,
              "" if person is None else
              f"; {cut} batch(es) cut before a step that would enter the person's keep-out")
    _log_plan(plan, dt)
    return plan


def spans(mask: np.ndarray, max_gap: int = 0) -> list[tuple[int, int]]:
    """``(first, last)`` indices of the runs of True in ``mask``, runs at most ``max_gap``
    False entries apart joined into one."""
    edges = np.diff(np.concatenate([[0], np.asarray(mask, dtype=np.int8), [0]]))
    runs: list[tuple[int, int]] = []
    for first, last in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1):
        if runs and first - runs[-1][1] - 1 <= max_gap:
            runs[-1] = (runs[-1][0], int(last))
        else:
            runs.append((int(first), int(last)))
    return runs


def _log_plan(plan: Plan, dt: float) -> None:
    """What the control loop decided, at INFO: holds and lagging (one line per span, spans
    closer than :data:`SPAN_GAP_S` joined), unreachable waypoints, densified steps, completion."""
    for bit, what in ((FLAG_PHASE_HOLD, "phase held or slowed"),
                      (FLAG_LAGGING, "lagging (the arm at its speed limits)"),
                      (FLAG_KEEP_OUT, "inside the person's keep-out (holding did not avoid it)")):
        flagged = (plan.flags & bit) != 0
        runs = spans(flagged, int(SPAN_GAP_S / dt))
        for first, last in runs[:LOGGED_SPANS]:
            log.info("%s from t=%.2f s to t=%.2f s (%d of %d step(s))", what, plan.t_s[first],
                     plan.t_s[last], np.count_nonzero(flagged[first:last + 1]),
                     last - first + 1)
        if len(runs) > LOGGED_SPANS:
            log.info("%s: %d more span(s), %d step(s) in all", what, len(runs) - LOGGED_SPANS,
                     np.count_nonzero(flagged))
    bad = np.flatnonzero(plan.flags & FLAG_UNREACHABLE)
    if bad.size:
        log.info("%d waypoint(s) unreachable, the first at t=%.2f s (residual %.1f mm)", bad.size,
                 plan.t_s[bad[0]], plan.ik_pos_err_m[bad[0]] * 1e3)
    densified = np.flatnonzero(plan.flags & FLAG_DENSIFIED)
    if densified.size:
        log.info("%d control step(s) densified (%d pose(s) inserted)", densified.size,
                 int(np.sum(plan.inserted)))
    log.info("plan: %d control step(s) over %.2f s, phase %.3f reached%s", len(plan.t_s),
             plan.t_s[-1], plan.phase[-1], "" if plan.completed else " (not completed)")


@dataclass(frozen=True)
class AdaptResult:
    """A plan, its timed trajectory and what was measured on it."""

    plan: Plan
    timed: TimedTrajectory   # the active arm's joints at the output rate
    q_all_rad: np.ndarray    # (M, J) every arm at the output samples (robot.all_joint_names)
    gripper_pct: np.ndarray  # (M, A) one per arm
    T_base_ee_achieved: np.ndarray  # (M, 7) FK of the output joints
    arm: str
    settings: AdaptSettings
    metrics: dict
    samples: RunSamples      # the plan at every output sample
    t_origin_ns: int = 0     # the head track's first time in its own clock: the run's start
    person: PersonReport | None = None   # the person check at every output sample, if made


def _log_settings(settings: AdaptSettings, arm: str) -> None:
    p = settings.params
    log.info("task %s, %s arm: beta %g m/rad, k %d, hysteresis %g m, TF midpoint %g m and "
             "slope %g 1/m, task points ee %s m / head %s m, accel limit %g rad/s², speed "
             "fraction %g", p.name, arm, p.beta_m_per_rad, p.knn_k, p.hysteresis_m,
             p.tf_midpoint_m, p.tf_slope_per_m, p.task_point_ee_m, p.task_point_head_m,
             p.accel_limit_rad_s2, p.speed_fraction)
    log.info("head filter alpha %g, restarted after gaps > %g s; control %g Hz, output %g Hz",
             settings.alpha, settings.max_gap_s, settings.control_rate_hz,
             settings.output_rate_hz)


def adapt(index: DemoIndex, track: HeadTrack, settings: AdaptSettings, kin,
          progress: Callable[[float], None] | None = None,
          truth: HeadTrack | None = None, person: PersonCheck | None = None) -> AdaptResult:
    """Adapt ``index``'s demonstrations to ``track``: plan, time, and measure (task metrics
    against ``truth``, the true head track, when given). With ``person`` the plan keeps out
    of the person's keep-out where holding the phase can, the timing keeps the near-face speed
    cap, and every output sample is checked (:mod:`headadapt_cli.safety`)."""
    _log_settings(settings, index.arm)
    sampler = HeadSampler.from_track(track, settings.alpha, settings.max_gap_s)
    plan = plan_execution(index, sampler, settings, kin, progress, track.source, person)
    return result_of_plan(index, track, plan, settings, kin, truth, person)


def result_of_plan(index: DemoIndex, track: HeadTrack, plan: Plan, settings: AdaptSettings, kin,
                   truth: HeadTrack | None = None,
                   person: PersonCheck | None = None) -> AdaptResult:
    """A plan (the method's, or a baseline's) timed within the joint limits (and, with
    ``person``, the near-face speed cap) and measured: the idle arm, grippers, FK, the run
    figures (task metrics against ``truth`` when given), the person check of every output
    sample."""
    from headadapt_cli.metrics import run_metrics, run_samples

    min_segment_s = (None if person is None or len(plan.t_s) < 2
                     else person.segment_min_s(plan.q_arm_rad, plan.T_base_head))
    timed = time_parameterize(plan.t_s, plan.q_arm_rad, kin.velocity_limit_rad_s,
                              kin.accel_limit_rad_s2(settings.params.accel_limit_rad_s2),
                              settings.output_rate_hz, min_segment_s=min_segment_s)
    # the robot's other arms (Baxter's idle arm) hold the posture their demonstration recorded
    # at the start
    robot = index.robot
    first = int(plan.selected[0, 0])
    M = len(timed.t_s)
    q_all = np.empty((M, len(robot.all_joint_names)))
    for other in robot.arm_names:
        if other == index.arm:
            continue
        q_idle = index.q_rad[first, 0, robot.arm_slice(other)]
        if not np.isfinite(q_idle).all():
            q_idle = neutral_arm_rad(other, robot)   # an idle arm the demonstration did not record
        q_all[:, robot.arm_slice(other)] = q_idle
    q_all[:, robot.arm_slice(index.arm)] = timed.q_rad
    grip = plan.gripper_pct[timed.knot]
    grip = np.where(np.isfinite(grip), grip, 100.0)
    achieved = kin.fk_batch(timed.q_rad)
    samples = run_samples(plan, timed, achieved, settings.params.task_point_ee)
    metrics = run_metrics(index, track, plan, timed, achieved, kin, settings, samples, truth)
    report = None
    if person is not None:
        report = person.check(timed.t_s, timed.q_rad, samples.T_base_head, T_base_tool=achieved,
                              selected=plan.selected[timed.knot],
                              weights=plan.weights[timed.knot],
                              T_head_ee_demo=samples.T_head_ee_demo)
        figures = report.metrics(person.limits, person.zone)
        metrics["metrics"].update(figures["metrics"])
        metrics["person"] = figures["person"]
        if report.first is not None:
            log.info("person check: first violation %s", report.first.describe())
    else:
        metrics["person"] = {"checked": False}
    return AdaptResult(plan=plan, timed=timed, q_all_rad=q_all, gripper_pct=grip,
                       T_base_ee_achieved=achieved, arm=index.arm, settings=settings,
                       metrics=metrics, samples=samples, t_origin_ns=int(track.t_origin_ns),
                       person=report)
