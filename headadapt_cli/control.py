"""One control step of the adapted execution as pure steps over values.

A step is a choice among :class:`StepCandidate` values, each the result of :func:`try_step`
(advance the phase by a fraction of a full step, take the waypoint, densify, solve IK): the full
advance when it keeps within the joint limits; else the slowed or held phase
(:func:`choose_step`: the phase-advance fraction search, then the hold, METHOD.md step 8); then,
when no candidate keeps within the limits, the catch-up toward the chosen solution
(:func:`lag_step`). :class:`FarWatch` stops a run whose target stays far out of reach.
The loop over the steps is :func:`headadapt_cli.adapt.plan_execution`; the steps that take the
full advance as they are (most of a run) it takes in batches (:func:`full_steps`, cut before the
first that would enter the person's keep-out by :func:`clear_full_steps`,
:func:`record_full_steps`), with the same answers as step by step. Units: s, rad, rad/s, m.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from headadapt_cli.errors import UnreachableError
from headadapt_cli.geometry import dot_last, norm_last
from headadapt_cli.index import DemoIndex
from headadapt_cli.plan import FLAG_DENSIFIED, FLAG_LAGGING, FLAG_UNREACHABLE, Plan
from headadapt_cli.tasks import TaskParams
from headadapt_cli.waypoint import Waypoint, WaypointBatch, densify, waypoint_at

if TYPE_CHECKING:
    from headadapt_cli.kinematics import ArmKinematics, ChainedIK

log = logging.getLogger(__name__)

#: the pull toward the demonstrated posture moves the arm in its null space by at most this
#: much [rad] per solve, so a switch between demonstrations drifts the elbow instead of yanking it
POSTURE_STEP_RAD = 0.004
#: hold the phase when that cuts the limit violation of the step to below this fraction
HOLD_GAIN = 0.8
#: a joint this far [rad] from the step's solution means the arm is catching up: hold the phase
CATCH_UP_RAD = 0.1
#: control steps the phase may stay held before the arm is sent on regardless (1 s at 20 Hz)
MAX_HOLD_STEPS = 20
#: an IK residual this large [m] means the target is far outside the arm's reach, not near its
#: edge; when that lasts ``GIVE_UP_S`` of control time the run stops (UnreachableError)
FAR_OUTSIDE_M = 1.0
GIVE_UP_S = 2.0


@dataclass(frozen=True)
class StepLimits:
    """The joint limits a control step of ``dt_s`` [s] keeps: velocity ``v_max_rad_s`` (URDF times
    ``speed_fraction``), acceleration ``a_max_rad_s2``, velocity change per step ``dv_max_rad_s``
    (``a_max · dt``), positions ``lower_rad``..``upper_rad``; each (7,)."""

    dt_s: float
    v_max_rad_s: np.ndarray
    a_max_rad_s2: np.ndarray
    dv_max_rad_s: np.ndarray
    lower_rad: np.ndarray
    upper_rad: np.ndarray

    def violation(self, v_new_rad_s: np.ndarray, v_rad_s: np.ndarray) -> float:
        """Largest ratio of a joint's velocity or velocity change to its limit (≤ 1: feasible)."""
        return _violation(v_new_rad_s, v_rad_s, self.v_max_rad_s, self.dv_max_rad_s)


@dataclass(frozen=True)
class StepContext:
    """What every control step of one plan shares: the demonstrations, the task, the arm's
    kinematics and IK options, the phase advanced by a full step, the limits."""

    index: DemoIndex
    params: TaskParams
    kin: ArmKinematics
    ik_options: dict
    phase_step: float
    limits: StepLimits


@dataclass(frozen=True)
class StepState:
    """The plan before a control step: phase, head pose seen, demonstration chosen, previous
    target, joints [rad] and joint velocity [rad/s], control steps the phase has stayed held, and
    whether the previous target was far out of reach (then no densifying toward this one)."""

    phase: float
    T_base_head: np.ndarray
    current: int | None
    prev_target: np.ndarray
    q_rad: np.ndarray
    v_rad_s: np.ndarray
    held_steps: int = 0
    far: bool = False


@dataclass(frozen=True)
class StepCandidate:
    """One candidate control step: the ``phase`` it advances to, its ``waypoint``, the densified
    targets from the previous one (``chain``, (P, 7)), the joint solution at each (``q_rad``, P ×
    (7,)) with its IK result (``ik_results``) and the joint velocity of the step (``v_rad_s``)."""

    phase: float
    waypoint: Waypoint
    chain: np.ndarray
    q_rad: tuple[np.ndarray, ...]
    ik_results: tuple
    v_rad_s: np.ndarray

    @property
    def q_end_rad(self) -> np.ndarray:
        return self.q_rad[-1]

    def worst_ik(self):
        """The IK result of the step: the first failure, else the largest residual."""
        return max(self.ik_results, key=lambda r: (not r.ok, r.pos_err_m))


@dataclass(frozen=True)
class FarWatch:
    """Since when [s] (``None``: not) the target has been far out of the arm's reach, and the
    worst IK residual [m] over that span."""

    since_s: float | None = None
    worst_m: float = 0.0

    def after(self, worst_ik, t_s: float, source: str) -> FarWatch:
        """The watch after a step at ``t_s`` whose IK gave ``worst_ik``; raises UnreachableError
        (naming ``source``) once the target has stayed far out of reach for :data:`GIVE_UP_S`."""
        if worst_ik.ok or worst_ik.pos_err_m <= FAR_OUTSIDE_M:   # NaN counts as far
            if self.since_s is not None:
                log.info("t=%.2f s: the target is back within %g m of the arm's reach",
                         t_s, FAR_OUTSIDE_M)
            return FarWatch()
        if self.since_s is None:
            log.info("t=%.2f s: the target is more than %g m out of the arm's reach; the run "
                     "stops if it stays so for %g s", t_s, FAR_OUTSIDE_M, GIVE_UP_S)
        since_s = t_s if self.since_s is None else self.since_s
        worst_m = max(self.worst_m, float(worst_ik.pos_err_m))
        if t_s - since_s >= GIVE_UP_S - 1e-9:
            raise UnreachableError(
                f"the target stayed more than {FAR_OUTSIDE_M:g} m out of the arm's reach "
                f"from t={since_s:.2f} s to t={t_s:.2f} s (worst {worst_m:.3g} m): the "
                "head left the reachable workspace; stopped, nothing written", path=source)
        return FarWatch(since_s, worst_m)


def try_step(ctx: StepContext, state: StepState, fraction: float,
             waypoint: Waypoint | None = None, phase: float | None = None) -> StepCandidate:
    """One candidate step: advance the phase by ``fraction`` of a full step (or to ``phase``),
    take its waypoint (or ``waypoint``), densify from the previous target and solve IK along the
    way, warm-started from the state's joints."""
    params = ctx.params
    if phase is None:
        phase = min(1.0, state.phase + fraction * ctx.phase_step)
    if waypoint is None:
        waypoint = waypoint_at(ctx.index, phase, state.T_base_head, params, state.current)
    chain = (waypoint.T_base_ee_target[None] if state.far else
             densify(state.prev_target, waypoint.T_base_ee_target, params.densify_step_m,
                     params.densify_step_rad))
    q_solutions, ik_results, q_rad = [], [], state.q_rad
    for T_base_ee in chain:
        result = ctx.kin.solve(T_base_ee, q_rad, waypoint.q_posture_rad, **ctx.ik_options)
        q_rad = result.q_rad
        q_solutions.append(q_rad)
        ik_results.append(result)
    return StepCandidate(phase, waypoint, chain, tuple(q_solutions), tuple(ik_results),
                         (q_rad - state.q_rad) / ctx.limits.dt_s)


def slowed_candidates(ctx: StepContext, state: StepState,
                      full: StepCandidate) -> list[StepCandidate]:
    """The candidates when the full advance ``full`` is too fast: ``[full, held phase, slowed…]``.

    The phase-advance fraction is searched from the joint velocity taken as linear in it between
    the held phase and the full advance (:func:`_feasible_fraction`); when IK says otherwise the
    fraction is halved, up to three tries."""
    limits = ctx.limits
    held = try_step(ctx, state, 0.0)
    tried = [full, held]
    fraction = _feasible_fraction(held.v_rad_s, full.v_rad_s, state.v_rad_s, limits.v_max_rad_s,
                                  limits.dv_max_rad_s)
    for _ in range(3):
        if fraction <= 0.0:
            break
        tried.append(try_step(ctx, state, fraction))
        if limits.violation(tried[-1].v_rad_s, state.v_rad_s) <= 1.0:
            break
        fraction *= 0.5
    return tried


def choose_slowed(tried: list[StepCandidate], state: StepState,
                  limits: StepLimits) -> tuple[StepCandidate, bool]:
    """Among :func:`slowed_candidates`, the step to take and whether it counts as a phase hold."""
    full, held = tried[0], tried[1]

    def violation(candidate: StepCandidate) -> float:
        return limits.violation(candidate.v_rad_s, state.v_rad_s)

    feasible = [c for c in tried[1:] if violation(c) <= 1.0]
    if state.held_steps >= MAX_HOLD_STEPS:
        # held long enough with the arm at rest: a jump of the IK branch ahead cannot be
        # approached by holding; go toward it within the limits
        return full, True
    if feasible:
        return max(feasible, key=lambda c: c.phase), True
    if (np.max(np.abs(full.q_end_rad - state.q_rad)) > CATCH_UP_RAD
            or violation(held) < HOLD_GAIN * violation(full)):
        # the arm is far behind (the head moved away), or the phase's progress is what is too
        # fast: hold the phase and catch up (Fig. 1)
        return held, True
    # holding would not help (the head alone moves, or jitters, faster than the arm may
    # follow): keep the phase going and follow within the limits
    return full, False


def choose_step(ctx: StepContext, state: StepState,
                full: StepCandidate) -> tuple[StepCandidate, bool]:
    """The step to take given the full advance ``full``, and whether the phase was held."""
    if ctx.limits.violation(full.v_rad_s, state.v_rad_s) > 1.0 and state.phase < 1.0:
        return choose_slowed(slowed_candidates(ctx, state, full), state, ctx.limits)
    return full, False


def keep_clear(ctx: StepContext, state: StepState, chosen: StepCandidate, held: bool,
               clear: Callable[[np.ndarray, np.ndarray], bool]
               ) -> tuple[StepCandidate, bool, bool]:
    """Fig. 1 for the person: when ``chosen`` would put the arm inside the person's keep-out
    (``clear(q_rad, T_base_head)`` false), hold the phase instead if that keeps out of it —
    for at most :data:`MAX_HOLD_STEPS` in a row, as every hold: a person who stays in the way
    is not waited for. Returns the step, whether the phase was held, and whether the step
    stays inside the keep-out (to be flagged)."""
    if clear(chosen.q_end_rad, state.T_base_head):
        return chosen, held, False
    if chosen.phase > state.phase and state.held_steps < MAX_HOLD_STEPS:
        hold = try_step(ctx, state, 0.0)
        if clear(hold.q_end_rad, state.T_base_head):
            return hold, True, False
    return chosen, held, True


def lag_step(chosen: StepCandidate, state: StepState, limits: StepLimits) -> StepCandidate:
    """The catch-up when no phase advance keeps within the limits (the head moved faster than
    the arm can follow): ``chosen`` with its joints moved toward its solution as fast as the
    limits allow, along the straight joint-space line, within the joint position limits."""
    q, v, dt = state.q_rad, state.v_rad_s, limits.dt_s
    v_lim, a_lim = limits.v_max_rad_s, limits.a_max_rad_s2
    e = chosen.q_end_rad - q
    # no faster than it can still stop on the solution: |v| ≤ √(2 a |e|)
    v_brake = np.minimum(v_lim, np.sqrt(2.0 * a_lim * np.abs(e)) + 1e-9)
    c = min(1.0, _feasible_fraction(np.zeros(len(q)), e / dt, v, v_brake, limits.dv_max_rad_s))
    if c > 0.0:
        # along the straight joint-space line to the solution: the tool stays near the path
        # (per-joint clipping would swing it sideways)
        v_new = c * e / dt
    else:
        # the braking-limited velocity along the line, reached as far as the acceleration
        # limits allow in one step, all joints in proportion
        with np.errstate(divide="ignore"):
            c_brake = np.min(np.where(np.abs(e) > 0, dt * v_brake / np.abs(e), np.inf))
        v_des = min(1.0, c_brake) * e / dt
        dv = v_des - v
        with np.errstate(divide="ignore"):
            mu = np.min(np.where(np.abs(dv) > 0, limits.dv_max_rad_s / np.abs(dv), np.inf))
        v_new = np.clip(v + min(1.0, mu) * dv, -v_lim, v_lim)
    q_end = np.clip(q + v_new * dt, limits.lower_rad, limits.upper_rad)
    n = len(chosen.chain)
    return dataclasses.replace(chosen, q_rad=tuple(q + (k + 1) / n * (q_end - q) for k in range(n)),
                               v_rad_s=(q_end - q) / dt)


def next_state(state: StepState, step: StepCandidate, far: bool) -> StepState:
    """The state after taking ``step`` (the head pose is set by the next step)."""
    held = state.held_steps + 1 if step.phase == state.phase and state.phase < 1.0 else 0
    return StepState(phase=step.phase, T_base_head=state.T_base_head,
                     current=int(step.waypoint.ids[0]),
                     prev_target=step.waypoint.T_base_ee_target, q_rad=step.q_end_rad,
                     v_rad_s=step.v_rad_s, held_steps=held, far=far)


def _violation(v_new: np.ndarray, v: np.ndarray, v_lim: np.ndarray, dv_lim: np.ndarray) -> float:
    """Largest ratio of a joint's velocity or velocity change to its limit (≤ 1: feasible)."""
    return float(np.maximum(np.abs(v_new) / v_lim, np.abs(v_new - v) / dv_lim).max())


def _feasible_fraction(v0: np.ndarray, v1: np.ndarray, v: np.ndarray, v_lim: np.ndarray,
                       dv_lim: np.ndarray) -> float:
    """Largest phase-advance fraction λ in [0, 1] keeping ``v0 + λ(v1 − v0)`` within limits.

    The joint velocity of a step is taken as linear in λ between holding the phase (``v0``) and
    the full advance (``v1``). Returns 0 when no λ is feasible.
    """
    lo, hi = 0.0, 1.0
    slope = v1 - v0
    for bound_lo, bound_hi in ((-v_lim, v_lim), (v - dv_lim, v + dv_lim)):
        with np.errstate(divide="ignore", invalid="ignore"):
            a = (bound_lo - v0) / slope
            b = (bound_hi - v0) / slope
        moving = np.abs(slope) > 1e-12
        inside = (v0 >= bound_lo) & (v0 <= bound_hi)
        if np.any(~moving & ~inside):
            return 0.0
        lo = max(lo, float(np.max(np.where(moving, np.minimum(a, b), -np.inf))))
        hi = min(hi, float(np.min(np.where(moving, np.maximum(a, b), np.inf))))
    return max(0.0, hi * 0.98) if hi >= lo else 0.0


class PlanRows:
    """The plan's columns, appended one control step at a time (:meth:`add`) or several at once
    (:meth:`extend`): a column is a list of blocks, each a list of per-step values or an
    array of several steps' rows, joined in order by :meth:`plan`."""

    NAMES = ("t_s", "phase", "q", "target", "head", "rel", "tf", "d", "ids", "w", "flags",
             "pos_err", "rot_err", "grip", "inserted")

    def __init__(self) -> None:
        self.blocks: list[dict[str, Any]] = []
        self.rows: dict[str, list] = self._new_rows()

    def _new_rows(self) -> dict[str, list]:
        rows: dict[str, list] = {name: [] for name in self.NAMES}
        self.blocks.append(rows)
        return rows

    def add(self, t_s: float, phase: float, q_rad: np.ndarray, waypoint: Waypoint,
            T_base_head: np.ndarray, ik, flags: int, inserted: int) -> None:
        values = {"t_s": t_s, "phase": phase, "q": q_rad, "target": waypoint.T_base_ee_target,
                  "head": T_base_head, "rel": waypoint.T_head_ee_demo, "tf": waypoint.tf,
                  "d": waypoint.d_m, "ids": waypoint.ids, "w": waypoint.weights,
                  "flags": flags | (0 if ik.ok else FLAG_UNREACHABLE), "pos_err": ik.pos_err_m,
                  "rot_err": ik.rot_err_rad, "grip": waypoint.gripper_pct, "inserted": inserted}
        for name, value in values.items():
            self.rows[name].append(value)

    def extend(self, t_s: np.ndarray, phase: np.ndarray, q_rad: np.ndarray,
               batch: WaypointBatch, rows: slice, T_base_head: np.ndarray, flags: np.ndarray,
               pos_err_m: np.ndarray, rot_err_rad: np.ndarray) -> None:
        """:meth:`add` of several steps without densified poses: their waypoints are rows
        ``rows`` of ``batch``, the rest one entry per step."""
        self.blocks.append({
            "t_s": t_s, "phase": phase, "q": q_rad, "target": batch.T_base_ee_target[rows],
            "head": T_base_head, "rel": batch.T_head_ee_demo[rows], "tf": batch.tf[rows],
            "d": batch.d_m[rows], "ids": batch.ids[rows], "w": batch.weights[rows],
            "flags": flags, "pos_err": pos_err_m, "rot_err": rot_err_rad,
            "grip": batch.gripper_pct[rows], "inserted": np.zeros(len(t_s), dtype=np.int64)})
        self.rows = self._new_rows()

    def _column(self, name: str, dtype: Any = None) -> np.ndarray:
        parts = [np.asarray(b[name], dtype=dtype) for b in self.blocks if len(b[name])]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def plan(self, completed: bool) -> Plan:
        c = self._column
        return Plan(t_s=c("t_s"), phase=c("phase"), q_arm_rad=c("q"), T_base_ee_target=c("target"),
                    T_base_head=c("head"), T_head_ee_demo=c("rel"), tf=c("tf"), d_m=c("d"),
                    selected=c("ids"), weights=c("w"), flags=c("flags", np.int64),
                    ik_pos_err_m=c("pos_err"), ik_rot_err_rad=c("rot_err"), gripper_pct=c("grip"),
                    inserted=c("inserted"), completed=completed)


@dataclass(frozen=True)
class FullSteps:
    """Consecutive control steps that take the full phase advance as they are: rows ``first``
    to ``first + count − 1`` of a look-ahead batch, with their joints ``q_rad`` and joint
    velocities ``v_rad_s`` (count, n) and IK answers ``ik``."""

    first: int
    count: int
    q_rad: np.ndarray
    v_rad_s: np.ndarray
    ik: ChainedIK | None
    #: the IK was solved for this many steps (more than ``count``: the step after them deviates)
    solved: int = 0


def full_steps(ctx: StepContext, state: StepState, batch: WaypointBatch, phases: np.ndarray,
               first: int, size: int) -> FullSteps:
    """Of the at most ``size`` steps from row ``first`` of the look-ahead ``batch`` (full
    advance, phases ``phases``), those that the step-by-step loop would take as they are: one
    IK pose each (no densifying), within the joint limits (so :func:`choose_step` takes the
    full advance and :func:`record_step` does not lag it), not far out of reach, and none
    after the first that reaches phase 1. Their IK is one call chained from the state's joints
    (:meth:`~headadapt_cli.kinematics.ArmKinematics.solve_chained`): the answers of
    :func:`try_step`, step after step. None when the previous target was far out of reach."""
    n = len(state.q_rad)
    none = FullSteps(first, 0, np.zeros((0, n)), np.zeros((0, n)), None)
    end = min(len(batch), first + size)
    if state.far or end <= first:
        return none
    params, limits = ctx.params, ctx.limits
    targets = batch.T_base_ee_target[first:end]
    prev = np.concatenate([state.prev_target[None], targets[:-1]])
    # densify's pose count, vectorised; a step near one pose is left to densify itself
    dist_m = norm_last(targets[:, :3] - prev[:, :3])
    dot = np.minimum(1.0, np.abs(dot_last(targets[:, 3:], prev[:, 3:])))
    steps = np.maximum(dist_m / params.densify_step_m,
                       2.0 * np.arccos(dot) / params.densify_step_rad)
    m = _leading(steps < 1.0 - 1e-9)
    done = np.flatnonzero(phases[first:first + m] >= 1.0)
    if done.size:
        m = int(done[0]) + 1
    if m == 0:
        return none
    ik = ctx.kin.solve_chained(targets[:m], state.q_rad, batch.q_posture_rad[first:first + m],
                               **ctx.ik_options)
    Q = ik.q_rad
    V = (Q - np.concatenate([state.q_rad[None], Q[:-1]])) / limits.dt_s
    V_before = np.concatenate([state.v_rad_s[None], V[:-1]])
    violation = np.maximum(np.abs(V) / limits.v_max_rad_s,
                           np.abs(V - V_before) / limits.dv_max_rad_s).max(axis=1)
    far = ~ik.ok & ~(ik.pos_err_m <= FAR_OUTSIDE_M)     # NaN counts as far
    count = _leading((violation <= 1.0) & ~far)
    return FullSteps(first, count, Q[:count], V[:count], ik, m)


def clear_full_steps(taken: FullSteps, batch: WaypointBatch, T_base_head: np.ndarray,
                     steps_clear: Callable[..., int]) -> FullSteps:
    """Of the steps ``taken`` (head poses ``T_base_head`` (count, 7)), those before the first
    that would enter the person's keep-out: the ones :func:`keep_clear` takes as they are.
    ``steps_clear(Q_rad, T_base_head, selected, weights, T_head_ee_demo)`` counts them, asked
    in turn as ``keep_clear`` asks one (e.g.
    :meth:`~headadapt_cli.safety.PersonCheck.steps_clear`); the first step left out goes one at
    a time (its hold)."""
    if not taken.count:
        return taken
    rows = slice(taken.first, taken.first + taken.count)
    clear = steps_clear(taken.q_rad, T_base_head, batch.ids[rows], batch.weights[rows],
                        batch.T_head_ee_demo[rows])
    if clear == taken.count:
        return taken
    return dataclasses.replace(taken, count=clear, q_rad=taken.q_rad[:clear],
                               v_rad_s=taken.v_rad_s[:clear])


def _leading(mask: np.ndarray) -> int:
    """The number of leading True entries of ``mask``."""
    off = np.flatnonzero(~mask)
    return int(off[0]) if off.size else len(mask)


def record_full_steps(state: StepState, taken: FullSteps, batch: WaypointBatch,
                      phases: np.ndarray, rows: PlanRows, t_s: np.ndarray,
                      T_base_head: np.ndarray, flags: np.ndarray) -> StepState:
    """Add the steps ``taken`` to ``rows`` at times ``t_s`` with head poses ``T_base_head`` and
    flags ``flags`` (count,) (unreachable added where IK says so), as :func:`record_step` does
    one at a time; returns the state after the last (as :func:`next_state`)."""
    assert taken.ik is not None and taken.count > 0
    i, c = taken.first, taken.count
    ik = taken.ik
    rows.extend(t_s, phases[i:i + c], taken.q_rad, batch, slice(i, i + c), T_base_head,
                flags | np.where(ik.ok[:c], 0, FLAG_UNREACHABLE), ik.pos_err_m[:c],
                ik.rot_err_rad[:c])
    last = i + c - 1
    return StepState(phase=float(phases[last]), T_base_head=T_base_head[-1],
                     current=int(batch.ids[last, 0]), prev_target=batch.T_base_ee_target[last],
                     q_rad=taken.q_rad[-1], v_rad_s=taken.v_rad_s[-1], held_steps=0, far=False)


def record_step(ctx: StepContext, state: StepState, chosen: StepCandidate, flags: int,
                rows: PlanRows, t_s: float, T_base_head: np.ndarray
                ) -> tuple[StepCandidate, Any, bool]:
    """The step as taken at ``t_s``: caught up (:func:`lag_step`, flagged lagging) when its
    joint speeds exceed the limits, flagged densified when it took several IK solves, added to
    ``rows`` with ``flags``. Returns it, its worst IK answer and whether it lagged."""
    lagging = ctx.limits.violation(chosen.v_rad_s, state.v_rad_s) > 1.0 + 1e-9
    if lagging:
        chosen = lag_step(chosen, state, ctx.limits)
        flags |= FLAG_LAGGING
    if len(chosen.chain) > 1:
        flags |= FLAG_DENSIFIED
    worst = chosen.worst_ik()
    rows.add(t_s, chosen.phase, chosen.q_end_rad, chosen.waypoint, T_base_head, worst, flags,
             len(chosen.chain) - 1)
    return chosen, worst, lagging


def first_solution(kin, waypoint: Waypoint, **ik_options: float):
    """IK of the first target from the demonstrated posture, else a cold start if that is better."""
    ik = kin.solve(waypoint.T_base_ee_target, waypoint.q_posture_rad, waypoint.q_posture_rad,
                   **ik_options)
    if not ik.ok:
        cold = kin.solve_cold(waypoint.T_base_ee_target, **ik_options)
        ik = cold if cold.ok or cold.pos_err_m < ik.pos_err_m else ik
    return ik
