"""Simulated sessions: demonstrations taught by a person, head tracks to adapt to, and the logs a
robot with a Kinect records of them (FORMATS.md), in the robot's
:class:`~headadapt_cli.sim.scenario.Setting`.

Everything is deterministic for a seed. The robot's topics are those of the real robot. Baxter:
``/robot/joint_states`` at 100 Hz with the 17-name layout plus the gripper fingers as separate
one-name messages, ``/robot/limb/<arm>/endpoint_state`` at 100 Hz, the gripper state at 20 Hz.
Kinova JACO (kinova-ros): ``/joint_states`` at 100 Hz with the arm's joints and the finger joints
(their angle, from the gripper's opening) and ``/<type>_driver/out/tool_pose`` at 100 Hz in
``<type>_link_base``. Both: ``/tf_static`` with the Kinect's chain; the person's head, the
ground truth on ``/sim/head_pose_truth`` (the robot's base frame), and a tracker-like estimate on
``/head_tracker/pose`` in ``camera_rgb_optical_frame`` with noise, dropouts and latency;
optionally 16UC1 depth frames on ``/camera/depth/image_raw`` (``camera_depth_optical_frame``)
with ``camera_info`` and RGB.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from headadapt_cli.errors import InputError
from headadapt_cli.geometry import pose_inv, pose_mul, quat_rotate, resample_poses
from headadapt_cli.model import GRIPPER_ID, Demonstration
from headadapt_cli.sim.scenario import (
    KinectRig,
    Setting,
    comfortable_solution,
    perturb,
    setting,
    turned,
)
from headadapt_cli.sim.teach import TeachingProfile, robot_rows, teach_path

T0_NS = 1_700_000_000_000_000_000   # sessions start at a fixed epoch: byte-identical reruns
JOINT_NAMES_REAL = ("head_nod", "head_pan", "left_e0", "left_e1", "left_s0", "left_s1", "left_w0",
                    "left_w1", "left_w2", "right_e0", "right_e1", "right_s0", "right_s1",
                    "right_w0", "right_w1", "right_w2", "torso_t0")
FINGERS = {"left": ("l_gripper_l_finger_joint", "l_gripper_r_finger_joint"),
           "right": ("r_gripper_l_finger_joint", "r_gripper_r_finger_joint")}
TRACKS = ("static", "turn", "moving", "leave", "lean", "turn-away")
TRACKER_TOPIC = "/head_tracker/pose"
TRUTH_TOPIC = "/sim/head_pose_truth"
DEPTH_TOPIC = "/camera/depth/image_raw"
DEPTH_INFO_TOPIC = "/camera/depth/camera_info"
RGB_TOPIC = "/camera/rgb/image_color"
RGB_INFO_TOPIC = "/camera/rgb/camera_info"
#: the joint states of a ROS arm stack other than Baxter's (kinova-ros, ros_control)
JOINT_STATES_TOPIC = "/joint_states"


@dataclass(frozen=True)
class TrackerModel:
    """A head tracker's errors: noise σ [m, rad], dropout rate, one long gap [s], latency [s]."""

    pos_sigma_m: float = 0.002
    rot_sigma_rad: float = np.radians(1.0)
    dropout: float = 0.03
    gap_s: float = 0.7
    latency_s: float = 0.05
    rate_hz: float = 30.0


@dataclass(frozen=True)
class Session:
    """One recording in ``setting``: the robot's joints (100 Hz) and the person's true head track.

    ``t_s`` (T,) [s]; ``q_rad`` (T, J) every joint of the robot (``all_joint_names`` order;
    Baxter: both arms); ``gripper_pct`` (T,) of ``arm``; ``head_t_s`` (H,), ``T_base_head``
    (H, 7) the truth at the tracker's rate. ``subject_index``: which of the seed's subject shapes
    the person is (the same person sits for the demonstrations and the test tracks);
    ``stream_index`` seeds this recording's noise.
    """

    name: str
    task: str
    arm: str
    t_s: np.ndarray
    q_rad: np.ndarray
    gripper_pct: np.ndarray
    head_t_s: np.ndarray
    T_base_head: np.ndarray
    setting: Setting
    subject_index: int = 0
    stream_index: int = 0
    kind: str = "demonstration"
    meta: dict = field(default_factory=dict)

    @property
    def rig(self) -> KinectRig:
        return self.setting.rig

    @property
    def q_arm_rad(self) -> np.ndarray:
        """(T, n) the joints of ``arm``."""
        return self.q_rad[:, self.setting.robot.arm_slice(self.arm)]


def _human_profile(rng: np.random.Generator) -> TeachingProfile:
    return TeachingProfile(approach_s=float(rng.uniform(2.2, 3.2)),
                           hold_s=float(rng.uniform(2.0, 3.0)),
                           retreat_s=float(rng.uniform(1.8, 2.6)),
                           retract_m=float(rng.uniform(0.17, 0.23)), rate_hz=100.0)


def _sway(t: np.ndarray, rng: np.random.Generator, amp_m: float, amp_deg: float,
          T_base_head: np.ndarray) -> np.ndarray:
    """A seated person's slow sway around ``T_base_head``."""
    f = rng.uniform(0.1, 0.3, 4)
    ph = rng.uniform(0, 2 * np.pi, 4)
    s = [np.sin(2 * np.pi * f[i] * t + ph[i]) for i in range(4)]
    return np.array([turned(T_base_head, amp_m * s[0][k], amp_m * s[1][k], 0.5 * amp_m * s[2][k],
                            amp_deg * s[3][k]) for k in range(len(t))])


def demonstration_sessions(kin, task: str, n: int, seed: int, subject: int = 0) -> list[Session]:
    """``n`` demonstrations of ``task`` by ``kin.arm`` of ``kin.robot``, each with its own head
    pose and timing.

    Heads spread ±4 cm and ±10° yaw, ±6° pitch, ±4° roll around the setting's nominal head; the
    path to the head-relative task pose wobbles a little (a via-point bump in joint space), as a
    person guiding the arm does.
    """
    rng = np.random.default_rng([seed, 1])
    where = setting(kin.robot, kin.arm)
    H0 = where.T_base_head
    T_rel = where.T_head_tool(task)
    seed_q = comfortable_solution(kin, pose_mul(H0, T_rel))
    sessions = []
    for i in range(n):
        name = f"{task}-demo{i}"
        for _attempt in range(50):   # a person sits where the arm can reach the task pose
            head = H0 if i == 0 else perturb(H0, rng, 0.04, 10.0, 6.0, 4.0)
            profile = _human_profile(rng)
            try:
                t, Q = teach_path(kin, head, T_rel, name=name, profile=profile, q_seed=seed_q,
                                  wobble_rad=rng.normal(0.0, 0.04, kin.n_joints))
                break
            except InputError:
                continue
        else:
            raise InputError(f"no reachable head pose found for demonstration {i} of {task}")
        head_t = np.arange(0.0, t[-1] + 1e-9, 1.0 / TrackerModel.rate_hz)
        sessions.append(Session(
            name=name, task=task, arm=kin.arm, t_s=t, q_rad=robot_rows(kin, Q),
            gripper_pct=np.full(len(t), 100.0), head_t_s=head_t,
            T_base_head=_sway(head_t, rng, 0.004, 1.0, head), setting=where,
            subject_index=subject, stream_index=i,
            meta={"T_base_head_demo": head.tolist()}))
    return sessions


def track_session(kin, task: str, kind: str, seed: int, duration_s: float = 10.0,
                  rest_q_rad: np.ndarray | None = None, subject: int = 0) -> Session:
    """A head track to adapt to, with its truth (the arm rests at ``rest_q_rad``).

    ``static``: offset 5 cm and turned 12° from every demonstration; ``turn``: a slow turn of 25°
    in yaw and 8° in pitch; ``moving``: moves 6 cm and turns 12° between 2 s and 5 s;
    ``leave``: drifts 15 cm and 30° out of the demonstrated range; ``lean``: leans 12 cm
    toward the arm (toward its forearm at the task pose, and 3 cm down, looking 10° down)
    during the approach, between 0.5 s and 2 s, and stays so; ``turn-away``: turns 40° away
    from the arm (yaw, to the person's left for the left arm) between 3 s and 4.5 s, during the
    hold.
    """
    if kind not in TRACKS:
        raise ValueError(f"track kind must be one of {TRACKS}, not {kind!r}")
    rng = np.random.default_rng([seed, 2, TRACKS.index(kind)])
    where = setting(kin.robot, kin.arm)
    H0 = where.T_base_head
    t = np.arange(0.0, duration_s, 1.0 / TrackerModel.rate_hz)

    def ramp(t0: float, t1: float) -> np.ndarray:
        u = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
        return u * u * (3.0 - 2.0 * u)

    if kind == "static":
        u = np.ones_like(t)
        moves = (0.05, -0.03, 0.02, 12.0, 0.0)
    elif kind == "turn":
        u = ramp(0.0, duration_s)
        moves = (0.0, 0.0, 0.0, 25.0, 8.0)
    elif kind == "moving":
        u = ramp(2.0, 5.0)
        moves = (0.04, -0.04, 0.02, 12.0, 0.0)
    elif kind == "leave":
        u = ramp(1.0, duration_s * 0.7)
        moves = (0.12, -0.08, 0.05, 30.0, 0.0)
    elif kind == "lean":
        u = ramp(0.5, 2.0)
        # toward the forearm (the arm's fifth joint) as it holds the task pose
        q_task = comfortable_solution(kin, pose_mul(H0, where.T_head_tool(task)))
        toward = kin.fk(q_task, frame=kin.joint_names[4])[:2] - H0[:2]
        toward = 0.12 * toward / np.linalg.norm(toward)
        moves = (float(toward[0]), float(toward[1]), -0.03, 0.0, 10.0)
    else:
        u = ramp(3.0, 4.5)
        moves = (0.0, 0.0, 0.0, 40.0 if kin.arm == "left" else -40.0, 0.0)
    T = np.array([turned(H0, moves[0] * uk, moves[1] * uk, moves[2] * uk, yaw_deg=moves[3] * uk,
                         pitch_deg=moves[4] * uk) for uk in u])
    sway = _sway(t, rng, 0.003, 0.8, np.array([0, 0, 0, 0, 0, 0, 1.0]))
    T = pose_mul(T, sway)
    q_rest = kin.q_neutral_rad() if rest_q_rad is None else rest_q_rad
    ts = np.arange(0.0, duration_s, 0.01)
    q_all = robot_rows(kin, np.repeat(np.asarray(q_rest, float)[None], len(ts), axis=0))
    return Session(name=f"{task}-track-{kind}", task=task, arm=kin.arm, t_s=ts, q_rad=q_all,
                   gripper_pct=np.full(len(ts), 100.0), head_t_s=t, T_base_head=T,
                   setting=where, subject_index=subject,
                   stream_index=100 + TRACKS.index(kind), kind="track",
                   meta={"track": kind})


def tracker_observations(session: Session, model: TrackerModel, seed: int):
    """What a head tracker publishes: (stamp [s], log time [s], T_cam_head) per detection.

    Stamps are capture times; messages are logged ``latency_s`` later; a random ``dropout``
    fraction and one ``gap_s`` gap are missing; the pose is in ``camera_rgb_optical_frame``.
    """
    rng = np.random.default_rng([seed, 3, session.stream_index])
    T_base_cam = session.rig.T_base("camera_rgb_optical_frame")
    T_cam_head = pose_mul(pose_inv(T_base_cam)[None], session.T_base_head)
    n = len(session.head_t_s)
    keep = rng.random(n) >= model.dropout
    if model.gap_s > 0 and session.head_t_s[-1] > 3 * model.gap_s:
        g0 = rng.uniform(0.3, 0.7) * session.head_t_s[-1]
        keep &= ~((session.head_t_s >= g0) & (session.head_t_s < g0 + model.gap_s))
    from scipy.spatial.transform import Rotation

    noise_R = Rotation.from_rotvec(rng.normal(0.0, model.rot_sigma_rad, (n, 3)))
    noisy = T_cam_head.copy()
    noisy[:, :3] += rng.normal(0.0, model.pos_sigma_m, (n, 3))
    noisy[:, 3:] = (Rotation.from_quat(T_cam_head[:, 3:]) * noise_R).as_quat()
    idx = np.flatnonzero(keep)
    return session.head_t_s[idx], session.head_t_s[idx] + model.latency_s, noisy[idx]


# --- writing ---------------------------------------------------------------------------------

def _stamp(t_s: float) -> int:
    return T0_NS + int(round(t_s * 1e9))


def _pose_msg(T: np.ndarray) -> dict:
    return {"position": {"x": T[0], "y": T[1], "z": T[2]},
            "orientation": {"x": T[3], "y": T[4], "z": T[5], "w": T[6]}}


def _camera_info(camera, frame_id: str, t_ns: int) -> dict:
    K = [camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0]
    P = [camera.fx, 0.0, camera.cx, 0.0, 0.0, camera.fy, camera.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return {"header": {"stamp": t_ns, "frame_id": frame_id}, "height": camera.height,
            "width": camera.width, "distortion_model": "plumb_bob", "d": [0.0] * 5, "k": K,
            "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], "p": P}


@dataclass(frozen=True)
class DepthOptions:
    """Depth (and RGB) frames to render into a log: size [px], rate [Hz], RGB on/off."""

    width: int = 640
    height: int = 480
    rate_hz: float = 30.0
    rgb: bool = True


def write_session_log(path, container: str, session: Session, kin, seed: int, *,
                      tracker: TrackerModel | None = TrackerModel(),
                      depth: DepthOptions | None = None, compression: str | None = None,
                      progress: Callable[[float], None] | None = None) -> dict:
    """Write ``session`` as the robot would record it; returns counts per topic.

    ``tracker=None`` leaves the head-pose topic out (the depth frames are then the only source of
    the head pose, besides the ground truth).
    """
    from headadapt_cli.logs.writer import open_writer

    counts: dict[str, int] = {}
    events: list[tuple[int, int, str, dict]] = []   # (log time, order, topic, message)

    def emit(t_log_s: float, topic: str, msg: dict) -> None:
        events.append((_stamp(t_log_s), len(events), topic, msg))
        counts[topic] = counts.get(topic, 0) + 1

    transforms = [{"header": {"stamp": T0_NS, "frame_id": parent}, "child_frame_id": child,
                   "transform": {"translation": {"x": T[0], "y": T[1], "z": T[2]},
                                 "rotation": {"x": T[3], "y": T[4], "z": T[5], "w": T[6]}}}
                  for parent, child, T in session.rig.static_transforms()]
    emit(0.0, "/tf_static", {"transforms": transforms})
    topics = {"/tf_static": "tf2_msgs/msg/TFMessage"}
    if kin.robot.is_baxter:
        topics.update(_baxter_messages(session, kin, emit))
    else:
        topics.update(_joint_state_messages(session, kin, emit))
    base = kin.robot.base_frame
    for t, T in zip(session.head_t_s, session.T_base_head):
        emit(t, TRUTH_TOPIC, {"header": {"stamp": _stamp(t), "frame_id": base},
                              "pose": _pose_msg(T)})
    if tracker is not None:
        for stamp_s, log_s, T in zip(*tracker_observations(session, tracker, seed)):
            emit(log_s, TRACKER_TOPIC, {"header": {"stamp": _stamp(stamp_s),
                                                   "frame_id": "camera_rgb_optical_frame"},
                                        "pose": _pose_msg(T)})
    topics[TRUTH_TOPIC] = "geometry_msgs/msg/PoseStamped"
    if tracker is not None:
        topics[TRACKER_TOPIC] = "geometry_msgs/msg/PoseStamped"
    frames = _depth_frames(session, depth, seed) if depth is not None else None
    if depth is not None:
        topics.update({DEPTH_TOPIC: "sensor_msgs/msg/Image",
                       DEPTH_INFO_TOPIC: "sensor_msgs/msg/CameraInfo"})
        if depth.rgb:
            topics.update({RGB_TOPIC: "sensor_msgs/msg/Image",
                           RGB_INFO_TOPIC: "sensor_msgs/msg/CameraInfo"})
    events.sort(key=lambda e: (e[0], e[1]))
    options = {} if compression is None and container == "ros1-bag" else {
        "compression": compression}
    with open_writer(path, container, **options) as w:
        for topic, msgtype in topics.items():
            w.add_topic(topic, msgtype, latched=topic == "/tf_static")
        pending = iter(events)
        nxt = next(pending, None)
        for frame_t_ns, frame_msgs in (frames if frames is not None else ()):
            while nxt is not None and nxt[0] <= frame_t_ns:
                w.write(nxt[2], nxt[0], nxt[3])
                nxt = next(pending, None)
            for topic, msg in frame_msgs:
                w.write(topic, frame_t_ns, msg)
                counts[topic] = counts.get(topic, 0) + 1
            if progress is not None:
                progress((frame_t_ns - T0_NS) / 1e9 / max(session.t_s[-1], 1e-9))
        while nxt is not None:
            w.write(nxt[2], nxt[0], nxt[3])
            nxt = next(pending, None)
    return counts


def _baxter_messages(session: Session, kin, emit: Callable[[float, str, dict], None]
                     ) -> dict[str, str]:
    """Baxter's joint states (17 names, fingers on their own), endpoint and gripper states;
    returns their topics and types."""
    arm = session.arm
    T_ee = kin.fk_batch(session.q_arm_rad)
    index = {n: i for i, n in enumerate(kin.robot.all_joint_names)}
    fingers = FINGERS[arm]
    for k, t in enumerate(session.t_s):
        stamp = _stamp(t)
        pos = [0.0 if n.startswith(("head", "torso")) else float(session.q_rad[k, index[n]])
               for n in JOINT_NAMES_REAL]
        emit(t, "/robot/joint_states", {"header": {"stamp": stamp, "frame_id": ""},
                                        "name": list(JOINT_NAMES_REAL), "position": pos,
                                        "velocity": [0.0] * 17, "effort": [0.0] * 17})
        if k % 5 == 0:
            finger = 0.020833 * session.gripper_pct[k] / 100.0
            for name, sign in zip(fingers, (1.0, -1.0)):
                emit(t, "/robot/joint_states", {"header": {"stamp": stamp, "frame_id": ""},
                                                "name": [name], "position": [sign * finger],
                                                "velocity": [0.0], "effort": [0.0]})
            emit(t, f"/robot/end_effector/{arm}_gripper/state", {
                "timestamp": stamp, "id": GRIPPER_ID, "enabled": 1, "calibrated": 1, "ready": 1,
                "moving": 0, "gripping": 0, "missed": 0, "error": 0, "reverse": 0,
                "position": float(session.gripper_pct[k]), "force": 0.0, "state": "{}",
                "command": "", "command_sender": "", "command_sequence": 0})
        emit(t, f"/robot/limb/{arm}/endpoint_state", {
            "header": {"stamp": stamp, "frame_id": "base"}, "pose": _pose_msg(T_ee[k]),
            "twist": {"linear": {"x": 0.0, "y": 0.0, "z": 0.0},
                      "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
            "wrench": {"force": {"x": 0.0, "y": 0.0, "z": 0.0},
                       "torque": {"x": 0.0, "y": 0.0, "z": 0.0}}})
    return {"/robot/joint_states": "sensor_msgs/msg/JointState",
            f"/robot/end_effector/{arm}_gripper/state": "baxter_core_msgs/msg/EndEffectorState",
            f"/robot/limb/{arm}/endpoint_state": "baxter_core_msgs/msg/EndpointState"}


def kinova_driver(kin) -> str | None:
    """The kinova-ros driver's robot type of a Kinova arm (``j2s6s200``, the prefix of its joint
    names ``j2s6s200_joint_1 …``), None for another arm."""
    if kin.robot.name != "jaco":
        return None
    return kin.spec.joint_names[0].rsplit("_joint_", 1)[0]


def tool_pose_topic(kin) -> tuple[str, str] | None:
    """(topic, frame) of the tool pose the arm's ROS driver publishes (kinova-ros:
    ``/<type>_driver/out/tool_pose`` in ``<type>_link_base``), None if it publishes none."""
    driver = kinova_driver(kin)
    if driver is None:
        return None
    return f"/{driver}_driver/out/tool_pose", f"{driver}_link_base"


def _joint_state_messages(session: Session, kin, emit: Callable[[float, str, dict], None]
                          ) -> dict[str, str]:
    """A ROS arm stack's ``/joint_states`` (the arm's joints, then its gripper joints at the
    gripper's opening) and the driver's tool pose, if it publishes one; returns their topics
    and types."""
    spec = kin.spec
    names = list(spec.joint_names) + list(spec.gripper_joints)
    Q = session.q_arm_rad
    zeros = [0.0] * len(names)
    for k, t in enumerate(session.t_s):
        finger = spec.gripper_position(float(session.gripper_pct[k]))
        pos = [float(q) for q in Q[k]] + [finger] * len(spec.gripper_joints)
        emit(t, JOINT_STATES_TOPIC, {"header": {"stamp": _stamp(t), "frame_id": ""},
                                     "name": names, "position": pos, "velocity": zeros,
                                     "effort": zeros})
    topics = {JOINT_STATES_TOPIC: "sensor_msgs/msg/JointState"}
    tool = tool_pose_topic(kin)
    if tool is not None:
        topic, frame = tool
        T_frame_ee = pose_mul(pose_inv(kin.fk(Q[0], frame=frame))[None], kin.fk_batch(Q))
        for t, T in zip(session.t_s, T_frame_ee):
            emit(t, topic, {"header": {"stamp": _stamp(t), "frame_id": frame},
                            "pose": _pose_msg(T)})
        topics[topic] = "geometry_msgs/msg/PoseStamped"
    return topics


def _depth_frames(session: Session, opts: DepthOptions, seed: int):
    """Rendered (log time, [(topic, message)]) per depth frame, one at a time (streamed)."""
    from headadapt_cli.sim.kinect import depth_to_mm, kinect_depth_camera, kinect_rgb_camera
    from headadapt_cli.sim.person import Scene, subject_shapes
    from headadapt_cli.sim.render import render_depth, render_rgb

    subject = subject_shapes(session.subject_index + 1, seed)[session.subject_index]
    cam_d = kinect_depth_camera(opts.width, opts.height)
    cam_rgb = kinect_rgb_camera(opts.width, opts.height)
    T_base_depth = session.rig.T_base("camera_depth_optical_frame")
    T_rgb_depth = pose_mul(pose_inv(session.rig.T_base("camera_rgb_optical_frame")),
                           T_base_depth)
    T_cam_head0 = pose_mul(pose_inv(T_base_depth), session.T_base_head[0])
    scene0 = Scene.facing(subject, T_cam_head0[:3])
    # the body keeps its orientation and follows the head's translation; the head turns on it
    t_torso_head = subject.T_torso_head()[:3]
    rng = np.random.default_rng([seed, 4, session.stream_index])
    t_frames = np.arange(0.0, session.t_s[-1], 1.0 / opts.rate_hz)
    heads = resample_poses(session.head_t_s, session.T_base_head, t_frames)
    for t, T_base_head in zip(t_frames, heads):
        T_cam_head = pose_mul(pose_inv(T_base_depth), T_base_head)
        T_cam_torso = scene0.T_cam_torso.copy()
        T_cam_torso[:3] = T_cam_head[:3] - quat_rotate(T_cam_torso[3:], t_torso_head)
        scene = replace(scene0, T_cam_torso=T_cam_torso)
        frame = render_depth(cam_d, scene, T_cam_head, rng=rng)
        stamp = _stamp(t)
        mm = depth_to_mm(frame.depth_m)
        msgs = [(DEPTH_TOPIC, {"header": {"stamp": stamp, "frame_id": "camera_depth_optical_frame"},
                               "height": cam_d.height, "width": cam_d.width, "encoding": "16UC1",
                               "is_bigendian": 0, "step": cam_d.size_px()[0] * 2,
                               "data": mm.view(np.uint8).reshape(-1)}),
                (DEPTH_INFO_TOPIC, _camera_info(cam_d, "camera_depth_optical_frame", stamp))]
        if opts.rgb:
            scene_rgb = scene.transformed(T_rgb_depth)
            bgr = render_rgb(cam_rgb, scene_rgb, pose_mul(T_rgb_depth, T_cam_head))
            rgb_header = {"stamp": stamp, "frame_id": "camera_rgb_optical_frame"}
            msgs += [(RGB_TOPIC, {"header": rgb_header,
                                  "height": cam_rgb.height, "width": cam_rgb.width,
                                  "encoding": "bgr8", "is_bigendian": 0,
                                  "step": cam_rgb.size_px()[0] * 3,
                                  "data": np.ascontiguousarray(bgr).reshape(-1)}),
                     (RGB_INFO_TOPIC, _camera_info(cam_rgb, "camera_rgb_optical_frame", stamp))]
        yield stamp, msgs


def session_demonstration(session: Session, kin, rate_hz: float = 20.0) -> Demonstration:
    """The ground-truth demonstration of a session on a ``rate_hz`` clock (for tests)."""
    t = np.arange(0.0, session.t_s[-1] + 1e-9, 1.0 / rate_hz)
    q = np.column_stack([np.interp(t, session.t_s, c) for c in session.q_rad.T])
    return Demonstration(name=session.name, task=session.task, source="truth", arm=session.arm,
                         t_s=t,
                         T_base_head=resample_poses(session.head_t_s, session.T_base_head, t),
                         T_base_ee=kin.fk_batch(q[:, kin.robot.arm_slice(session.arm)]),
                         q_rad=q, gripper_pct=np.full((len(t), len(kin.robot.arms)), 100.0),
                         robot=kin.robot)
