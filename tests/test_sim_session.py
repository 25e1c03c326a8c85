"""Simulated sessions: the logs hold what the robot publishes, deterministically."""

import json

import numpy as np
import pytest
from entry import run_main
from rosbags.highlevel import AnyReader

from headadapt_cli.geometry import pose_distance, pose_inv, pose_mul
from headadapt_cli.kinematics import ArmKinematics
from headadapt_cli.sim.scenario import T_head_tool_task
from headadapt_cli.sim.session import (
    JOINT_NAMES_REAL,
    TRACKER_TOPIC,
    TRUTH_TOPIC,
    DepthOptions,
    demonstration_sessions,
    session_demonstration,
    track_session,
    write_session_log,
)


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics("left")


@pytest.mark.parametrize("task", ["book", "video", "bottle"])
def test_demonstrations_reach_the_head_relative_task_pose(kin, task):
    sessions = demonstration_sessions(kin, task, 3, seed=1)
    heads = np.array([s.meta["T_base_head_demo"] for s in sessions])
    assert np.ptp(heads[:, :3], axis=0).max() > 0.01      # people sit differently
    durations = [s.t_s[-1] for s in sessions]
    assert np.ptp(durations) > 0.1                          # and teach at their own pace
    for s in sessions:
        demo = session_demonstration(s, kin)
        rel = pose_mul(pose_inv(demo.T_base_head), demo.T_base_ee)
        dp, dr = pose_distance(rel, T_head_tool_task(task)[None])
        assert dp.min() < 0.006 and np.degrees(dr[np.argmin(dp)]) < 2.5   # sway: a few mm


def read_topics(path):
    with AnyReader([path]) as r:
        return {c.topic: (c.msgtype, c.msgcount) for c in r.connections}, r


def test_log_has_the_robot_topics_and_layouts(kin, tmp_path):
    s = demonstration_sessions(kin, "book", 1, seed=0)[0]
    path = tmp_path / "demo.bag"
    counts = write_session_log(path, "ros1-bag", s, kin, seed=0)
    with AnyReader([path]) as r:
        topics = {c.topic: c.msgcount for c in r.connections}
        assert topics == counts
        js = [c for c in r.connections if c.topic == "/robot/joint_states"]
        names = set()
        for _, _, raw in r.messages(connections=js):
            m = r.deserialize(raw, js[0].msgtype)
            names.add(tuple(m.name))
        assert tuple(JOINT_NAMES_REAL) in names
        assert ("l_gripper_l_finger_joint",) in names     # fingers arrive on their own
        tr = [c for c in r.connections if c.topic == TRACKER_TOPIC]
        frames = {r.deserialize(raw, tr[0].msgtype).header.frame_id
                  for _, _, raw in r.messages(connections=tr)}
        assert frames == {"camera_rgb_optical_frame"}
    assert 80 * s.t_s[-1] < topics["/robot/limb/left/endpoint_state"] < 110 * s.t_s[-1]
    assert topics[TRACKER_TOPIC] < topics[TRUTH_TOPIC]    # dropouts


def test_same_seed_gives_identical_files(kin, tmp_path):
    tr = track_session(kin, "video", "moving", seed=3, duration_s=2.0)
    for name in ("a", "b"):
        write_session_log(tmp_path / f"{name}.bag", "ros1-bag", tr, kin, seed=3)
        write_session_log(tmp_path / f"{name}.mcap", "mcap-ros2", tr, kin, seed=3,
                          depth=DepthOptions(160, 120, 10.0))
    assert (tmp_path / "a.bag").read_bytes() == (tmp_path / "b.bag").read_bytes()
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_simulate_command_writes_logs_and_manifest(tmp_path):
    out = tmp_path / "sim"
    r = run_main("simulate", "bottle", "-o", out, "--demos", "2", "--tracks", "1", "--format",
                 "both", "--json")
    assert r.returncode == 0, r.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest == json.loads(r.stdout)
    assert {f["path"] for f in manifest["files"]} == {
        "demos/bottle-demo0.bag", "demos/bottle-demo0.mcap", "demos/bottle-demo1.bag",
        "demos/bottle-demo1.mcap", "tracks/bottle-track-static.bag",
        "tracks/bottle-track-static.mcap"}
    for f in manifest["files"]:
        assert (out / f["path"]).stat().st_size > 1000
    r = run_main("simulate", "bottle", "-o", out)
    assert r.returncode == 2 and "exists" in r.stderr


# --- a Kinova JACO beside a wheelchair -------------------------------------------------------

@pytest.fixture(scope="module")
def jaco():
    from headadapt_cli.robot import preset_robot

    return ArmKinematics(preset_robot("jaco"))


@pytest.mark.parametrize("task", ["book", "video", "bottle"])
def test_jaco_demonstrations_reach_the_task_pose_from_beside_the_wheelchair(jaco, task):
    from headadapt_cli.sim.scenario import setting

    where = setting(jaco.robot)
    sessions = demonstration_sessions(jaco, task, 2, seed=1)
    for s in sessions:
        assert s.q_rad.shape[1] == 6 and "wheelchair" in s.setting.description
        demo = session_demonstration(s, jaco)
        rel = pose_mul(pose_inv(demo.T_base_head), demo.T_base_ee)
        dp, dr = pose_distance(rel, where.T_head_tool(task)[None])
        assert dp.min() < 0.006 and np.degrees(dr[np.argmin(dp)]) < 2.5
        # the person sits beside the arm's base, the head at wheelchair height above it
        head = demo.T_base_head[0, :3]
        assert 0.4 < head[2] < 0.6 and 0.35 < np.hypot(head[0], head[1]) < 0.65
        assert np.all(np.isfinite(demo.q_rad))
        assert np.all((demo.q_rad >= jaco.lower_rad) & (demo.q_rad <= jaco.upper_rad))


def test_jaco_log_has_the_kinova_ros_topics(jaco, tmp_path):
    s = track_session(jaco, "bottle", "moving", seed=2, duration_s=1.0)
    path = tmp_path / "jaco.mcap"
    counts = write_session_log(path, "mcap-ros2", s, jaco, seed=2)
    tool_topic = "/j2s6s200_driver/out/tool_pose"
    assert set(counts) == {"/tf_static", "/joint_states", tool_topic, TRUTH_TOPIC, TRACKER_TOPIC}
    with AnyReader([path]) as r:
        conns = {c.topic: c for c in r.connections}
        assert conns["/joint_states"].msgtype == "sensor_msgs/msg/JointState"
        states = [r.deserialize(raw, "sensor_msgs/msg/JointState")
                  for _, _, raw in r.messages(connections=[conns["/joint_states"]])]
        poses = [r.deserialize(raw, "geometry_msgs/msg/PoseStamped")
                 for _, _, raw in r.messages(connections=[conns[tool_topic]])]
    assert len(states) == len(poses) == len(s.t_s) == counts["/joint_states"]
    assert list(states[0].name) == [f"j2s6s200_joint_{i}" for i in range(1, 7)] + [
        "j2s6s200_joint_finger_1", "j2s6s200_joint_finger_2"]
    np.testing.assert_allclose(states[0].position[:6], s.q_arm_rad[0], atol=1e-12)
    np.testing.assert_allclose(states[0].position[6:], 0.0, atol=1e-12)     # open: 0 rad
    # the driver's tool pose is the tool frame's forward kinematics in j2s6s200_link_base
    assert poses[0].header.frame_id == "j2s6s200_link_base"
    p = poses[0].pose
    T_link_ee = np.array([p.position.x, p.position.y, p.position.z, p.orientation.x,
                          p.orientation.y, p.orientation.z, p.orientation.w])
    T_base_link = jaco.fk(s.q_arm_rad[0], frame="j2s6s200_link_base")
    dp, dr = pose_distance(pose_mul(T_base_link, T_link_ee)[None], jaco.fk(s.q_arm_rad[0])[None])
    assert dp[0] < 1e-9 and dr[0] < 1e-9


def test_simulate_command_on_jaco_and_an_unknown_robot(tmp_path, capsys):
    from entry import run

    out = tmp_path / "jaco"
    code, stdout, err = run(capsys, "simulate", "book", "--robot", "jaco", "-o", out, "--demos",
                            "1", "--tracks", "1", "--format", "mcap")
    assert code == 0, err
    assert "of task book on jaco" in stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["robot"] == "jaco" and manifest["arm"] == "arm"
    assert [f["path"] for f in manifest["files"]] == ["demos/book-demo0.mcap",
                                                      "tracks/book-track-static.mcap"]
    assert all("/joint_states" in f["topics"] for f in manifest["files"])
    code, _, err = run(capsys, "simulate", "book", "--robot", "ur5", "-o", tmp_path / "ur5")
    assert code == 2 and "unknown robot 'ur5' for simulate; one of baxter, jaco" in err
    assert not (tmp_path / "ur5").exists()
