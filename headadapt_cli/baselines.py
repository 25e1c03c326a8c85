"""Baselines to compare the method with: what a user would otherwise run on the same index and
head track.

- ``replay``: the demonstration whose head pose is nearest (eq. 2, at phase 0) to the first head
  pose the robot sees, replayed unchanged in ``base`` over its own duration.
- ``dmp``: a Cartesian dynamic movement primitive (``movement_primitives.dmp.CartesianDMP``,
  position and orientation) learned from that demonstration's tool pose *in the head frame*
  (``T_head_ee``), rolled out over the demonstration's duration and put in ``base`` through the
  head pose seen at each control step: it follows the moving head, but its phase runs with the
  clock (no phase hold) and it does not blend with the demonstration away from the head.

Both go through the method's own control step (:func:`headadapt_cli.control.try_step`: densify,
IK warm-started and pulled toward the demonstrated posture), the same catch-up within the joint
velocity and acceleration limits when the target moves too fast (:func:`~headadapt_cli.control.
lag_step`, flagged ``lagging``), and the same timing and measurement
(:func:`headadapt_cli.adapt.result_of_plan`), so every figure means the same as the method's: the
head-relative error compares the achieved tool pose relative to the head used with the
baseline's demonstration relative to its head at the same phase. A baseline's unreachable
waypoints are counted, never a reason to stop the run. Units: s, m, rad.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from headadapt_cli.control import (
    FAR_OUTSIDE_M,
    PlanRows,
    StepState,
    first_solution,
    next_state,
    record_step,
    try_step,
)
from headadapt_cli.errors import UsageError
from headadapt_cli.geometry import pose_inv, pose_mul
from headadapt_cli.headtrack import HeadSampler
from headadapt_cli.index import DemoIndex, select
from headadapt_cli.model import HeadTrack
from headadapt_cli.plan import (
    FLAG_HEAD_STALE,
    FLAG_LAGGING,
    FLAG_UNREACHABLE,
    Plan,
)
from headadapt_cli.transfer import task_distance, translation_factor
from headadapt_cli.waypoint import Waypoint

if TYPE_CHECKING:
    from headadapt_cli.adapt import AdaptResult

log = logging.getLogger(__name__)

#: the baselines ``adapt --baseline`` knows, in the order the report shows them
BASELINES = ("replay", "dmp")
#: basis functions per dimension of the DMP's forcing term
DMP_WEIGHTS_PER_DIM = 50
#: how to install the DMP baseline's libraries
DMP_INSTALL = "pip install 'headadapt[dmp]' (movement-primitives and pytransform3d)"


@dataclass(frozen=True)
class BaselineRun:
    """One baseline's plan and what it was made from: its ``name``, the demonstration (index
    ``demo`` into the index, and its name) and the baseline's own settings (JSON-ready)."""

    name: str
    demo: int
    demo_name: str
    plan: Plan
    settings: dict


def parse_baselines(text: str | None) -> tuple[str, ...]:
    """``"replay,dmp"`` -> ``("replay", "dmp")`` (in :data:`BASELINES` order, once each);
    an unknown name is a UsageError naming the option."""
    if not text:
        return ()
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in BASELINES]
    if unknown or not names:
        raise UsageError(f"--baseline {text!r}: expected a comma-separated list of "
                         f"{', '.join(BASELINES)}")
    if "dmp" in names:
        require_dmp()
    return tuple(n for n in BASELINES if n in names)


def require_dmp() -> None:
    """Refuse (UsageError) the DMP baseline when movement_primitives cannot be imported."""
    try:
        import movement_primitives.dmp  # noqa: F401
    except ImportError as err:
        raise UsageError(f"--baseline dmp needs movement-primitives ({err}); install it with "
                         f"{DMP_INSTALL}") from None


def nearest_demo(index: DemoIndex, T_base_head: np.ndarray, beta_m_per_rad: float) -> int:
    """The demonstration whose head at phase 0 is nearest (eq. 2) to ``T_base_head`` (7,)."""
    heads = index.heads_at_phase(np.zeros(1))
    return int(select(heads, T_base_head[None], beta_m_per_rad).ids[0, 0])


def _wxyz(T: np.ndarray) -> np.ndarray:
    """Poses (K, 7) ``x y z qx qy qz qw`` -> ``x y z qw qx qy qz`` (pytransform3d's order), the
    quaternions on one hemisphere from sample to sample."""
    q = T[:, [6, 3, 4, 5]].copy()
    for i in range(1, len(q)):
        if q[i] @ q[i - 1] < 0:
            q[i] = -q[i]
    return np.concatenate([T[:, :3], q], axis=1)


def dmp_head_frame(index: DemoIndex, demo: int, t_s: np.ndarray, dt_s: float,
                   weights_per_dim: int = DMP_WEIGHTS_PER_DIM) -> np.ndarray:
    """The head-frame DMP of demonstration ``demo`` at times ``t_s`` (K,) [s]: ``T_head_ee``
    (K, 7), learned from the demonstration's tool pose relative to its head over its duration
    and rolled out on a clock of step ``dt_s``; past the end, the last state (the goal).

    movement_primitives' rollout leads the trajectory it imitated by one step (its state after
    the step to ``t`` matches the demonstration at ``t + dt``), so each state is read one step
    later; with that, a smooth demonstration is reproduced to well under a millimetre."""
    require_dmp()
    from movement_primitives.dmp import CartesianDMP

    duration_s = float(index.duration_s[demo])
    t_demo = index.phase * duration_s
    rel = pose_mul(pose_inv(index.T_base_head[demo]), index.T_base_ee[demo])
    dmp = CartesianDMP(execution_time=duration_s, dt=dt_s, n_weights_per_dim=weights_per_dim,
                       int_dt=dt_s)
    dmp.imitate(t_demo, _wxyz(rel))
    _, Y = dmp.open_loop(run_t=duration_s)
    k = np.clip(np.rint(np.asarray(t_s) / dt_s).astype(int) - 1, 0, len(Y) - 1)
    out = Y[k]
    q = out[:, 3:] / np.linalg.norm(out[:, 3:], axis=1, keepdims=True)
    return np.concatenate([out[:, :3], q[:, 1:], q[:, :1]], axis=1)


def _waypoints(index: DemoIndex, demo: int, phases: np.ndarray, targets: np.ndarray,
               params) -> list[Waypoint]:
    """The baseline's waypoints: ``targets`` (K, 7) in ``base``, with what the demonstration
    says at each phase (its head-relative pose, posture, gripper, TF and task distance)."""
    ids = np.full((len(phases), 1), demo)
    heads, ees, qs, grippers = index.at_phase(phases, ids)
    heads, ees = heads[:, 0], ees[:, 0]
    d_m = task_distance(ees, heads, params.task_point_ee, params.task_point_head)
    tf = translation_factor(d_m, params.tf_slope_per_m, params.tf_midpoint_m)
    rel = pose_mul(pose_inv(heads), ees)
    q_posture = qs[:, 0, index.robot.arm_slice(index.arm)]
    one = np.ones(1)
    return [Waypoint(targets[m], rel[m], q_posture[m], grippers[m, 0], float(tf[m]),
                     float(d_m[m]), ids[m], one) for m in range(len(phases))]


def plan_baseline(name: str, index: DemoIndex, sampler: HeadSampler, settings, kin) -> BaselineRun:
    """The plan of baseline ``name`` (one of :data:`BASELINES`) for the head the robot sees
    through ``sampler``; ``settings`` an AdaptSettings, ``kin`` an ArmKinematics."""
    from headadapt_cli.adapt import step_context

    if name not in BASELINES:
        raise UsageError(f"--baseline {name!r}: expected one of {', '.join(BASELINES)}")
    ctx = step_context(index, settings, kin)
    dt = ctx.limits.dt_s
    params = settings.params
    first_head, _ = sampler.at(np.zeros(1))
    demo = nearest_demo(index, first_head[0], params.beta_m_per_rad)
    duration_s = float(index.duration_s[demo])
    last_step = int(math.ceil(settings.max_duration_factor * duration_s / dt))
    t = np.arange(last_step + 1) * dt
    heads, ages = sampler.at(t)
    phases = np.minimum(1.0, t / duration_s)
    extra: dict = {}
    if name == "replay":
        targets = index.at_phase(phases, np.full((len(t), 1), demo))[1][:, 0]
    else:
        T_head_ee = dmp_head_frame(index, demo, t, dt)
        targets = pose_mul(heads, T_head_ee)
        extra = {"dmp_weights_per_dim": DMP_WEIGHTS_PER_DIM, "frame": "head"}
    waypoints = _waypoints(index, demo, phases, targets, params)
    stale = np.where(ages > settings.max_gap_s, FLAG_HEAD_STALE, 0)
    ik = first_solution(kin, waypoints[0], pos_tol_m=settings.pos_tol_m,
                        rot_tol_rad=settings.rot_tol_rad)
    rows = PlanRows()
    rows.add(0.0, 0.0, ik.q_rad, waypoints[0], heads[0], ik, int(stale[0]), 0)
    state = StepState(phase=0.0, T_base_head=heads[0], current=demo,
                      prev_target=waypoints[0].T_base_ee_target, q_rad=ik.q_rad,
                      v_rad_s=np.zeros(len(ik.q_rad)))
    completed = False
    for step in range(1, last_step + 1):
        state = dataclasses.replace(state, T_base_head=heads[step])
        chosen = try_step(ctx, state, 0.0, waypoints[step], float(phases[step]))
        chosen, worst, lagging = record_step(ctx, state, chosen, int(stale[step]), rows,
                                             float(t[step]), heads[step])
        far = not worst.ok and not worst.pos_err_m <= FAR_OUTSIDE_M
        state = next_state(state, chosen, far=far)
        if chosen.phase >= 1.0 and not lagging:
            completed = True
            break
    plan = rows.plan(completed)
    log.info("baseline %s: demonstration %s (nearest to the first head pose), %d control "
             "step(s) over %.2f s, %d lagging, %d unreachable", name, index.names[demo],
             len(plan.t_s), plan.t_s[-1], np.count_nonzero(plan.flags & FLAG_LAGGING),
             np.count_nonzero(plan.flags & FLAG_UNREACHABLE))
    return BaselineRun(name, demo, index.names[demo], plan,
                       {"name": name, "demonstration": index.names[demo], **extra})


def run_baselines(names: Sequence[str], index: DemoIndex, track: HeadTrack, settings, kin,
                  truth: HeadTrack | None = None,
                  person=None) -> list[tuple[BaselineRun, AdaptResult]]:
    """Each baseline of ``names``, planned, timed and measured as the method is: a list of
    ``(BaselineRun, AdaptResult)``."""
    from headadapt_cli.adapt import result_of_plan

    sampler = HeadSampler.from_track(track, settings.alpha, settings.max_gap_s)
    out = []
    for name in names:
        run = plan_baseline(name, index, sampler, settings, kin)
        out.append((run, result_of_plan(index, track, run.plan, settings, kin, truth, person)))
    return out


def baseline_summaries(run_dir) -> dict:
    """The RunSummary of each baseline written into the run directory ``run_dir``
    (``baselines/<name>/summary.json``), by name in :data:`BASELINES` order; none: ``{}``."""
    import json
    from pathlib import Path

    from headadapt_cli.errors import SchemaError
    from headadapt_cli.outputs import BASELINES_DIR
    from headadapt_cli.summary import RunSummary

    out = {}
    root = Path(run_dir) / BASELINES_DIR
    for name in BASELINES:
        path = root / name / "summary.json"
        if path.is_file():
            try:
                obj = json.loads(path.read_text())
            except (OSError, UnicodeDecodeError, ValueError) as err:
                raise SchemaError(f"unreadable summary.json ({err})", path=path) from err
            out[name] = RunSummary.from_json(obj, source=path)
    return out


def available_baselines() -> tuple[str, ...]:
    """The baselines this installation can run (``dmp`` needs the dmp extra)."""
    try:
        require_dmp()
    except UsageError as err:
        log.warning("%s; running the other baselines only", err)
        return tuple(n for n in BASELINES if n != "dmp")
    return BASELINES
