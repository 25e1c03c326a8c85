"""Selection + transfer + TF + densify + phase hold: the adapted execution, step by step.

The execution is simulated on a control clock (default 20 Hz, the demonstrations' rate). At each
step the head pose the robot would see is taken from the filtered track, the phase advances by
``dt / T`` (``T`` the mean demonstration duration), the demonstration(s) nearest to the head at that
phase give the waypoint (eq. 2), the waypoint is moved with the head (eqs. 3–10), densified when
it jumps, and solved by IK warm-started from the previous solution and pulled toward the
demonstrated posture at that phase. If the resulting joint step would exceed a joint's velocity
limit (times ``speed_fraction``) or its acceleration limit, the phase advance is cut back (Fig. 1:
keeping the pose relative to the head has priority over progressing along the demonstration);
if even holding the phase is too fast — the head moved quicker than the arm can follow — the
arm moves toward the target as fast as its limits allow and the step is flagged ``lagging``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from headadapt_cli.errors import UnreachableError, UsageError
from headadapt_cli.geometry import pose_interp, pose_inv, pose_mul, quat_mean
from headadapt_cli.headtrack import HeadSampler
from headadapt_cli.index import DemoIndex, select
from headadapt_cli.metrics import RunSamples
from headadapt_cli.model import HeadTrack, arm_slice, neutral_arm_rad
from headadapt_cli.ranges import (
    ALPHA,
    CONTROL_RATE_HZ,
    OUTPUT_RATE_HZ,
    POSITIVE,
    Range,
    check_fields,
)
from headadapt_cli.tasks import TaskParams
from headadapt_cli.timing import TimedTrajectory, time_parameterize
from headadapt_cli.transfer import adapt_waypoint

FLAG_UNREACHABLE = 1
FLAG_PHASE_HOLD = 2
FLAG_LAGGING = 4
FLAG_HEAD_STALE = 8
FLAG_DENSIFIED = 16
POSTURE_STEP_RAD = 0.004
#: hold the phase when that cuts the limit violation of the step to below this fraction
HOLD_GAIN = 0.8
#: a joint this far [rad] from the step's solution means the arm is catching up: hold the phase
CATCH_UP_RAD = 0.1
#: control steps the phase may stay held before the arm is sent on regardless (1 s at 20 Hz)
MAX_HOLD_STEPS = 20
#: at most this many poses per control step between two targets: a jump of the target (a head
#: far away) costs bounded work, its steps then longer than ``densify_step_m``/``_rad``
MAX_DENSIFY_POSES = 100
#: an IK residual this large [m] means the target is far outside the arm's reach, not near its
#: edge; when that lasts ``GIVE_UP_S`` of control time the run stops (UnreachableError)
FAR_OUTSIDE_M = 1.0
GIVE_UP_S = 2.0
FLAG_NAMES = {FLAG_UNREACHABLE: "unreachable", FLAG_PHASE_HOLD: "phase_hold",
              FLAG_LAGGING: "lagging", FLAG_HEAD_STALE: "head_stale",
              FLAG_DENSIFIED: "densified"}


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
        from headadapt_cli.tasks import TaskParams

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
class Waypoint:
    """The adapted target at one phase for one head pose (frames ``base``, ``head``)."""

    T_base_ee_target: np.ndarray
    T_head_ee_demo: np.ndarray
    q_posture_rad: np.ndarray
    gripper_pct: np.ndarray
    tf: float
    d_m: float
    ids: np.ndarray
    weights: np.ndarray


def waypoints_at(index: DemoIndex, s: np.ndarray, T_base_head_now: np.ndarray,
                 params: TaskParams, current: int | None = None) -> list[Waypoint]:
    """Select (eq. 2) and transfer (eqs. 3–10) demonstration waypoints for M successive steps
    at phases ``s`` (M,) with head poses ``T_base_head_now`` (M, 7), vectorised over the steps."""
    s = np.atleast_1d(np.asarray(s, dtype=float))
    H = np.atleast_2d(T_base_head_now)
    sel = select(index.heads_at_phase(s), H, params.beta_m_per_rad, params.knn_k, current,
                 params.hysteresis_m)
    ids, w = sel.ids, sel.weights                                         # (M, k)
    heads, ees, qs, gs = index.at_phase(s, ids)
    targets, tf, d = adapt_waypoint(ees, heads, H[:, None], params.tf_slope_per_m,
                                    params.tf_midpoint_m, params.task_point_ee,
                                    params.task_point_head)
    T_head_ee = pose_mul(pose_inv(heads), ees)
    if ids.shape[1] == 1:
        target, rel = targets[:, 0], T_head_ee[:, 0]
    else:
        target = np.concatenate([np.einsum("mk,mki->mi", w, targets[..., :3]),
                                 quat_mean(targets[..., 3:], w)], axis=-1)
        rel = np.concatenate([np.einsum("mk,mki->mi", w, T_head_ee[..., :3]),
                              quat_mean(T_head_ee[..., 3:], w)], axis=-1)
    q_post = np.einsum("mk,mki->mi", w, qs[..., arm_slice(index.arm)])
    grip = np.einsum("mk,mki->mi", w, gs)
    tf_w, d_w = np.sum(w * tf, axis=1), np.sum(w * d, axis=1)
    return [Waypoint(target[m], rel[m], q_post[m], grip[m], float(tf_w[m]), float(d_w[m]),
                     ids[m], w[m]) for m in range(len(s))]


def waypoint_at(index: DemoIndex, s: float, T_base_head_now: np.ndarray, params: TaskParams,
                current: int | None = None) -> Waypoint:
    """:func:`waypoints_at` for one step."""
    return waypoints_at(index, np.array([s]), T_base_head_now[None], params, current)[0]


class _Lookahead:
    """Waypoints of the coming steps computed in one vectorised batch, assuming the phase keeps
    its full advance; a batch is dropped as soon as a step deviates (a phase hold, another
    choice of demonstration). Batches grow while they hold and shrink after a miss."""

    def __init__(self, index, heads, params, ds, max_steps, largest=256):
        self.args = (index, heads, params, ds, max_steps)
        self.start, self.s0, self.current, self.batch = 0, -1.0, None, []
        self.size, self.largest = 16, largest

    def get(self, n: int, s: float, current: int | None) -> tuple[Waypoint, float]:
        """The waypoint of step ``n`` with full advance from phase ``s``, and its phase."""
        index, heads, params, ds, max_steps = self.args
        k = n - self.start
        if not (0 <= k < len(self.batch) and self._phase_before(k) == s
                and self._current(k) == current):
            if 0 <= k < len(self.batch):  # the plan deviated from the batch: smaller next time
                self.size = max(4, self.size // 4)
            m = np.arange(n, min(n + self.size, max_steps + 1))
            self.phases = np.minimum(1.0, s + (m - n + 1) * ds)
            self.batch = waypoints_at(index, self.phases, heads[m], params, current)
            self.start, self.s0, self.current, k = n, s, current, 0
            self.size = min(self.largest, self.size * 2)
        return self.batch[k], float(self.phases[k])

    def _phase_before(self, k: int) -> float:
        return self.s0 if k == 0 else float(self.phases[k - 1])

    def _current(self, k: int) -> int | None:
        return self.current if k == 0 else int(self.batch[k - 1].ids[0])


@dataclass
class _Knots:
    """Growing per-waypoint record of the plan (columns appended step by step)."""

    rows: dict[str, list] = field(default_factory=lambda: {
        k: [] for k in ("t_s", "phase", "q", "target", "head", "rel", "tf", "d", "ids", "w",
                        "flags", "pos_err", "rot_err", "grip", "inserted")})

    def add(self, **values: object) -> None:
        for k, v in values.items():
            self.rows[k].append(v)


@dataclass(frozen=True)
class Plan:
    """The adapted execution, one waypoint per control step.

    ``t_s`` (K,) [s]; ``phase`` (K,); ``q_arm_rad`` (K, 7); ``T_base_ee_target``,
    ``T_base_head`` (head used), ``T_head_ee_demo`` (K, 7); ``tf``, ``d_m`` (K,);
    ``selected`` and ``weights`` (K, k); ``flags`` (K,) bit set of FLAG_*; IK residuals
    ``ik_pos_err_m``, ``ik_rot_err_rad`` (K,), the worst over the step's densified poses, of which
    ``inserted`` (K,) were added; ``gripper_pct`` (K, 2); ``completed`` whether the
    phase reached 1 within ``max_duration_factor`` demonstration lengths.
    """

    t_s: np.ndarray
    phase: np.ndarray
    q_arm_rad: np.ndarray
    T_base_ee_target: np.ndarray
    T_base_head: np.ndarray
    T_head_ee_demo: np.ndarray
    tf: np.ndarray
    d_m: np.ndarray
    selected: np.ndarray
    weights: np.ndarray
    flags: np.ndarray
    ik_pos_err_m: np.ndarray
    ik_rot_err_rad: np.ndarray
    gripper_pct: np.ndarray
    inserted: np.ndarray
    completed: bool

    def sample(self, knot: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Head used, demonstrated ``T_head_ee`` and target at fractions ``u`` past ``knot``."""
        j = np.minimum(knot + 1, len(self.t_s) - 1)
        return tuple(pose_interp(T[knot], T[j], u) for T in
                     (self.T_base_head, self.T_head_ee_demo, self.T_base_ee_target))


@dataclass(frozen=True)
class _StepContext:
    """What every control step of one plan shares."""

    index: DemoIndex
    params: TaskParams
    kin: object
    ik_options: dict
    ds: float
    dt: float


@dataclass(frozen=True)
class _StepState:
    """The plan's state before a control step: phase, head pose, choice, target, joints."""

    s: float
    T_base_head: np.ndarray
    current: int | None
    prev_target: np.ndarray
    q: np.ndarray
    far: bool = False   # the previous target was far out of reach: do not densify toward this


def _attempt(ctx: _StepContext, st: _StepState, lam: float, wp: Waypoint | None = None,
             s_try: float | None = None):
    """One candidate step: advance the phase by ``lam·ds`` (or to ``s_try``), take the waypoint
    (or ``wp``), densify from the previous target and solve IK along the way.

    Returns (phase, waypoint, densified poses, joint solutions, IK results, joint velocity)."""
    p = ctx.params
    if s_try is None:
        s_try = min(1.0, st.s + lam * ctx.ds)
    if wp is None:
        wp = waypoint_at(ctx.index, s_try, st.T_base_head, p, st.current)
    chain = (wp.T_base_ee_target[None] if st.far else
             _densify(st.prev_target, wp.T_base_ee_target, p.densify_step_m, p.densify_step_rad))
    qs, results, qc = [], [], st.q
    for T in chain:
        r = ctx.kin.solve(T, qc, wp.q_posture_rad, **ctx.ik_options)
        qc = r.q_rad
        qs.append(qc)
        results.append(r)
    return s_try, wp, chain, qs, results, (qc - st.q) / ctx.dt


def _densify(T0: np.ndarray, T1: np.ndarray, step_m: float, step_rad: float) -> np.ndarray:
    """Poses from ``T0`` (excluded) to ``T1`` (included), no step above the given sizes, at
    most :data:`MAX_DENSIFY_POSES` of them (longer steps then)."""
    dp = math.dist(T0[:3].tolist(), T1[:3].tolist())
    dot = min(1.0, abs(float(T0[3:] @ T1[3:])))
    dr = 2.0 * math.acos(dot)
    steps = max(dp / step_m, dr / step_rad)
    n = max(1, math.ceil(steps)) if steps < MAX_DENSIFY_POSES else MAX_DENSIFY_POSES
    return pose_interp(T0, T1, np.arange(1, n + 1) / n) if n > 1 else T1[None]


def accel_limits(v_max_rad_s: np.ndarray, accel_rad_s2: float) -> np.ndarray:
    """Per-joint acceleration limits [rad/s²]: ``accel_rad_s2`` for the joints of the slowest
    velocity limit (Baxter's shoulders and elbows), scaled up with the velocity limit for faster
    joints (the wrists), so every joint reaches its top speed in the same time."""
    v = np.asarray(v_max_rad_s, dtype=float)
    return accel_rad_s2 * v / v.min()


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


def plan_execution(index: DemoIndex, sampler: HeadSampler, settings: AdaptSettings, kin,
                   progress: Callable[[float], None] | None = None, source: str = "") -> Plan:
    """Simulate the adapted execution (see the module docstring); ``kin`` is an ArmKinematics.

    Raises UnreachableError (naming ``source``, the head track) when the target stays farther
    than :data:`FAR_OUTSIDE_M` beyond the arm's reach for :data:`GIVE_UP_S`: the head left the
    workspace, and following it would only cost time."""
    p = settings.params
    dt = 1.0 / settings.control_rate_hz
    T_nom = float(np.mean(index.duration_s))
    ds = dt / T_nom
    v_lim = kin.velocity_limit_rad_s * p.speed_fraction
    a_lim = accel_limits(kin.velocity_limit_rad_s, p.accel_limit_rad_s2)
    max_steps = int(math.ceil(settings.max_duration_factor * T_nom / dt))
    tol = {"pos_tol_m": settings.pos_tol_m, "rot_tol_rad": settings.rot_tol_rad}
    # the pull toward the demonstrated posture moves the arm in its null space by at most this
    # much per solve, so a switch between demonstrations drifts the elbow instead of yanking it
    track_tol = {**tol, "posture_step_rad": POSTURE_STEP_RAD}
    K = _Knots()

    # the head the robot sees at every control step, and how old that sample is [s]
    heads, ages = sampler.at(np.arange(max_steps + 1) * dt)
    wp = waypoint_at(index, 0.0, heads[0], p)
    ik = kin.solve(wp.T_base_ee_target, wp.q_posture_rad, wp.q_posture_rad, **tol)
    if not ik.ok:
        cold = kin.solve_cold(wp.T_base_ee_target, **tol)
        ik = cold if cold.ok or cold.pos_err_m < ik.pos_err_m else ik
    s, q, v = 0.0, ik.q_rad, np.zeros(7)
    prev_target = wp.T_base_ee_target

    def record(t, s, q, wp, head, ik_res, flags, inserted):
        K.add(t_s=t, phase=s, q=q, target=wp.T_base_ee_target, head=head, rel=wp.T_head_ee_demo,
              tf=wp.tf, d=wp.d_m, ids=wp.ids, w=wp.weights,
              flags=flags | (0 if ik_res.ok else FLAG_UNREACHABLE), pos_err=ik_res.pos_err_m,
              rot_err=ik_res.rot_err_rad, grip=wp.gripper_pct, inserted=inserted)

    stale = FLAG_HEAD_STALE if ages[0] > settings.max_gap_s else 0
    record(0.0, s, q, wp, heads[0], ik, stale, 0)
    ahead = _Lookahead(index, heads, p, ds, max_steps)
    ctx = _StepContext(index, p, kin, track_tol, ds, dt)
    held = 0
    current = int(wp.ids[0])
    completed = False
    far_since: float | None = None   # control time from which the target is far out of reach
    far_worst_m = 0.0
    for n in range(1, max_steps + 1):
        t = n * dt
        h = heads[n]
        flags = FLAG_HEAD_STALE if ages[n] > settings.max_gap_s else 0

        state = _StepState(s=s, T_base_head=h, current=current, prev_target=prev_target, q=q,
                           far=far_since is not None)

        def attempt(lam: float, wp: Waypoint | None = None, s_try: float | None = None,
                    state: _StepState = state):
            return _attempt(ctx, state, lam, wp, s_try)

        def violation(a, v=v) -> float:
            return _violation(a[5], v, v_lim, a_lim * dt)

        chosen = attempt(1.0, *ahead.get(n, s, current))
        if violation(chosen) > 1.0 and s < 1.0:
            flags |= FLAG_PHASE_HOLD
            tried = [chosen, attempt(0.0)]
            lam = _feasible_fraction(tried[1][5], tried[0][5], v, v_lim, a_lim * dt)
            for _ in range(3):  # the linear model of v(λ) is close; shrink if IK says otherwise
                if lam <= 0.0:
                    break
                tried.append(attempt(lam))
                if violation(tried[-1]) <= 1.0:
                    break
                lam *= 0.5
            feasible = [a for a in tried[1:] if violation(a) <= 1.0]
            if held >= MAX_HOLD_STEPS:
                # held long enough with the arm at rest: a jump of the IK branch ahead cannot be
                # approached by holding; go toward it within the limits
                chosen = tried[0]
            elif feasible:
                chosen = max(feasible, key=lambda a: a[0])
            elif (np.max(np.abs(tried[0][3][-1] - q)) > CATCH_UP_RAD
                  or violation(tried[1]) < HOLD_GAIN * violation(tried[0])):
                # the arm is far behind (the head moved away), or the phase's progress is what
                # is too fast: hold the phase and catch up (Fig. 1)
                chosen = tried[1]
            else:
                # holding would not help (the head alone moves, or jitters, faster than the
                # arm may follow): keep the phase going and follow within the limits
                chosen = tried[0]
                flags &= ~FLAG_PHASE_HOLD
        s_new, wp, chain, qs, results, v_new = chosen
        held = held + 1 if s_new == s and s < 1.0 else 0
        if _violation(v_new, v, v_lim, a_lim * dt) > 1.0 + 1e-9:
            # no phase advance keeps within the limits (the head moved faster than the arm can
            # follow): move toward the target as fast as the limits allow
            e = qs[-1] - q
            # no faster than it can still stop on the solution: |v| ≤ √(2 a |e|)
            v_brake = np.minimum(v_lim, np.sqrt(2.0 * a_lim * np.abs(e)) + 1e-9)
            c = min(1.0, _feasible_fraction(np.zeros(7), e / dt, v, v_brake, a_lim * dt))
            if c > 0.0:
                # along the straight joint-space line to the solution: the tool stays near
                # the path (per-joint clipping would swing it sideways)
                v_new = c * e / dt
            else:
                # the braking-limited velocity along the line, reached as far as the
                # acceleration limits allow in one step, all joints in proportion
                with np.errstate(divide="ignore"):
                    c_brake = np.min(np.where(np.abs(e) > 0, dt * v_brake / np.abs(e), np.inf))
                v_des = min(1.0, c_brake) * e / dt
                dv = v_des - v
                with np.errstate(divide="ignore"):
                    mu = np.min(np.where(np.abs(dv) > 0, a_lim * dt / np.abs(dv), np.inf))
                v_new = np.clip(v + min(1.0, mu) * dv, -v_lim, v_lim)
            q_end = np.clip(q + v_new * dt, kin.lower_rad, kin.upper_rad)
            v_new = (q_end - q) / dt
            qs = [q + (k + 1) / len(chain) * (q_end - q) for k in range(len(chain))]
            flags |= FLAG_LAGGING
        if len(chain) > 1:
            flags |= FLAG_DENSIFIED
        worst = max(results, key=lambda r: (not r.ok, r.pos_err_m))
        record(t, s_new, qs[-1], wp, h, worst, flags, len(chain) - 1)
        if not worst.ok and not worst.pos_err_m <= FAR_OUTSIDE_M:   # NaN counts as far
            far_since = t if far_since is None else far_since
            far_worst_m = max(far_worst_m, float(worst.pos_err_m))
            if t - far_since >= GIVE_UP_S - 1e-9:
                raise UnreachableError(
                    f"the target stayed more than {FAR_OUTSIDE_M:g} m out of the arm's reach "
                    f"from t={far_since:.2f} s to t={t:.2f} s (worst {far_worst_m:.3g} m): the "
                    "head left the reachable workspace; stopped, nothing written", path=source)
        else:
            far_since, far_worst_m = None, 0.0
        q, v, s = qs[-1], v_new, s_new
        prev_target = wp.T_base_ee_target
        current = int(wp.ids[0])
        if progress is not None:
            progress(s)
        if s >= 1.0 and not flags & FLAG_LAGGING:
            completed = True
            break

    R = K.rows
    return Plan(t_s=np.array(R["t_s"]), phase=np.array(R["phase"]), q_arm_rad=np.array(R["q"]),
                T_base_ee_target=np.array(R["target"]), T_base_head=np.array(R["head"]),
                T_head_ee_demo=np.array(R["rel"]), tf=np.array(R["tf"]), d_m=np.array(R["d"]),
                selected=np.array(R["ids"]), weights=np.array(R["w"]),
                flags=np.array(R["flags"], dtype=np.int64), ik_pos_err_m=np.array(R["pos_err"]),
                ik_rot_err_rad=np.array(R["rot_err"]), gripper_pct=np.array(R["grip"]),
                inserted=np.array(R["inserted"]), completed=completed)


@dataclass(frozen=True)
class AdaptResult:
    """A plan, its timed trajectory and what was measured on it."""

    plan: Plan
    timed: TimedTrajectory   # the active arm's joints at the output rate
    q_all_rad: np.ndarray    # (M, 14) both arms at the output samples
    gripper_pct: np.ndarray  # (M, 2)
    T_base_ee_achieved: np.ndarray  # (M, 7) FK of the output joints
    arm: str
    settings: AdaptSettings
    metrics: dict
    samples: RunSamples      # the plan at every output sample
    t_origin_ns: int = 0     # the head track's first time in its own clock: the run's start


def adapt(index: DemoIndex, track: HeadTrack, settings: AdaptSettings, kin,
          progress: Callable[[float], None] | None = None,
          truth: HeadTrack | None = None) -> AdaptResult:
    """Adapt ``index``'s demonstrations to ``track``: plan, time, and measure (task metrics
    against ``truth``, the true head track, when given)."""
    from headadapt_cli.metrics import run_metrics, run_samples

    sampler = HeadSampler.from_track(track, settings.alpha, settings.max_gap_s)
    plan = plan_execution(index, sampler, settings, kin, progress, track.source)
    timed = time_parameterize(plan.t_s, plan.q_arm_rad, kin.velocity_limit_rad_s,
                              accel_limits(kin.velocity_limit_rad_s,
                                           settings.params.accel_limit_rad_s2),
                              settings.output_rate_hz)
    # the idle arm holds the posture its demonstration recorded at the start
    first = int(plan.selected[0, 0])
    idle = "right" if index.arm == "left" else "left"
    q_idle = index.q_rad[first, 0, arm_slice(idle)]
    if not np.isfinite(q_idle).all():
        q_idle = neutral_arm_rad(idle)   # an idle arm the demonstration did not record
    M = len(timed.t_s)
    q_all = np.empty((M, 14))
    q_all[:, arm_slice(index.arm)] = timed.q_rad
    q_all[:, arm_slice(idle)] = q_idle
    grip = plan.gripper_pct[timed.knot]
    grip = np.where(np.isfinite(grip), grip, 100.0)
    achieved = kin.fk_batch(timed.q_rad)
    samples = run_samples(plan, timed, achieved, settings.params.task_point_ee)
    metrics = run_metrics(index, track, plan, timed, achieved, kin, settings, samples, truth)
    return AdaptResult(plan=plan, timed=timed, q_all_rad=q_all, gripper_pct=grip,
                       T_base_ee_achieved=achieved, arm=index.arm, settings=settings,
                       metrics=metrics, samples=samples, t_origin_ns=int(track.t_origin_ns))
