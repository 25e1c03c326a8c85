"""Random scenes of a seated person for training and measuring the head-pose forest.

A head pose is drawn uniformly over ``PoseRanges`` (angles of :func:`frames.ypr_from_matrix`,
depth of the head centre, head centre in the image away from the borders); the torso turns part of
the way with the head and carries it on the neck; a chair, a wall at a random distance and tilt,
and sometimes a hand or an object in front of the face complete the scene. Frames "without a
person" put the person behind the camera and keep the chair, wall and objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.geometry import matrix_to_quat, pose_inv, pose_mul, quat_to_matrix
from headadapt_cli.headpose.frames import matrix_from_ypr
from headadapt_cli.sim.person import (
    R_CAM_FACING,
    Chair,
    Occluder,
    Scene,
    SubjectShape,
    random_occluder,
    rot_y,
    rot_z,
)


@dataclass(frozen=True)
class PoseRanges:
    """Uniform ranges of the head pose: ± angles [deg], head-centre depth [m], and the fraction
    of the image width/height kept free at each border for the projected head centre."""

    yaw_deg: float = 75.0
    pitch_deg: float = 60.0
    roll_deg: float = 30.0
    z_min_m: float = 0.6
    z_max_m: float = 1.5
    border: float = 0.15


def sample_head_pose(rng: np.random.Generator, camera: PinholeCamera,
                     ranges: PoseRanges) -> NDArray[np.float64]:
    """``T_cam_head`` (7,) drawn over ``ranges``."""
    b = ranges.border
    W, H = camera.size_px()
    u = rng.uniform(b, 1.0 - b) * W
    v = rng.uniform(b, 1.0 - b) * H
    z = rng.uniform(ranges.z_min_m, ranges.z_max_m)
    c = np.array([(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z])
    ang = np.radians([ranges.yaw_deg, ranges.pitch_deg, ranges.roll_deg]) * rng.uniform(-1, 1, 3)
    R = matrix_from_ypr(*ang)
    return np.concatenate([c, matrix_to_quat(R)])


def scene_for_head(rng: np.random.Generator, subject: SubjectShape,
                   T_cam_head: NDArray[np.float64], *, occlusion_prob: float = 0.0,
                   chair_prob: float = 0.85, wall_prob: float = 0.9) -> Scene:
    """A scene whose person carries the head at ``T_cam_head`` on the neck."""
    R_head = quat_to_matrix(T_cam_head[3:])
    fwd = R_head[:, 0]
    head_yaw = np.arctan2(fwd[0], -fwd[2])   # towards the person's left (camera +x) > 0
    body_yaw = 0.35 * head_yaw + rng.normal(0.0, np.radians(10.0))
    lean = rng.uniform(-0.15, 0.2)
    R_upright = R_CAM_FACING @ rot_z(body_yaw)
    R_torso = R_upright @ rot_y(lean)
    R_th = R_torso.T @ R_head
    T_torso_head = np.concatenate([subject.neck_pivot_torso_m - R_th @ subject.neck_pivot_head_m,
                                   matrix_to_quat(R_th)])
    T_cam_torso = pose_mul(T_cam_head, pose_inv(T_torso_head))
    chair = None
    if rng.random() < chair_prob:
        back = np.array([-0.035 - subject.torso_half_depth_m - 0.025, 0.0, -0.26])
        chair = Chair(np.concatenate([T_cam_torso[:3] + R_upright @ back,
                                      matrix_to_quat(R_upright)]))
    wall, normal = _wall(rng, T_cam_head[2], wall_prob)
    occ: tuple[Occluder, ...] = ()
    if rng.random() < occlusion_prob:
        occ = (random_occluder(rng, subject, T_cam_head),)
    return Scene(subject, T_cam_torso, wall, normal, chair, occ)


def _wall(rng: np.random.Generator, z_head: float, wall_prob: float):
    if rng.random() >= wall_prob:
        return None, (0.0, 0.0, 1.0)
    tilt = rng.normal(0.0, np.radians(10.0), 2)
    n = np.array([np.sin(tilt[0]), np.sin(tilt[1]), 1.0])
    n /= np.linalg.norm(n)
    return float((z_head + rng.uniform(0.3, 1.5)) * n[2]), tuple(float(x) for x in n)


def empty_scene(rng: np.random.Generator, subject: SubjectShape,
                camera: PinholeCamera) -> tuple[Scene, NDArray[np.float64]]:
    """A scene without a person in view (the person stands behind the camera): a chair, a wall,
    maybe an object; returns the scene and the (invisible) ``T_cam_head``."""
    T_cam_head = np.array([0.0, 0.0, -5.0, 0.0, 0.0, 0.0, 1.0])
    T_cam_torso = np.array([0.0, 0.3, -5.0, 0.0, 0.0, 0.0, 1.0])
    z = rng.uniform(0.8, 2.0)
    x = rng.uniform(-0.3, 0.3) * z
    chair = None
    if rng.random() < 0.8:
        R = R_CAM_FACING @ rot_z(rng.uniform(-1.0, 1.0))
        chair = Chair(np.concatenate([[x, rng.uniform(0.0, 0.3), z], matrix_to_quat(R)]))
    wall, normal = _wall(rng, z, 0.9)
    occ: tuple[Occluder, ...] = ()
    if rng.random() < 0.5:
        target = np.concatenate([[rng.uniform(-0.3, 0.3) * z, rng.uniform(-0.2, 0.2) * z,
                                  z - 0.3], [0.0, 0.0, 0.0, 1.0]])
        occ = (random_occluder(rng, subject, pose_mul(target, [0, 0, 0.25, 0, 0, 0, 1.0]),
                               kind=("sphere", "box")[int(rng.integers(2))]),)
    return Scene(subject, T_cam_torso, wall, normal, chair, occ), T_cam_head
