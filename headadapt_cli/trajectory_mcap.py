"""The adapted run as a ROS 2 (cdr) MCAP file, readable by rosbags and viewable in Foxglove.

Topics for Baxter: ``/robot/joint_states`` (sensor_msgs/JointState, both arms' 14 joints, as
Baxter publishes them), ``/robot/end_effector/<side>_gripper/state``
(baxter_core_msgs/EndEffectorState, position in % as in joints.csv); for any other robot
``/joint_states`` with the robot's joint names and, for a gripper stated by its joint(s), those
joints' positions (the % of joints.csv mapped back to the joint's range). Then
``/headadapt/head``, ``/headadapt/ee_target``, ``/headadapt/ee_achieved``
(geometry_msgs/PoseStamped in the robot's base frame), ``/tf`` (base→head, base→ee_target) and
one ``/headadapt/joint_trajectory`` (trajectory_msgs/JointTrajectory of the active arm). Stamps
are in the head track's clock: the run starts at the track's first time (``AdaptResult
.t_origin_ns``; a CSV track that starts at 0 s stays at 0), so the file overlays the session log
the track came from.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from headadapt_cli.model import GRIPPER_ID, POSE_FIELDS
from headadapt_cli.robot import RobotSpec, baxter_robot

_TYPES = ("sensor_msgs/msg/JointState", "geometry_msgs/msg/PoseStamped",
          "tf2_msgs/msg/TFMessage", "trajectory_msgs/msg/JointTrajectory")
_GRIPPER = "baxter_core_msgs/msg/EndEffectorState"



def _stamp(t_ns: int) -> dict:
    return {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}


def _pose(row: np.ndarray) -> dict:
    return {"position": {"x": row[0], "y": row[1], "z": row[2]},
            "orientation": {"x": row[3], "y": row[4], "z": row[5], "w": row[6]}}


def write_trajectory_mcap(path: Path, result, table, robot: RobotSpec | None = None) -> None:
    """Write ``result`` (an adapt.AdaptResult) and its ``trajectory_table`` to ``path``;
    ``robot`` (default Baxter) names the joints, topics and base frame."""
    from mcap_ros2.writer import Writer

    from headadapt_cli.logs.types import CDR, shipped_typestore

    robot = baxter_robot() if robot is None else robot
    store = shipped_typestore(CDR)  # the standard ROS 2 messages and Baxter's
    t0 = int(result.t_origin_ns)
    t_ns = t0 + np.round(result.timed.t_s * 1e9).astype(np.int64)
    poses = {name: table[[f"{name}_{f}" for f in POSE_FIELDS]].to_numpy()
             for name in ("head", "target", "ee")}
    names = list(robot.all_joint_names)
    qd_all = np.zeros_like(result.q_all_rad)
    qd_all[:, robot.arm_slice(result.arm)] = result.timed.qd_rad_s
    positions = result.q_all_rad
    baxter = robot.is_baxter
    joint_topic = "/robot/joint_states" if baxter else "/joint_states"
    if not baxter:
        # grippers stated by their joints: those joints' positions
        extra, cols = [], []
        for k, arm in enumerate(robot.arms):
            if arm.gripper_source == "joint":
                for j in arm.gripper_joints:
                    extra.append(j)
                    cols.append([arm.gripper_position(float(p))
                                 for p in result.gripper_pct[:, k]])
        if extra:
            names += extra
            positions = np.column_stack([positions, np.array(cols).T])
            qd_all = np.column_stack([qd_all, np.zeros((len(qd_all), len(extra)))])
    base = robot.base_frame
    with open(path, "wb") as f:
        w = Writer(f)
        schema = {t: w.register_msgdef(t, store.generate_msgdef(t, ros_version=2)[0])
                  for t in _TYPES}
        js, ps, tf = (schema[t] for t in _TYPES[:3])
        gripper = w.register_msgdef(_GRIPPER, store.generate_msgdef(_GRIPPER, ros_version=2)[0])
        for i, t in enumerate(t_ns.tolist()):
            hdr = {"stamp": _stamp(t), "frame_id": base}
            w.write_message(joint_topic, js, {
                "header": {"stamp": _stamp(t), "frame_id": ""}, "name": names,
                "position": positions[i].tolist(), "velocity": qd_all[i].tolist(),
                "effort": []}, log_time=t, publish_time=t)
            for k, side in enumerate(robot.arm_names if baxter else ()):
                w.write_message(f"/robot/end_effector/{side}_gripper/state", gripper, {
                    "timestamp": _stamp(t), "id": GRIPPER_ID, "enabled": 1,
                    "calibrated": 1, "ready": 1, "moving": 0, "gripping": 0, "missed": 0,
                    "error": 0, "reverse": 0, "position": float(result.gripper_pct[i, k]),
                    "force": 0.0, "state": "", "command": "", "command_sender": "",
                    "command_sequence": 0}, log_time=t, publish_time=t)
            for topic, key in (("/headadapt/head", "head"), ("/headadapt/ee_target", "target"),
                               ("/headadapt/ee_achieved", "ee")):
                w.write_message(topic, ps, {"header": hdr, "pose": _pose(poses[key][i])},
                                log_time=t, publish_time=t)
            transforms = []
            for child, key in (("head", "head"), ("ee_target", "target")):
                r = poses[key][i]
                transforms.append({"header": hdr, "child_frame_id": child, "transform": {
                    "translation": {"x": r[0], "y": r[1], "z": r[2]},
                    "rotation": {"x": r[3], "y": r[4], "z": r[5], "w": r[6]}}})
            w.write_message("/tf", tf, {"transforms": transforms}, log_time=t, publish_time=t)
        points = [{"positions": result.timed.q_rad[i].tolist(),
                   "velocities": result.timed.qd_rad_s[i].tolist(), "accelerations": [],
                   "effort": [], "time_from_start": _stamp(t - t0)}
                  for i, t in enumerate(t_ns.tolist())]
        w.write_message("/headadapt/joint_trajectory", schema[_TYPES[3]], {
            "header": {"stamp": _stamp(t0), "frame_id": base},
            "joint_names": list(robot.arm(result.arm).joint_names), "points": points},
            log_time=t0, publish_time=t0)
        w.finish()
