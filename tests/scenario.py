"""Shared test scenario: demonstrations taught on the real Baxter URDF, head tracks around them."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from headadapt_cli.geometry import pose_inv, pose_mul
from headadapt_cli.sim.teach import teach_demonstration

#: a comfortable left-arm posture (every joint ≥ 20 % of its range from its limits) whose tool
#: z axis points forward, nearly horizontal: the demonstrations' task posture
Q_TASK0 = np.array([0.421, -0.231, -0.309, 1.596, -1.435, 1.295, -0.959])


def _tool_pose() -> np.ndarray:
    from headadapt_cli.kinematics import ArmKinematics

    return ArmKinematics("left").fk(Q_TASK0)


T_BASE_EE_TASK = _tool_pose()


def head_facing_tool(T_base_ee: np.ndarray, distance_m: float) -> np.ndarray:
    """An upright head ``distance_m`` along the tool's z axis, its nose toward the tool."""
    z = Rotation.from_quat(T_base_ee[3:]).apply([0.0, 0.0, 1.0])
    x_head = -np.array([z[0], z[1], 0.0]) / np.linalg.norm(z[:2])
    z_head = np.array([0.0, 0.0, 1.0])
    y_head = np.cross(z_head, x_head)
    R = np.column_stack([x_head, y_head, z_head])
    return np.concatenate([T_base_ee[:3] - distance_m * x_head,
                           Rotation.from_matrix(R).as_quat()])


T_BASE_HEAD_0 = head_facing_tool(T_BASE_EE_TASK, 0.35)
T_HEAD_EE_TASK = pose_mul(pose_inv(T_BASE_HEAD_0), T_BASE_EE_TASK)


def offset_head(dx, dy, dz, yaw_deg=0.0, pitch_deg=0.0, base=T_BASE_HEAD_0) -> np.ndarray:
    """``base`` moved by (dx, dy, dz) [m] in ``base`` and turned by yaw/pitch about its own axes."""
    R = Rotation.from_quat(base[3:]) * Rotation.from_euler("ZY", [yaw_deg, pitch_deg],
                                                           degrees=True)
    return np.concatenate([base[:3] + [dx, dy, dz], R.as_quat()])


def make_demos(kin, n=3, task="book"):
    """``n`` demonstrations, heads spread by a few cm and degrees."""
    offsets = [(0, 0, 0, 0), (0.04, -0.03, 0.02, 8), (-0.03, 0.04, -0.02, -8), (0.02, 0.05, 0.0, 4)]
    return [teach_demonstration(kin, offset_head(*offsets[i % 4][:3], offsets[i % 4][3]),
                                T_HEAD_EE_TASK, name=f"demo{i}", task=task, q_seed=Q_TASK0)
            for i in range(n)]


def write_demo_index(d, kin, n=3):
    """``d/demos.parquet`` of :func:`make_demos` and its index ``d/demos.index`` (β 0.1, k 1),
    written as the commands write them; returns the index path."""
    from headadapt_cli.model import write_demoset
    from headadapt_cli.pipeline import build_index_file

    write_demoset(d / "demos.parquet", make_demos(kin, n))
    build_index_file([d / "demos.parquet"], d / "demos.index", 0.1, 1)
    return d / "demos.index"


def moving_head_track(duration_s=12.0, rate_hz=30.0, shift=(0.05, -0.04, 0.03), yaw_deg=10.0,
                      move=(2.0, 5.0)):
    """Head track offset from every demonstration that moves (and turns) during ``move`` [s]."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    u = np.clip((t - move[0]) / (move[1] - move[0]), 0.0, 1.0)
    u = u * u * (3 - 2 * u)
    T = np.array([offset_head(0.03 + shift[0] * ui, -0.02 + shift[1] * ui, shift[2] * ui,
                              yaw_deg * ui) for ui in u])
    return t, T


def long_hold_demos(kin, n=10, seed=0, hold_s=55.0, task="video"):
    """``n`` demonstrations with a long hold (a minute-long task), heads spread ±4 cm, ±8°."""
    from headadapt_cli.sim.teach import TeachingProfile

    rng = np.random.default_rng(seed)
    profile = TeachingProfile(approach_s=2.5, hold_s=hold_s, retreat_s=2.5)
    demos = []
    for i in range(n):
        dx, dy, dz = rng.uniform(-0.04, 0.04, 3)
        demos.append(teach_demonstration(kin, offset_head(dx, dy, dz, rng.uniform(-8, 8)),
                                         T_HEAD_EE_TASK, name=f"d{i}", task=task,
                                         profile=profile, q_seed=Q_TASK0))
    return demos


def swaying_head_track(duration_s=60.0, rate_hz=20.0):
    """A seated person's slow sway, ±3 cm and ±6°: times (N,) and T_base_head (N, 7)."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    T = np.array([offset_head(0.03 * np.sin(0.2 * x), 0.03 * np.sin(0.13 * x), 0.01,
                              6.0 * np.sin(0.1 * x)) for x in t])
    return t, T
