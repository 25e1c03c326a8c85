"""Any arm, not only Baxter: JACO (6 joints, three continuous), Panda (7), SO-101 (5) through the
data model, IK and adapt; files of schema version 1 still read as Baxter's."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from robot_scenario import moving_track, task_demos, write_track_csv

from headadapt_cli.cli import main
from headadapt_cli.errors import InputError
from headadapt_cli.index import read_index
from headadapt_cli.kinematics import ArmKinematics
from headadapt_cli.model import read_demoset, write_demoset
from headadapt_cli.robot import preset_robot

#: (head position, head quaternion, joint seed) per robot and task, found by
#: robot_scenario.task_scene (fixed here: the search takes seconds)
SCENES = {
    ("jaco", "book"): ([0.9, 0.0, 0.6], [0.0, 0.0, 1.0, 0.0],
                       [4.739, 5.278, 5.218, 3.142, 3.202, -0.027]),
    ("jaco", "bottle"): ([0.0, 0.9, 0.6], [0.0, 0.0, -0.7071, 0.7071],
                         [6.268, 1.202, 2.237, 6.283, 4.177, 0.015]),
    ("panda", "book"): ([0.63, 0.63, 0.6], [0.0, 0.0, -0.9239, 0.3827],
                        [0.671, -1.081, 0.309, -2.631, 1.849, 3.176, -0.791]),
    ("panda", "video"): ([0.0, 0.9, 0.6], [0.0, 0.0, -0.7071, 0.7071],
                         [0.567, -1.273, 0.853, -2.632, 2.306, 2.513, -0.699]),
    ("panda", "bottle"): ([0.75, 0.0, 0.6], [0.0, 0.0, 1.0, 0.0],
                          [-1.89, 1.33, 2.157, -2.558, -2.42, 2.364, 2.217]),
    # JACO's tool, pointed out at the face 0.64 m away, can back off only 3 cm along its axis
    ("jaco", "video"): ([1.1, 0.0, 0.4], [0.0, 0.0, 1.0, 0.0],
                        [4.709, 5.285, 3.859, 3.142, 4.568, 0.003]),
}
#: how far a demonstration starts back from the task along the tool's z axis [m], where not the
#: scenario's default
RETRACT_M = {("jaco", "video"): 0.03}


def run_cli(*args):
    """``headadapt ARGS`` through the real entry point, in this process: (exit code, everything
    it printed)."""
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        with pytest.raises(SystemExit) as exit_:
            main([str(a) for a in args])
    return exit_.value.code, buf.getvalue()


@pytest.fixture(scope="module")
def kins():
    return {name: ArmKinematics(preset_robot(name)) for name in ("jaco", "panda", "so101")}


def _scene(kin, task):
    found = SCENES.get((kin.robot.name, task))
    if found is None:
        return None
    p, q, seed = found
    return np.array([*p, *q]), np.array(seed)


def test_continuous_joints_are_one_angle_each_and_unwrapped(kins):
    kin = kins["jaco"]
    assert kin.n_joints == 6 and kin.continuous.tolist() == [True, False, False, True, False,
                                                             True]
    # modelled revolute within 2π of the neutral posture
    q0 = kin.q_neutral_rad()
    assert np.allclose(kin.upper_rad[kin.continuous] - q0[kin.continuous], 2 * np.pi)
    # a log that wraps at ±π comes out without 2π jumps, in range, with the same tool poses
    t = np.linspace(0.0, 1.0, 40)
    Q = q0 + np.outer(t, [2.5, 0.2, -0.2, 2.0, 0.1, 3.0])
    wrapped = (Q + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(np.diff(wrapped, axis=0)).max() > 6.0
    Q_back = kin.unwrap(wrapped)
    assert np.abs(np.diff(Q_back, axis=0)).max() < 0.2
    assert (Q_back >= kin.lower_rad).all() and (Q_back <= kin.upper_rad).all()
    assert np.allclose(kin.fk_batch(Q_back)[:, :3], kin.fk_batch(Q)[:, :3], atol=1e-9)


def test_five_joint_arm_holds_the_position_and_reports_the_orientation(kins):
    kin = kins["so101"]
    assert kin.underactuated
    q = kin.q_neutral_rad()
    T = kin.fk(q)
    # the same position, the tool turned 20° about its x axis: no 5-joint posture has both
    from scipy.spatial.transform import Rotation

    R = Rotation.from_quat(T[3:]) * Rotation.from_euler("x", 20, degrees=True)
    target = np.concatenate([T[:3], R.as_quat()])
    r = kin.solve(target, q)
    assert r.ok
    assert r.pos_err_m <= 1e-3
    assert 0.0 < r.rot_err_rad < np.radians(20.0) + 1e-6
    # a path along it: every waypoint's position within 1 mm
    path = np.repeat(target[None], 5, axis=0)
    path[:, 0] += np.linspace(0.0, 0.02, 5)
    Q, ok, pos_err, rot_err = kin.solve_path(path, q)
    assert ok.all() and pos_err.max() <= 1e-3 and rot_err.max() > 0.01


@pytest.fixture(scope="module")
def jaco_book(tmp_path_factory, kins):
    d = tmp_path_factory.mktemp("jaco")
    kin = kins["jaco"]
    demos, head0 = task_demos(kin, "book", n=2, scene=_scene(kin, "book"))
    write_demoset(d / "demos.parquet", demos)
    t, T = moving_track(head0, duration_s=5.0)
    write_track_csv(d / "track.csv", t, T)
    code, out = run_cli("index", str(d / "demos.parquet"), "-o", str(d / "demos.index"))
    assert code == 0, out
    assert "robot jaco" in out
    res = run_cli("adapt", str(d / "demos.index"), str(d / "track.csv"), "-o", str(d / "run"),
                  "--task", "book", "--truth", str(d / "track.csv"), "--no-plots")
    return d, res


@pytest.mark.parametrize("robot,task", [k for k in SCENES if k != ("jaco", "book")])
def test_tasks_end_to_end_on_other_arms(tmp_path, kins, robot, task):
    kin = kins[robot]
    extra = {"retract_m": RETRACT_M[robot, task]} if (robot, task) in RETRACT_M else {}
    demos, head0 = task_demos(kin, task, n=2, scene=_scene(kin, task), **extra)
    write_demoset(tmp_path / "demos.parquet", demos)
    t, T = moving_track(head0, duration_s=4.0, move=(0.8, 2.4))
    write_track_csv(tmp_path / "track.csv", t, T)
    assert run_cli("index", tmp_path / "demos.parquet", "-o", tmp_path / "d.index")[0] == 0
    code, out = run_cli("adapt", tmp_path / "d.index", tmp_path / "track.csv", "-o",
                        tmp_path / "run", "--task", task, "--truth", tmp_path / "track.csv",
                        "--no-plots", "--no-person-check")
    # (these scenes place a head where each arm reaches it, with no body below it in mind; the
    # person check is tested on the simulator's scenes, JACO's included)
    assert code == 0, out
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["robot"]["name"] == robot and s["metrics"]["ik_failures"] == 0
    assert s["task_metrics"]["pass"] is True, s["task_metrics"]


def test_jaco_files_carry_the_robot(jaco_book, kins):
    d, _ = jaco_book
    demos = read_demoset(d / "demos.parquet")
    assert demos[0].robot.name == "jaco" and demos[0].arm == "arm"
    assert demos[0].q_rad.shape[1] == 6
    index = read_index(d / "demos.index")
    assert index.robot.name == "jaco"
    cols = pd.read_parquet(d / "demos.parquet").columns
    assert "j2s6s200_joint_1" in cols and "gripper" in cols and "left_s0" not in cols


def test_jaco_book_adapts_in_the_robots_names(jaco_book):
    d, (code, out) = jaco_book
    assert code == 0, out
    summary = json.loads((d / "run" / "summary.json").read_text())
    assert summary["robot"]["name"] == "jaco" and summary["arm"] == "arm"
    assert summary["metrics"]["task_pass"] is True
    assert summary["metrics"]["ik_failures"] == 0
    joints = pd.read_csv(d / "run" / "joints.csv")
    assert list(joints.columns) == ["time", *(f"j2s6s200_joint_{i}" for i in range(1, 7)),
                                    "gripper"]
    # continuous joints: no 2π jumps in the output
    assert np.abs(np.diff(joints.iloc[:, 1:7].to_numpy(), axis=0)).max() < 0.2
    from rosbags.highlevel import AnyReader

    with AnyReader([d / "run" / "trajectory.mcap"]) as r:
        conns = {c.topic: c for c in r.connections}
        assert "/joint_states" in conns and "/robot/joint_states" not in conns
        _, _, raw = next(r.messages([conns["/joint_states"]]))
        msg = r.deserialize(raw, conns["/joint_states"].msgtype)
        assert list(msg.name)[:6] == [f"j2s6s200_joint_{i}" for i in range(1, 7)]
        assert "j2s6s200_joint_finger_1" in list(msg.name)


def test_an_index_refuses_another_urdf(jaco_book, tmp_path):
    d, _ = jaco_book
    other = tmp_path / "kinova_edited.urdf"
    other.write_text(preset_robot("jaco").urdf_path.read_text() + "\n<!-- edited -->\n")
    code, out = run_cli("adapt", str(d / "demos.index"), str(d / "track.csv"), "-o",
                        str(tmp_path / "run"), "--urdf", str(other))
    assert code == 1
    assert "demos.index" in out and "kinova.urdf" in out
    assert "SHA-256" in out and "kinova_edited.urdf" in out
    assert not (tmp_path / "run").exists()
    code, out = run_cli("adapt", str(d / "demos.index"), str(d / "track.csv"), "-o",
                        str(tmp_path / "run"), "--robot", "panda")
    assert code == 1 and "written for robot jaco" in out
    with pytest.raises(InputError, match="written for robot jaco"):
        read_demoset(d / "demos.parquet", preset_robot("baxter"))


def test_a_demoset_of_schema_1_still_adapts_as_baxter(tmp_path):
    import pyarrow.parquet as pq
    from scenario import make_demos, moving_head_track

    write_demoset(tmp_path / "new.parquet", make_demos(ArmKinematics("left"), 2))
    table = pq.read_table(tmp_path / "new.parquet")
    meta = {k: v for k, v in table.schema.metadata.items() if k != b"headadapt.robot"}
    meta[b"headadapt.schema"] = b"headadapt.demoset/1"
    pq.write_table(table.replace_schema_metadata(meta), tmp_path / "old.parquet")
    (demo, _) = read_demoset(tmp_path / "old.parquet")
    assert demo.robot.name == "baxter" and demo.q_rad.shape[1] == 14
    with pytest.raises(InputError, match="schema version 1 holds Baxter's"):
        read_demoset(tmp_path / "old.parquet", preset_robot("jaco"))
    t, T = moving_head_track(duration_s=3.0)
    write_track_csv(tmp_path / "track.csv", t, T)
    assert run_cli("index", str(tmp_path / "old.parquet"), "-o",
                   str(tmp_path / "d.index"))[0] == 0
    code, out = run_cli("adapt", str(tmp_path / "d.index"), str(tmp_path / "track.csv"), "-o",
                        str(tmp_path / "run"), "--no-plots")
    assert code == 0, out
    joints = pd.read_csv(tmp_path / "run" / "joints.csv")
    assert list(joints.columns)[:2] == ["time", "left_s0"] and "right_gripper" in joints.columns
    code, out = run_cli("adapt", str(tmp_path / "d.index"), str(tmp_path / "track.csv"), "-o",
                        str(tmp_path / "run2"), "--robot", "jaco")
    assert code == 1 and "written for robot baxter" in out
    # an index of schema version 1 (no robot entry, as written before) is Baxter's
    from headadapt_cli.index import _digest

    with np.load(tmp_path / "d.index") as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"]))
    meta = {k: v for k, v in meta.items() if k not in ("robot", "sha256")}
    meta["schema"] = "headadapt.index/1"
    meta["sha256"] = _digest(arrays, meta)
    with open(tmp_path / "old.index", "wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
    assert read_index(tmp_path / "old.index").robot.name == "baxter"
    with pytest.raises(InputError, match="schema version 1 holds Baxter's"):
        read_index(tmp_path / "old.index", preset_robot("panda"))


def test_arm_joints_need_their_frames(tmp_path):
    code, out = run_cli("index", str(tmp_path / "x.parquet"), "-o", str(tmp_path / "x.index"),
                        "--arm-joints", "a,b")
    assert code == 2
    assert "--arm-joints needs --urdf, --base-frame, --tool-frame" in out


# --- ingest of any arm's log ---------------------------------------------------------------

def _jaco_recording(kin, n=41, rate_hz=20.0):
    """Joints of a JACO motion (continuous joint 1 passing ±π), the fingers half closed, and an
    upright head 0.4 m in front of the tool."""
    t = np.arange(n) / rate_hz
    q0 = kin.q_neutral_rad()
    u = t / t[-1]
    Q = q0 + np.outer(np.sin(np.pi * u), [-1.8, 0.15, -0.1, 0.3, 0.2, 0.4])
    T_ee = kin.fk_batch(Q)
    head = T_ee[0].copy()
    head[0] += 0.4
    head[3:] = [0.0, 0.0, 1.0, 0.0]
    return t, Q, head


def _write_jaco_log(path, container, kin, t, Q, head):
    from headadapt_cli.logs.writer import open_writer

    names = [*kin.joint_names, "j2s6s200_joint_finger_1", "j2s6s200_joint_finger_2"]
    wrapped = (Q + np.pi) % (2 * np.pi) - np.pi          # as a driver publishes them
    with open_writer(path, container) as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        w.add_topic("/head_pose", "geometry_msgs/msg/PoseStamped")
        for ti, q in zip(t, wrapped):
            ns = 10**9 + int(round(ti * 1e9))
            w.write("/joint_states", ns, {"header": {"stamp": ns}, "name": names,
                                          "position": [*q, 0.65, 0.65]})
            w.write("/head_pose", ns, {"header": {"stamp": ns, "frame_id": "base"},
                                       "pose": {"position": dict(zip("xyz", head[:3])),
                                                "orientation": dict(zip("xyzw", head[3:]))}})


@pytest.mark.parametrize("container", ["mcap-ros2", "ros1-bag"])
def test_ingest_a_jaco_log(tmp_path, kins, container):
    kin = kins["jaco"]
    t, Q, head = _jaco_recording(kin)
    log_path = tmp_path / ("feed.mcap" if container == "mcap-ros2" else "feed.bag")
    _write_jaco_log(log_path, container, kin, t, Q, head)
    code, out = run_cli("ingest", log_path, "-o", tmp_path / "d.parquet", "--robot", "jaco")
    assert code == 0, out
    assert "arm arm (the robot's arm)" in out and "end-effector forward kinematics" in out
    (demo,) = read_demoset(tmp_path / "d.parquet")
    assert demo.robot.name == "jaco" and demo.arm == "arm"
    # unwrapped: the recorded motion, no 2π jump; tool poses its forward kinematics
    q = demo.q_arm_rad
    assert np.abs(np.diff(q, axis=0)).max() < 0.2
    np.testing.assert_allclose(q[0], Q[0], atol=1e-6)
    np.testing.assert_allclose(demo.T_base_ee[:, :3], kin.fk_batch(q)[:, :3], atol=1e-9)
    # fingers 0.65 rad of 0 (open) … 1.3 (closed): half open
    np.testing.assert_allclose(demo.gripper_pct[:, 0], 50.0, atol=1e-6)
    # Baxter's arm is not in this log; --arm is Baxter's
    code, out = run_cli("ingest", log_path, "-o", tmp_path / "e.parquet", "--robot", "jaco",
                        "--arm", "left")
    assert code == 2 and "robot jaco has one arm; --arm is for Baxter" in out
    assert not (tmp_path / "e.parquet").exists()


def test_ingest_a_generic_joint_csv(tmp_path, kins):
    kin = kins["panda"]
    t = np.arange(30) / 20.0
    Q = kin.q_neutral_rad() + np.outer(np.sin(t), np.linspace(0.1, 0.3, 7))
    cols = ["time", *kin.joint_names, "gripper"]
    pd.DataFrame(np.column_stack([t, Q, np.full(len(t), 80.0)]), columns=cols).to_csv(
        tmp_path / "rec.csv", index=False)
    head = kin.fk(Q[0])
    head[0] += 0.4
    write_track_csv(tmp_path / "head.csv", t, np.repeat(head[None], len(t), axis=0))
    code, out = run_cli("ingest", tmp_path / "rec.csv", "--head-track", tmp_path / "head.csv",
                        "-o", tmp_path / "d.parquet", "--robot", "panda")
    assert code == 0, out
    (demo,) = read_demoset(tmp_path / "d.parquet")
    assert demo.robot.name == "panda"
    np.testing.assert_allclose(demo.q_arm_rad[0], Q[0], atol=1e-9)
    np.testing.assert_allclose(demo.gripper_pct, 80.0)
    # the Baxter layout is not this robot's
    code, out = run_cli("ingest", tmp_path / "rec.csv", "--head-track", tmp_path / "head.csv",
                        "-o", tmp_path / "b.parquet")
    assert code == 1 and "no arm joint column of robot baxter" in out


def test_five_joint_arm_adapts_and_says_which_axes_were_not_held(tmp_path, kins):
    from headadapt_cli.model import Demonstration
    from headadapt_cli.sim.scenario import turned

    kin = kins["so101"]
    t = np.arange(0.0, 3.0, 0.05)
    q0 = kin.q_neutral_rad()
    Q = q0 + np.outer(np.sin(np.pi * t / t[-1]), [0.2, 0.1, -0.1, 0.1, 0.0])
    T_ee = kin.fk_batch(Q)
    head = np.array([T_ee[0, 0] + 0.3, T_ee[0, 1], T_ee[0, 2], 0.0, 0.0, 1.0, 0.0])
    robot = kin.robot
    demo = Demonstration(name="d0", task="generic", source="taught", arm="arm", t_s=t,
                         T_base_head=np.repeat(head[None], len(t), axis=0), T_base_ee=T_ee,
                         q_rad=Q, gripper_pct=np.full((len(t), 1), 100.0), robot=robot)
    write_demoset(tmp_path / "d.parquet", [demo])
    # the head turns 15° and drops 2 cm: the tool should turn with it, which 5 joints cannot
    tt = np.arange(0.0, 3.0, 1 / 30)
    u = np.clip(tt / 1.5, 0.0, 1.0)
    track = np.array([turned(head, 0.0, 0.0, -0.02 * x, 15.0 * x, 10.0 * x) for x in u])
    write_track_csv(tmp_path / "track.csv", tt, track)
    assert run_cli("index", tmp_path / "d.parquet", "-o", tmp_path / "d.index")[0] == 0
    code, out = run_cli("adapt", tmp_path / "d.index", tmp_path / "track.csv", "-o",
                        tmp_path / "run", "--no-plots")
    assert code == 0, out
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["robot"]["name"] == "so101"
    assert s["metrics"]["ik_failures"] == 0 and s["ik"]["max_pos_err_mm"] <= 1.0
    assert s["ik"]["orientation_held"] is False and s["ik"]["axes_not_held"]
    assert set(s["ik"]["axes_not_held"]) <= {"x", "y", "z"}
    assert max(s["ik"]["max_rot_err_deg_about"].values()) > 0.6


def test_robot_file_starts_from_a_preset_and_refuses_what_it_cannot_hold(tmp_path):
    """A TOML robot file: ``preset`` and the keys that replace its values, the URDF relative to
    the file; an unknown key, a missing arm key or a file that is not TOML named with the file."""
    from headadapt_cli.robot import robot_from_toml

    panda = preset_robot("panda")
    f = tmp_path / "lab.toml"
    f.write_text('preset = "panda"\nname = "lab_panda"\n[[arm]]\n'
                 f'neutral_rad = {[0.0] * 7}\n')
    spec = robot_from_toml(f)
    assert spec.name == "lab_panda" and spec.urdf_path == panda.urdf_path
    assert spec.arm().joint_names == panda.arm().joint_names
    assert spec.arm().q_neutral_rad == (0.0,) * 7 and panda.arm().q_neutral_rad != (0.0,) * 7
    (tmp_path / "arm.urdf").write_text(panda.urdf_path.read_text())
    f.write_text('name = "x"\nurdf = "arm.urdf"\nbase_frame = "panda_link0"\n[[arm]]\n'
                 f'joints = {list(panda.arm().joint_names)}\ntool_frame = "panda_hand"\n')
    assert robot_from_toml(f).urdf_path == tmp_path / "arm.urdf"
    cases = {'preset = "panda"\ncolour = "red"\n': "unknown robot file key(s) colour; expected",
             'name = "x"\nurdf = "arm.urdf"\nbase_frame = "b"\n[[arm]]\njoints = ["a"]\n':
                 "[[arm]] 1: key 'tool_frame' missing",
             "preset = \n": "not a TOML robot file"}
    for text, message in cases.items():
        f.write_text(text)
        with pytest.raises(InputError) as err:
            robot_from_toml(f)
        assert message in str(err.value) and "lab.toml" in str(err.value), str(err.value)
    with pytest.raises(InputError, match="cannot read robot file"):
        robot_from_toml(tmp_path / "missing.toml")
