"""Where things are in a simulated session: the robot, the person, the Kinect, the tasks.

A :class:`Setting` places a robot's arm and a person for each robot the simulator knows
(:data:`SIM_ROBOTS`): Baxter standing before a person, its Kinect on the head mount; a Kinova JACO
mounted on the right side rail of a wheelchair beside the person sitting in it, a Kinect on a mast
before the wheelchair. The robot's own facts (URDF, joints, gripper) come from its
:class:`~headadapt_cli.robot.RobotSpec`.

Frames follow METHOD.md (the robot's base frame, ``head``, ``ee``) and the Kinect driver's tf
chain ``camera_link → camera_{rgb,depth}_frame → camera_{rgb,depth}_optical_frame`` (the optical
frames 2.5 cm apart). All poses (7,) ``x, y, z, qx, qy, qz, qw``; metres, radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from headadapt_cli.errors import UsageError
from headadapt_cli.geometry import pose_mul
from headadapt_cli.robot import RobotSpec
from headadapt_cli.tasks import task_spec

#: optical frame (z forward, x right, y down) in its REP-103 parent frame (x forward, z up)
R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _pose(R: np.ndarray, p) -> np.ndarray:
    return np.concatenate([np.asarray(p, float), Rotation.from_matrix(R).as_quat()])


def look_at_optical(eye, target) -> np.ndarray:
    """``T_base_optical`` of a camera at ``eye`` looking at ``target`` with its image upright."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return _pose(np.column_stack([x, np.cross(z, x), z]), eye)


@dataclass(frozen=True)
class KinectRig:
    """A Kinect mounted on the robot: ``T_base_link`` and the driver's static tf chain."""

    T_base_link: np.ndarray
    rgb_y_m: float = -0.045
    depth_y_m: float = -0.020

    def static_transforms(self) -> list[tuple[str, str, np.ndarray]]:
        """(parent, child, T_parent_child) of ``/tf_static``."""
        optical = _pose(R_LINK_OPTICAL, [0.0, 0.0, 0.0])
        return [("base", "camera_link", self.T_base_link),
                ("camera_link", "camera_rgb_frame", np.array([0, self.rgb_y_m, 0, 0, 0, 0, 1.0])),
                ("camera_rgb_frame", "camera_rgb_optical_frame", optical),
                ("camera_link", "camera_depth_frame",
                 np.array([0, self.depth_y_m, 0, 0, 0, 0, 1.0])),
                ("camera_depth_frame", "camera_depth_optical_frame", optical)]

    def T_base(self, frame: str) -> np.ndarray:
        """Pose of ``camera_*`` frame ``frame`` in ``base``."""
        chain = {child: (parent, T) for parent, child, T in self.static_transforms()}
        T = np.array([0, 0, 0, 0, 0, 0, 1.0])
        while frame != "base":
            parent, T_pc = chain[frame]
            T = pose_mul(T_pc, T)
            frame = parent
        return T


def default_rig(T_base_head_nominal: np.ndarray) -> KinectRig:
    """A Kinect on Baxter's head mount, 0.45 m above the base origin, looking at the person."""
    T_opt = look_at_optical([0.15, 0.05, 0.45], T_base_head_nominal[:3])
    R_opt = Rotation.from_quat(T_opt[3:]).as_matrix()
    return KinectRig(_pose(R_opt @ R_LINK_OPTICAL.T, T_opt[:3]))


def nominal_head(arm: str = "left") -> np.ndarray:
    """Where the person's head is: in front of the robot, turned toward the demonstrating arm."""
    y, yaw = (0.45, 150.0) if arm == "left" else (-0.45, -150.0)
    return _pose(Rotation.from_euler("z", yaw, degrees=True).as_matrix(), [1.2, y, 0.35])


def comfortable_solution(kin, T_base_ee: np.ndarray, tries: int = 8) -> np.ndarray:
    """Of several cold IK solutions of ``T_base_ee``, the one farthest from its joint limits
    (relative to each joint's range): the posture a person would guide the arm into."""
    best, best_margin = None, -np.inf
    span = kin.upper_rad - kin.lower_rad
    for seed in range(tries):
        r = kin.solve_cold(T_base_ee, rng=np.random.default_rng(seed))
        if r.ok:
            margin = np.min(np.minimum(r.q_rad - kin.lower_rad, kin.upper_rad - r.q_rad) / span)
            if margin > best_margin:
                best, best_margin = r.q_rad, margin
    if best is None:
        raise ValueError("task pose unreachable")
    return best


#: the tool at the task: its z axis toward the face (−x of the head), its x axis up (z of head)
_R_HEAD_TOOL = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


def T_head_tool_task(task: str, R_head_tool: np.ndarray = _R_HEAD_TOOL) -> np.ndarray:
    """The demonstrated tool pose at the task, relative to the head (``T_head_ee``), the tool
    turned ``R_head_tool`` (its z axis toward the face; the default: Baxter's)."""
    spec = task_spec(task)
    p = spec.params
    # the tool's task point ``sim_distance_m`` along the gaze axis from the head's
    target = p.task_point_head + np.array([spec.sim_distance_m, 0.0, 0.0])
    return _pose(R_head_tool, target - R_head_tool @ p.task_point_ee)


# --- the robots' settings ------------------------------------------------------------------------

#: the robots the simulator places beside a person
SIM_ROBOTS = ("baxter", "jaco")

#: A JACO on the wheelchair's right side rail, its base at armrest height by the front of the
#: seat: the wheelchair faces the base's −y (the side the arm's home posture reaches to), the
#: person's left is +x. The seated person's head centre is 0.50 m above the arm's base, 0.40 m to
#: its left and 0.30 m behind it.
WHEELCHAIR_HEAD_M = (0.40, 0.30, 0.50)
WHEELCHAIR_YAW_DEG = -90.0
#: the Kinect on a mast before the wheelchair, 0.70 m ahead of the head and 0.20 m to its right
WHEELCHAIR_KINECT_M = (0.20, -0.40, 0.55)
#: the tool at the task, its z axis toward the face: JACO's tool frame points its x axis out of
#: the hand, so the hand reaches across the face from the arm's side (the person's right), turned
#: 50° down about z (coming from above the shoulder): every joint at least 12 % of its range from
#: its limits over the three tasks' demonstrations
_R_HEAD_TOOL_SIDE = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]) @ \
    Rotation.from_euler("z", 50.0, degrees=True).as_matrix()


@dataclass(frozen=True, eq=False)
class Setting:
    """A robot's arm beside a person: ``robot`` and the teaching ``arm``, the person's nominal
    head pose ``T_base_head`` (7,), the Kinect ``rig``, the tool's orientation at the task
    relative to the head ``R_head_tool`` (3, 3), and what it is (``description``)."""

    robot: RobotSpec
    arm: str
    T_base_head: np.ndarray
    rig: KinectRig
    R_head_tool: np.ndarray
    description: str

    def T_head_tool(self, task: str) -> np.ndarray:
        """The demonstrated tool pose of ``task`` relative to the head."""
        return T_head_tool_task(task, self.R_head_tool)


def setting(robot: RobotSpec, arm: str | None = None) -> Setting:
    """Where ``robot``'s ``arm`` (default: its first) and the person are; a UsageError for a
    robot the simulator has no setting for."""
    a = robot.arm(arm).name
    if robot.name == "baxter":
        H0 = nominal_head(a)
        return Setting(robot, a, H0, default_rig(H0), _R_HEAD_TOOL,
                       f"a person standing before Baxter, turned toward its {a} arm")
    if robot.name == "jaco":
        H0 = _pose(Rotation.from_euler("z", WHEELCHAIR_YAW_DEG, degrees=True).as_matrix(),
                   WHEELCHAIR_HEAD_M)
        T_opt = look_at_optical(WHEELCHAIR_KINECT_M, H0[:3])
        R_link = Rotation.from_quat(T_opt[3:]).as_matrix() @ R_LINK_OPTICAL.T
        return Setting(robot, a, H0, KinectRig(_pose(R_link, T_opt[:3])), _R_HEAD_TOOL_SIDE,
                       "a person in a wheelchair, the JACO on its right side rail")
    raise UsageError(f"the simulator has no setting for robot {robot.name!r}; one of "
                     f"{', '.join(SIM_ROBOTS)}")


def perturb(T: np.ndarray, rng: np.random.Generator, pos_m: float, yaw_deg: float,
            pitch_deg: float, roll_deg: float) -> np.ndarray:
    """``T`` moved by up to ``pos_m`` per axis and turned by up to the given angles (own axes)."""
    d = rng.uniform(-1, 1, 3) * pos_m
    a = rng.uniform(-1, 1, 3) * [yaw_deg, pitch_deg, roll_deg]
    R = Rotation.from_quat(T[3:]) * Rotation.from_euler("ZYX", a, degrees=True)
    return np.concatenate([T[:3] + d, R.as_quat()])


def turned(T: np.ndarray, dx=0.0, dy=0.0, dz=0.0, yaw_deg=0.0, pitch_deg=0.0,
           roll_deg=0.0) -> np.ndarray:
    """``T`` moved by (dx, dy, dz) in ``base`` and turned about its own axes."""
    R = Rotation.from_quat(T[3:]) * Rotation.from_euler("ZYX", [yaw_deg, pitch_deg, roll_deg],
                                                         degrees=True)
    return np.concatenate([T[:3] + [dx, dy, dz], R.as_quat()])
