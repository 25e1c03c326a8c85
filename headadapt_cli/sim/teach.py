"""Kinesthetic teaching, simulated: a head pose and a head-relative task pose -> a demonstration.

The arm starts ``retract_m`` back along the tool's z axis from the task pose, approaches it along a
minimum-jerk joint path, holds, and retreats. Joint paths are solved on the real URDF and the
end-effector poses are their forward kinematics, so ``T_base_ee`` and ``q_rad`` agree exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from headadapt_cli.errors import InputError
from headadapt_cli.geometry import pose_interp, pose_mul, quat_rotate
from headadapt_cli.model import Demonstration, neutral_arm_rad


@dataclass(frozen=True)
class TeachingProfile:
    """Durations [s] of approach, hold and retreat; retract distance [m]; sample rate [Hz]."""

    approach_s: float = 2.0
    hold_s: float = 1.5
    retreat_s: float = 2.0
    retract_m: float = 0.2
    rate_hz: float = 20.0


def min_jerk(u: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile from 0 to 1 on ``u`` in [0, 1] (zero velocity and acceleration ends)."""
    u = np.clip(u, 0.0, 1.0)
    return u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u)


def teach_path(kin, T_base_head: np.ndarray, T_head_ee_task: np.ndarray, *, name: str,
               profile: TeachingProfile = TeachingProfile(), q_seed: np.ndarray | None = None,
               wobble_rad: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Times (T,) [s] and the joints (T, n) of ``kin.arm`` reaching ``T_base_head ·
    T_head_ee_task`` and back.

    ``wobble_rad`` (n,): a joint-space bump, ``sin(π u)`` over the approach and the retreat, that
    bends the path the way a person guiding the arm does (zero at the ends, so the start and
    task poses are kept)."""
    T_task = pose_mul(T_base_head, T_head_ee_task)
    seed = kin.q_neutral_rad() if q_seed is None else q_seed
    ik = kin.solve(T_task, seed, seed)
    if not ik.ok:
        ik = kin.solve_cold(T_task, rng=np.random.default_rng(0))
    if not ik.ok:
        raise InputError(f"demonstration {name!r}: task pose unreachable "
                         f"({ik.pos_err_m * 1e3:.1f} mm)")
    q_task = ik.q_rad
    T_start = T_task.copy()
    T_start[:3] -= profile.retract_m * quat_rotate(T_task[3:], np.array([0.0, 0.0, 1.0]))
    # follow the straight retreat in small steps so the start keeps the task's arm branch
    line = pose_interp(T_task, T_start, np.linspace(0.0, 1.0, 16)[1:])
    Q_line, ok, _, _ = kin.solve_path(line, q_task, np.repeat(q_task[None], len(line), axis=0))
    if not ok.all():
        raise InputError(f"demonstration {name!r}: start pose unreachable")
    q_start = Q_line[-1]
    dt = 1.0 / profile.rate_hz
    T_total = profile.approach_s + profile.hold_s + profile.retreat_s
    t = np.arange(0.0, T_total + 0.5 * dt, dt)
    up = min_jerk(t / profile.approach_s)
    down = min_jerk((t - profile.approach_s - profile.hold_s) / profile.retreat_s)
    blend = (up - down)[:, None]
    Q = q_start + blend * (q_task - q_start)
    if wobble_rad is not None:
        u_up = np.clip(t / profile.approach_s, 0.0, 1.0)
        u_down = np.clip((t - profile.approach_s - profile.hold_s) / profile.retreat_s, 0.0, 1.0)
        bump = np.sin(np.pi * u_up) - 0.6 * np.sin(np.pi * u_down)
        Q = np.clip(Q + bump[:, None] * np.asarray(wobble_rad, float), kin.lower_rad,
                    kin.upper_rad)
    return t, Q


def robot_rows(kin, Q_arm: np.ndarray) -> np.ndarray:
    """(T, J) every joint of ``kin.robot`` (``all_joint_names`` order): ``kin.arm``'s from
    ``Q_arm`` (T, n), the other arms' at their neutral posture."""
    robot = kin.robot
    q_all = np.tile(np.concatenate([neutral_arm_rad(a, robot) for a in robot.arm_names]),
                    (len(Q_arm), 1))
    q_all[:, robot.arm_slice(kin.arm)] = Q_arm
    return q_all


def teach_demonstration(kin, T_base_head: np.ndarray, T_head_ee_task: np.ndarray, *, name: str,
                        task: str, profile: TeachingProfile = TeachingProfile(),
                        q_seed: np.ndarray | None = None, source: str = "simulated",
                        gripper_pct: float = 100.0,
                        wobble_rad: np.ndarray | None = None) -> Demonstration:
    """A demonstration of ``kin.arm`` reaching ``T_base_head · T_head_ee_task`` and back
    (:func:`teach_path`), on ``kin.robot``."""
    t, Q = teach_path(kin, T_base_head, T_head_ee_task, name=name, profile=profile,
                      q_seed=q_seed, wobble_rad=wobble_rad)
    return Demonstration(
        name=name, task=task, source=source, arm=kin.arm, t_s=t,
        T_base_head=np.repeat(np.asarray(T_base_head, float)[None], len(t), axis=0),
        T_base_ee=kin.fk_batch(Q), q_rad=robot_rows(kin, Q),
        gripper_pct=np.full((len(t), len(kin.robot.arms)), gripper_pct), robot=kin.robot)
