"""Test scenes on any robot: a person's head where the arm reaches the task comfortably, and
demonstrations taught on the robot's URDF by IK'd minimum-jerk paths (the arm's joints and tool
poses agree exactly, as on a real arm)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from headadapt_cli.geometry import pose_interp, pose_mul, quat_rotate
from headadapt_cli.model import Demonstration
from headadapt_cli.sim.scenario import T_head_tool_task, turned
from headadapt_cli.sim.teach import min_jerk


def head_facing(p_head, toward) -> np.ndarray:
    """An upright head at ``p_head`` whose gaze (+x) points at ``toward`` (horizontally)."""
    d = np.asarray(toward, float) - np.asarray(p_head, float)
    yaw = np.arctan2(d[1], d[0])
    return np.concatenate([np.asarray(p_head, float),
                           Rotation.from_euler("z", yaw).as_quat()])


RETRACT_M = 0.15


def _retract(T_task: np.ndarray, retract_m: float) -> np.ndarray:
    T = T_task.copy()
    T[:3] -= retract_m * quat_rotate(T_task[3:], np.array([0.0, 0.0, 1.0]))
    return T


def task_scene(kin, task: str) -> tuple[np.ndarray, np.ndarray]:
    """A head pose (7,) at which the task's tool pose (and the pose ``RETRACT_M`` back from it)
    is reachable with every joint well inside its range, and that joint solution: a few head
    places in front of the robot are tried."""
    T_head_ee = T_head_tool_task(task)
    span = kin.upper_rad - kin.lower_rad
    q0 = kin.q_neutral_rad()
    tool0 = kin.fk(q0)
    # the neutral tool position's direction from the base, heads beyond it
    dirs = [np.array([1.0, 0.0]), np.array([0.7, 0.7]), np.array([0.7, -0.7]),
            np.array([0.0, 1.0]), np.array([0.0, -1.0])]
    if np.linalg.norm(tool0[:2]) > 0.05:
        dirs.insert(0, tool0[:2] / np.linalg.norm(tool0[:2]))
    best = None
    for d in dirs:
        for r in (0.75, 0.9, 0.6):
            for z in (0.45, 0.3, 0.6, 0.15):
                head = head_facing([*(r * d), z], [0.0, 0.0, z])
                T = pose_mul(head, T_head_ee)
                res = kin.solve_cold(T, rng=np.random.default_rng(0), restarts=10)
                if not res.ok:
                    continue
                line = pose_interp(T, _retract(T, RETRACT_M), np.linspace(0.0, 1.0, 12)[1:])
                if not kin.solve_path(line, res.q_rad)[1].all():
                    continue
                margin = float(np.min(np.minimum(res.q_rad - kin.lower_rad,
                                                 kin.upper_rad - res.q_rad) / span))
                if best is None or margin > best[0]:
                    best = (margin, head, res.q_rad)
                if margin > 0.12:
                    return head, res.q_rad
    if best is None:
        raise ValueError(f"no head place where {task} is reachable")
    return best[1], best[2]


def teach(kin, T_base_head, T_head_ee, q_task_seed, *, name: str, task: str,
          approach_s=1.5, hold_s=1.5, retreat_s=1.5, retract_m=RETRACT_M, rate_hz=20.0,
          gripper_pct=100.0) -> Demonstration:
    """A demonstration of ``kin``'s arm reaching ``T_base_head · T_head_ee`` from ``retract_m``
    back along the tool's z axis, holding, and retreating (minimum-jerk in joint space)."""
    T_task = pose_mul(T_base_head, T_head_ee)
    ik = kin.solve(T_task, q_task_seed, q_task_seed)
    assert ik.ok, f"{name}: task pose unreachable ({ik.pos_err_m * 1e3:.1f} mm)"
    q_task = ik.q_rad
    line = pose_interp(T_task, _retract(T_task, retract_m), np.linspace(0.0, 1.0, 12)[1:])
    Q_line, ok, _, _ = kin.solve_path(line, q_task, np.repeat(q_task[None], len(line), axis=0))
    assert ok.all(), f"{name}: start pose unreachable"
    q_start = Q_line[-1]
    dt = 1.0 / rate_hz
    t = np.arange(0.0, approach_s + hold_s + retreat_s + 0.5 * dt, dt)
    blend = (min_jerk(t / approach_s) - min_jerk((t - approach_s - hold_s) / retreat_s))[:, None]
    Q = q_start + blend * (q_task - q_start)
    robot = kin.robot
    q_all = np.empty((len(t), len(robot.all_joint_names)))
    for arm in robot.arms:
        q_all[:, robot.arm_slice(arm.name)] = arm.q_neutral_rad
    q_all[:, robot.arm_slice(kin.arm)] = Q
    return Demonstration(
        name=name, task=task, source="taught", arm=kin.arm, t_s=t,
        T_base_head=np.repeat(np.asarray(T_base_head, float)[None], len(t), axis=0),
        T_base_ee=kin.fk_batch(Q), q_rad=q_all,
        gripper_pct=np.full((len(t), len(robot.arms)), gripper_pct), robot=robot)


#: head offsets of the demonstrations: (dx, dy, dz) [m], yaw [deg]
DEMO_OFFSETS = ((0.0, 0.0, 0.0, 0.0), (0.03, -0.03, 0.02, 6.0), (-0.03, 0.03, -0.02, -6.0))


def task_demos(kin, task: str, n: int = 3, scene=None,
               **teach_options) -> tuple[list[Demonstration], np.ndarray]:
    """``n`` demonstrations of ``task`` with heads a few cm and degrees apart, and the head pose
    of the first (``scene``: (head pose, joint seed) of :func:`task_scene`, found if None)."""
    head0, q_task = task_scene(kin, task) if scene is None else scene
    T_head_ee = T_head_tool_task(task)
    demos = [teach(kin, turned(head0, *DEMO_OFFSETS[i][:3], DEMO_OFFSETS[i][3]), T_head_ee,
                   q_task, name=f"{task}{i}", task=task, **teach_options) for i in range(n)]
    return demos, head0


def moving_track(head0, duration_s=6.0, rate_hz=30.0, shift=(0.03, -0.02, 0.015),
                 yaw_deg=6.0, move=(1.0, 3.0)) -> tuple[np.ndarray, np.ndarray]:
    """A head track that starts at ``head0`` and moves by ``shift`` and ``yaw_deg`` during
    ``move`` [s]: times (N,) and T_base_head (N, 7)."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    u = np.clip((t - move[0]) / (move[1] - move[0]), 0.0, 1.0)
    u = u * u * (3 - 2 * u)
    T = np.array([turned(head0, *(np.asarray(shift) * ui), yaw_deg * ui) for ui in u])
    return t, T


def write_track_csv(path, t, T) -> None:
    """A head-track CSV ``time,x,y,z,qx,qy,qz,qw``."""
    import pandas as pd

    pd.DataFrame(np.column_stack([t, T]),
                 columns=["time", "x", "y", "z", "qx", "qy", "qz", "qw"]).to_csv(path,
                                                                                  index=False)
