"""Sample Baxter + Kinect recordings, written into every container by the log and ingest tests.

Not tests themselves: the shared builder of real log files (joint states in the real robot's
17-name layout with separate gripper-finger messages, or the simulator's 19 names; endpoint
states from forward kinematics on the Baxter URDF; gripper states; a head tracker's PoseStamped
in the Kinect's RGB optical frame; the static tf chain of the Kinect).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from headadapt_cli.geometry import pose_inv, pose_mul
from headadapt_cli.logs.writer import open_writer
from headadapt_cli.model import ALL_ARM_JOINTS

T0_NS = 1_700_000_000_000_000_000
REAL_NAMES = tuple(sorted(("head_nod", "head_pan", "torso_t0") + ALL_ARM_JOINTS))
SIM_NAMES = tuple(sorted(("head_pan", "l_gripper_l_finger_joint", "l_gripper_r_finger_joint",
                          "r_gripper_l_finger_joint", "r_gripper_r_finger_joint")
                         + ALL_ARM_JOINTS))
FINGERS = {"left": ("l_gripper_l_finger_joint", "l_gripper_r_finger_joint"),
           "right": ("r_gripper_l_finger_joint", "r_gripper_r_finger_joint")}
CAM_FRAME = "camera_rgb_optical_frame"
TF_MESSAGE_DEFINITION = "geometry_msgs/TransformStamped[] transforms\n"
#: the Kinect chain base -> camera_link -> camera_rgb_frame -> camera_rgb_optical_frame
TF_CHAIN = (
    ("base", "camera_link", np.concatenate(
        [[0.15, 0.0, 0.75], Rotation.from_euler("y", 20, degrees=True).as_quat()])),
    ("camera_link", "camera_rgb_frame", np.array([0.0, -0.045, 0.0, 0, 0, 0, 1.0])),
    ("camera_rgb_frame", CAM_FRAME, np.array([0, 0, 0, -0.5, 0.5, -0.5, 0.5])),
)
CONTAINERS = ("ros1-bag", "rosbag2-sqlite3", "rosbag2-mcap", "mcap-ros2", "mcap-ros1")
SUFFIX = {"ros1-bag": ".bag", "rosbag2-sqlite3": "", "rosbag2-mcap": "", "mcap-ros2": ".mcap",
          "mcap-ros1": ".mcap"}
Q_NEUTRAL = np.array([0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0])


def T_base_cam() -> np.ndarray:
    T = np.array([0, 0, 0, 0, 0, 0, 1.0])
    for _, _, edge in TF_CHAIN:
        T = pose_mul(T, edge)
    return T


@dataclass(frozen=True)
class Recording:
    """Arrays of one session. Stamps [ns]; joints at 100 Hz, gripper 20 Hz, head 30 Hz."""

    t_ns: np.ndarray
    q_rad: np.ndarray          # (N, 14) ALL_ARM_JOINTS order
    grip_t_ns: np.ndarray
    gripper_pct: np.ndarray    # (M, 2)
    head_t_ns: np.ndarray
    T_base_head: np.ndarray    # (K, 7)
    layout: str = "real"

    @property
    def T_cam_head(self) -> np.ndarray:
        return pose_mul(pose_inv(T_base_cam()), self.T_base_head)


def gripper_profile(t_s: np.ndarray, grasps: tuple[tuple[float, float], ...]) -> np.ndarray:
    """Open (100 %) except during each (close, open) time pair [s]: ramps of 0.2 s, to 10 %."""
    g = np.full_like(t_s, 100.0)
    for a, b in grasps:
        down = np.clip((t_s - a) / 0.2, 0, 1)
        up = np.clip((t_s - b) / 0.2, 0, 1)
        g = np.minimum(g, 100.0 - 90.0 * (down - up))
    return g


def make_recording(duration_s: float = 3.0, layout: str = "real", moving: str = "left",
                   grasps: tuple[tuple[float, float], ...] = ((0.8, 2.0),),
                   head_offset_s: float = 0.0) -> Recording:
    """A smooth demonstration: the ``moving`` arm sweeps, the other arm barely moves, the head
    drifts and turns in front of the robot."""
    n = int(round(duration_s * 100)) + 1
    t = np.arange(n) / 100.0
    q = np.tile(np.concatenate([Q_NEUTRAL * [1, 1, -1, 1, -1, 1, -1], Q_NEUTRAL]), (n, 1))
    sweep = np.sin(2 * np.pi * t / duration_s)
    cols = slice(0, 7) if moving == "left" else slice(7, 14)
    still = slice(7, 14) if moving == "left" else slice(0, 7)
    q[:, cols] += np.outer(sweep, [0.4, 0.2, 0.3, -0.3, 0.2, 0.3, 0.5])
    q[:, still] += np.outer(0.01 * sweep, np.ones(7))
    gt = np.arange(int(round(duration_s * 20)) + 1) / 20.0
    g = gripper_profile(gt, grasps)
    g2 = np.column_stack([g, np.full_like(g, 100.0)] if moving == "left" else
                         [np.full_like(g, 100.0), g])
    k = int(round(duration_s * 30)) + 1
    th = head_offset_s + np.arange(k) / 30.0
    yaw = np.pi + 0.3 * np.sin(2 * np.pi * th / duration_s)
    R = Rotation.from_euler("zy", np.column_stack([yaw, 0.1 * np.cos(th)]))
    p = np.column_stack([1.1 + 0.05 * np.sin(th), 0.2 + 0.1 * np.sin(0.7 * th),
                         0.45 + 0.02 * np.cos(th)])
    return Recording(T0_NS + np.round(t * 1e9).astype(np.int64), q,
                     T0_NS + np.round(gt * 1e9).astype(np.int64), g2,
                     T0_NS + np.round(th * 1e9).astype(np.int64),
                     np.column_stack([p, R.as_quat()]), layout)


def endpoint_poses(rec: Recording) -> dict[str, np.ndarray]:
    """``T_base_<arm>_gripper`` (N, 7) by forward kinematics, as the robot reports them."""
    from headadapt_cli.kinematics import ArmKinematics

    return {arm: ArmKinematics(arm).fk_batch(rec.q_rad[:, sl])
            for arm, sl in (("left", slice(0, 7)), ("right", slice(7, 14)))}


def _stamp(t_ns: int, frame: str = "") -> dict:
    return {"stamp": int(t_ns), "frame_id": frame}


def _pose(T: np.ndarray) -> dict:
    return {"position": dict(zip("xyz", map(float, T[:3]))),
            "orientation": dict(zip("xyzw", map(float, T[3:])))}


def joint_messages(rec: Recording) -> list[tuple[int, dict]]:
    """(stamp, JointState dict) in the recording's layout; fingers from the gripper [%]."""
    index = {n: i for i, n in enumerate(ALL_ARM_JOINTS)}
    grip = np.column_stack([np.interp(rec.t_ns, rec.grip_t_ns, rec.gripper_pct[:, k])
                            for k in range(2)])
    out = []
    for i, t in enumerate(rec.t_ns):
        fingers = {}
        for k, arm in enumerate(("left", "right")):
            opening = 0.020833 * grip[i, k] / 100.0
            fingers[FINGERS[arm][0]], fingers[FINGERS[arm][1]] = opening, -opening
        names = REAL_NAMES if rec.layout == "real" else SIM_NAMES
        pos = [rec.q_rad[i, index[n]] if n in index else fingers.get(n, 0.0) for n in names]
        out.append((int(t), {"header": _stamp(t), "name": list(names), "position": pos,
                             "velocity": [0.0] * len(names), "effort": [0.0] * len(names)}))
        if rec.layout == "real" and i % 5 == 0:  # finger joints in their own messages
            for arm in ("left", "right"):
                name = FINGERS[arm][0]
                out.append((int(t), {"header": _stamp(t), "name": [name],
                                     "position": [fingers[name]]}))
    return out


def write_recording(path: Path, container: str, rec: Recording, *, compression: str | None = None,
                    chunk_bytes: int | None = None, endpoint: bool = True,
                    head_topic: str | None = "/head_pose",
                    head_type: str = "geometry_msgs/msg/PoseStamped", tf_static: bool = True,
                    tf_type: str = "tf2_msgs/msg/TFMessage", extra: tuple = ()) -> Path:
    """Write ``rec`` as a Baxter + Kinect log. ``extra``: (topic, msgtype, [(t_ns, msg)]) more
    topics. ``tf_type``: ``tf/msg/tfMessage`` writes /tf_static as older ROS 1 stacks did. Log
    times trail the stamps by 2 ms."""
    kw = {} if compression is None else {"compression": compression}
    if chunk_bytes:
        kw["chunk_bytes"] = chunk_bytes
    lag = 2_000_000
    msgs: list[tuple[int, str, object]] = []
    with open_writer(path, container, **kw) as w:
        w.add_topic("/robot/joint_states", "sensor_msgs/msg/JointState")
        msgs += [(t + lag, "/robot/joint_states", m) for t, m in joint_messages(rec)]
        if endpoint:
            ee = endpoint_poses(rec)
            for arm in ("left", "right"):
                topic = f"/robot/limb/{arm}/endpoint_state"
                w.add_topic(topic, "baxter_core_msgs/msg/EndpointState")
                msgs += [(int(t) + lag, topic, {"header": _stamp(t), "pose": _pose(T)})
                         for t, T in zip(rec.t_ns, ee[arm])]
        for k, arm in enumerate(("left", "right")):
            topic = f"/robot/end_effector/{arm}_gripper/state"
            w.add_topic(topic, "baxter_core_msgs/msg/EndEffectorState")
            msgs += [(int(t) + lag, topic, {"timestamp": int(t), "id": 131073, "enabled": 1,
                                            "position": float(g), "force": 0.0})
                     for t, g in zip(rec.grip_t_ns, rec.gripper_pct[:, k])]
        if head_topic:
            w.add_topic(head_topic, head_type)
            for t, T in zip(rec.head_t_ns, rec.T_cam_head):
                if head_type.endswith("TransformStamped"):
                    msg = {"header": _stamp(t, CAM_FRAME), "child_frame_id": "head",
                           "transform": {"translation": dict(zip("xyz", T[:3])),
                                         "rotation": dict(zip("xyzw", T[3:]))}}
                else:
                    msg = {"header": _stamp(t, CAM_FRAME), "pose": _pose(T)}
                msgs.append((int(t) + lag, head_topic, msg))
        if tf_static:
            w.add_topic("/tf_static", tf_type, latched=True,
                        definition=TF_MESSAGE_DEFINITION if tf_type.startswith("tf/") else None)
            msgs.append((int(rec.t_ns[0]), "/tf_static", {"transforms": [
                {"header": _stamp(rec.t_ns[0], parent), "child_frame_id": child,
                 "transform": {"translation": dict(zip("xyz", T[:3])),
                               "rotation": dict(zip("xyzw", T[3:]))}}
                for parent, child, T in TF_CHAIN]}))
        for topic, msgtype, items in extra:
            w.add_topic(topic, msgtype)
            msgs += [(int(t), topic, m) for t, m in items]
        for t, topic, m in sorted(msgs, key=lambda x: x[0]):
            w.write(topic, t, m)
    return path


def log_path(tmp: Path, container: str, stem: str = "book_01") -> Path:
    return tmp / f"{stem}{SUFFIX[container]}"


def write_csv_and_track(tmp: Path, rec: Recording, stem: str = "book_01") -> tuple[Path, Path]:
    """The same session as a Baxter joint CSV (100 Hz) and a head-track CSV (T_base_head)."""
    from headadapt_cli.logs.baxter_csv import write_joint_csv

    t_s = (rec.t_ns - rec.t_ns[0]) * 1e-9
    grip = np.column_stack([np.interp(rec.t_ns, rec.grip_t_ns, rec.gripper_pct[:, k])
                            for k in range(2)])
    csv_path = tmp / f"{stem}.csv"
    write_joint_csv(csv_path, t_s, rec.q_rad, grip)
    track = write_track_csv(tmp / f"{stem}_head.csv", rec, origin_ns=int(rec.t_ns[0]))
    return csv_path, track


def write_track_csv(path: Path, rec: Recording, origin_ns: int = 0) -> Path:
    """The session's head as a head-track CSV, its times [s] counted from ``origin_ns`` of the
    log's clock (0: the log's own stamps; the joint CSV's first stamp: the CSV's clock)."""
    th = (rec.head_t_ns - origin_ns) * 1e-9
    rows = np.column_stack([th, rec.T_base_head])
    np.savetxt(path, rows, delimiter=",", header="time,x,y,z,qx,qy,qz,qw", comments="",
               fmt="%.17g")
    return path


def with_layout(rec: Recording, layout: str) -> Recording:
    return replace(rec, layout=layout)
