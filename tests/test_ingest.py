"""Ingest: head sources and frames, end-effector sources, arm choice, cleaning, bad input."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from entry import run, run_main
from test_logs_samples import CAM_FRAME, T_base_cam, endpoint_poses, make_recording, write_recording

from headadapt_cli.errors import InputError
from headadapt_cli.geometry import pose_inv, pose_mul
from headadapt_cli.ingest import demos_from_log, head_track_from_log, load_options
from headadapt_cli.logs.writer import open_writer
from headadapt_cli.model import read_demoset


@pytest.fixture(scope="module")
def rec():
    return make_recording(duration_s=2.0)


def _truth_at(rec, t_ns):
    from headadapt_cli.geometry import resample_poses

    base = rec.head_t_ns[0]
    return resample_poses((rec.head_t_ns - base) * 1e-9, rec.T_base_head, (t_ns - base) * 1e-9)


# --- head sources --------------------------------------------------------------------------------

def test_head_track_from_log_is_raw_with_nan_dropouts(tmp_path, rec):
    T_cam = rec.T_cam_head.copy()
    T_cam[5] = np.nan          # a NaN pose
    T_cam[9, 3:] = 0.0         # a zero quaternion
    T_cam[12, 3:] *= 2.0       # a non-unit quaternion: normalised
    bad = replace(rec, T_base_head=pose_mul(T_base_cam(), T_cam))
    path = write_recording(tmp_path / "h.bag", "ros1-bag", bad)
    track = head_track_from_log(path)
    assert track.t_s[0] == 0.0 and track.t_s[1] == pytest.approx(1 / 30)
    assert len(track.t_s) == len(rec.head_t_ns)
    assert np.isnan(track.T_base_head[[5, 9]]).all()
    assert track.counts["missing"] == 2 and track.counts["normalised"] == 1
    ok = np.isfinite(track.T_base_head).all(axis=1)
    np.testing.assert_allclose(track.T_base_head[ok], rec.T_base_head[ok], atol=1e-12)
    demos, report = demos_from_log(path, load_options())
    assert np.isfinite(demos[0].T_base_head).all()
    assert report.counts["head"]["missing"] == 2


def test_head_from_transform_stamped_and_from_tf_frame(tmp_path, rec):
    topic_log = write_recording(tmp_path / "ts.mcap", "mcap-ros2", rec, head_topic="/tracker",
                                head_type="geometry_msgs/msg/TransformStamped")
    track = head_track_from_log(topic_log)
    np.testing.assert_allclose(track.T_base_head, rec.T_base_head, atol=1e-12)
    tf_msgs = [(int(t), {"transforms": [{
        "header": {"stamp": int(t), "frame_id": CAM_FRAME}, "child_frame_id": "person_head",
        "transform": {"translation": dict(zip("xyz", T[:3])),
                      "rotation": dict(zip("xyzw", T[3:]))}}]})
        for t, T in zip(rec.head_t_ns, rec.T_cam_head)]
    tf_log = write_recording(tmp_path / "tf.bag", "ros1-bag", rec, head_topic=None,
                             extra=(("/tf", "tf2_msgs/msg/TFMessage", tf_msgs),))
    track = head_track_from_log(tf_log, head_source="tf", head_frame="person_head")
    np.testing.assert_allclose(track.T_base_head, rec.T_base_head, atol=1e-12)
    demos, report = demos_from_log(tf_log, load_options(head_frame="person_head"))
    assert report.head_source == "tf" and report.head_frames == ["person_head"]


def test_each_header_frame_is_honoured(tmp_path, rec, capsys):
    """Half the detections in the depth optical frame, 2.5 cm from the RGB one."""
    T_rgb_depth = np.array([0.025, 0, 0, 0, 0, 0, 1.0])
    msgs = []
    for i, (t, T) in enumerate(zip(rec.head_t_ns, rec.T_cam_head)):
        frame = CAM_FRAME
        if i % 2:
            frame, T = "camera_depth_optical_frame", pose_mul(pose_inv(T_rgb_depth), T)
        msgs.append((int(t), {"header": {"stamp": int(t), "frame_id": frame},
                              "pose": {"position": dict(zip("xyz", T[:3])),
                                       "orientation": dict(zip("xyzw", T[3:]))}}))
    static = [(int(rec.t_ns[0]), {"transforms": [{
        "header": {"stamp": int(rec.t_ns[0]), "frame_id": CAM_FRAME},
        "child_frame_id": "camera_depth_optical_frame",
        "transform": {"translation": {"x": 0.025}, "rotation": {"w": 1.0}}}]})]
    path = write_recording(tmp_path / "frames.bag", "ros1-bag", rec, head_topic=None, extra=(
        ("/head_pose", "geometry_msgs/msg/PoseStamped", msgs),
        ("/tf_static_depth", "tf2_msgs/msg/TFMessage", static)))
    # the second static topic is not /tf_static: without it the depth frame is unknown
    code, _, err = run(capsys, "ingest", path, "-o", tmp_path / "x.parquet")
    assert code == 1 and "'camera_depth_optical_frame' is not connected to 'base'" in err
    track = head_track_from_log(path, topics={"tf": "/tf_static_depth"})
    np.testing.assert_allclose(track.T_base_head, rec.T_base_head, atol=1e-12)


def test_extrinsics_file_gives_t_base_cam(tmp_path, rec, capsys):
    path = write_recording(tmp_path / "noext.bag", "ros1-bag", rec, tf_static=False)
    code, _, err = run(capsys, "ingest", path, "-o", tmp_path / "a.parquet")
    assert code == 1 and f"{path}: topic /head_pose: frame '{CAM_FRAME}'" in err
    T = T_base_cam()
    yaml_file = tmp_path / "cam.yaml"
    yaml_file.write_text(f"parent: base\nchild: {CAM_FRAME}\ntranslation: {T[:3].tolist()}\n"
                         f"rotation: {T[3:].tolist()}\n")
    json_file = tmp_path / "cam.json"
    json_file.write_text(json.dumps({"transforms": [{"matrix": _matrix(T).tolist()}]}))
    for f in (yaml_file, json_file):
        track = head_track_from_log(path, extrinsics=str(f))
        np.testing.assert_allclose(track.T_base_head, rec.T_base_head, atol=1e-9)


def _matrix(T):
    from headadapt_cli.geometry import pose_to_matrix

    return pose_to_matrix(T)


def test_depth_frames_without_a_head_are_refused(tmp_path, rec, capsys):
    depth = [(int(t), {"header": {"stamp": int(t), "frame_id": CAM_FRAME}, "height": 48,
                       "width": 64, "encoding": "32FC1", "step": 256,
                       "data": np.full(48 * 64, 2.5, np.float32).tobytes()})
             for t in rec.head_t_ns[:3]]
    path = write_recording(tmp_path / "d.bag", "ros1-bag", rec, head_topic=None,
                           extra=(("/camera/depth/image", "sensor_msgs/msg/Image", depth),))
    code, _, err = run(capsys, "ingest", path, "-o", tmp_path / "o.parquet",
                       "--head-source", "depth")
    assert code == 1 and "d.bag" in err and "Traceback" not in err, err
    assert not (tmp_path / "o.parquet").exists()


# --- end effector and arm ----------------------------------------------------------------------

def test_forward_kinematics_when_endpoint_state_is_absent(tmp_path, rec):
    path = write_recording(tmp_path / "fk.bag", "ros1-bag", rec, endpoint=False)
    demos, report = demos_from_log(path, load_options())
    assert report.ee_source == "forward kinematics" and report.ee_disagreement is None
    np.testing.assert_allclose(demos[0].T_base_ee, endpoint_poses(rec)["left"][::5], atol=1e-12)


def test_endpoint_and_kinematics_disagreement_is_reported(tmp_path, rec):
    path = write_recording(tmp_path / "ee.bag", "ros1-bag", rec)
    _, report = demos_from_log(path, load_options())
    assert report.ee_disagreement["max_m"] < 1e-12 and not report.warnings
    other = tmp_path / "other.urdf"  # a URDF whose left gripper tip is 2 cm further out
    from headadapt_cli.kinematics import default_urdf_path

    text = default_urdf_path().read_text()
    tip = '<joint name="left_endpoint" type="fixed">\n    <origin rpy="0 0 0" xyz="0 0 0.1327"/>'
    assert tip in text
    other.write_text(text.replace(tip, tip.replace("0.1327", "0.1527")))
    _, report = demos_from_log(path, load_options(urdf=str(other)))
    assert report.ee_disagreement["median_m"] == pytest.approx(0.02, abs=1e-9)
    assert report.ee_disagreement["max_rad"] < 1e-9
    assert any("disagree by 20.0 mm" in w for w in report.warnings)


def test_arm_auto_choice(tmp_path):
    right = make_recording(duration_s=2.0, moving="right")
    demos, report = demos_from_log(write_recording(tmp_path / "r.bag", "ros1-bag", right),
                                   load_options())
    assert demos[0].arm == "right" and report.arm_reason.startswith("moves most")
    both = replace(right, q_rad=np.column_stack([right.q_rad[:, 7:] * [1, 1, -1, 1, -1, 1, -1],
                                                 right.q_rad[:, 7:]]))
    _, report = demos_from_log(write_recording(tmp_path / "b.bag", "ros1-bag", both),
                               load_options())
    assert "closer to the head" in report.arm_reason
    ee = endpoint_poses(both)
    near = min(("left", "right"), key=lambda a: np.linalg.norm(
        ee[a][:, :3].mean(0) - both.T_base_head[:, :3].mean(0)))
    assert report.arm == near
    demos, report = demos_from_log(tmp_path / "b.bag", load_options(arm="left"))
    assert demos[0].arm == "left" and report.arm_reason == "given"


def test_arm_auto_choice_with_joints_of_one_arm_and_the_endpoint_of_the_other(tmp_path):
    """The left arm's joints only, the right arm's endpoint only: tool travel compares them
    (forward kinematics for the left); the right moves, is chosen, and lacks the joints a
    demonstration needs: one clean error, not a crash."""
    right = make_recording(duration_s=2.0, moving="right")
    ee = endpoint_poses(right)["right"]
    q = right.q_rad.copy()
    q[:, 7:] = np.nan
    endpoint = [(int(t), {"header": {"stamp": int(t), "frame_id": ""}, "pose": {
        "position": dict(zip("xyz", map(float, T[:3]))),
        "orientation": dict(zip("xyzw", map(float, T[3:])))}})
        for t, T in zip(right.t_ns, ee)]
    path = write_recording(tmp_path / "mixed.bag", "ros1-bag", replace(right, q_rad=q),
                           endpoint=False,
                           extra=(("/robot/limb/right/endpoint_state",
                                   "baxter_core_msgs/msg/EndpointState", endpoint),))
    with pytest.raises(InputError, match="no joint states of the right arm"):
        demos_from_log(path, load_options())


# --- time ------------------------------------------------------------------------------------

def test_disorder_duplicates_and_gaps_are_counted(tmp_path, rec):
    from test_logs_samples import _pose, _stamp

    path = tmp_path / "messy.bag"
    head = list(zip(rec.head_t_ns, rec.T_cam_head))
    head = head[:20] + head[35:]          # a 0.5 s dropout of the tracker
    order = list(range(len(head)))
    order[3], order[4] = order[4], order[3]  # two detections swapped
    clean_path = write_recording(tmp_path / "clean.bag", "ros1-bag", rec, head_topic=None)
    # log times keep arriving in order; the stamps of two detections are swapped
    msgs = [(int(head[j][0]) + 2_000_000, {"header": _stamp(head[i][0], CAM_FRAME),
                                           "pose": _pose(head[i][1])}) for j, i in enumerate(order)]
    msgs.insert(10, (msgs[9][0] + 1, msgs[9][1]))  # an exact duplicate
    write_recording(path, "ros1-bag", rec, head_topic=None,
                    extra=(("/head_pose", "geometry_msgs/msg/PoseStamped", msgs),))
    demos, report = demos_from_log(path, load_options(max_gap_s=0.3))
    c = report.counts["/head_pose"]
    assert c["messages"] == len(head) + 1
    assert c["out_of_order"] == 1 and c["duplicates"] == 1 and c["same_stamp"] == 0
    (gap,) = [g for g in report.gaps if g["stream"] == "/head_pose"]
    assert gap["length_s"] == pytest.approx(16 / 30, abs=1e-6)
    assert gap["start_s"] == pytest.approx(19 / 30, abs=1e-6)
    assert any("inside detection gaps" in w for w in report.warnings)
    assert np.isfinite(demos[0].T_base_head).all()
    assert clean_path.exists()


def test_log_clock(tmp_path, rec):
    path = write_recording(tmp_path / "clock.bag", "ros1-bag", rec)
    header, _ = demos_from_log(path, load_options())
    log, _ = demos_from_log(path, load_options(clock="log"))
    # log times trail the stamps by 2 ms for every stream: the same demonstration
    np.testing.assert_allclose(log[0].q_rad, header[0].q_rad, atol=1e-12)


# --- bad input ---------------------------------------------------------------------------------

def _bad_logs(tmp_path, rec):
    (tmp_path / "notabag").mkdir()
    (tmp_path / "zero.bag").write_bytes(b"")
    empty = tmp_path / "empty.mcap"
    with open_writer(empty, "mcap-ros2") as w:
        w.add_topic("/robot/joint_states", "sensor_msgs/msg/JointState")
    late = replace(rec, head_t_ns=rec.head_t_ns + 5 * 10**9)
    return {
        "zero": (tmp_path / "zero.bag", 1, "empty file (0 bytes)"),
        "missing": (tmp_path / "nothere.bag", 1, "no such file or directory"),
        "dir": (tmp_path / "notabag", 1, "directory is not a rosbag2 recording"),
        "empty": (empty, 1, "log has no messages"),
        "no_head": (write_recording(tmp_path / "nohead.bag", "ros1-bag", rec, head_topic=None),
                    1, "no head pose: no PoseStamped/TransformStamped topic (topics found: "
                       "/robot/end_effector/left_gripper/state"),
        "no_joints": (_without_joints(tmp_path, rec), 1,
                      "no joint state topic (type sensor_msgs/msg/JointState); topics found: "),
        "nan_head": (write_recording(tmp_path / "nan.bag", "ros1-bag",
                                     replace(rec, T_base_head=rec.T_base_head * np.nan)),
                     1, "topic /head_pose: no valid head pose (61 samples, all NaN"),
        "no_overlap": (write_recording(tmp_path / "late.bag", "ros1-bag", late), 1,
                       "topic /head_pose: t=5.000 s: head (/head_pose) spans 5.000-7.000 s and "
                       "arm (/robot/limb/left/endpoint_state) 0.000-2.000 s: they do not "
                       "overlap"),
    }


def _without_joints(tmp_path, rec):
    path = tmp_path / "nojoints.mcap"
    with open_writer(path, "mcap-ros1") as w:
        w.add_topic("/head_pose", "geometry_msgs/msg/PoseStamped")
        w.write("/head_pose", 1, {"header": {"stamp": 1, "frame_id": "base"},
                                  "pose": {"orientation": {"w": 1.0}}})
    return path


@pytest.mark.parametrize("case", ["zero", "missing", "dir", "empty", "no_head", "no_joints",
                                  "nan_head", "no_overlap"])
def test_bad_input_is_one_line_exit_1_and_nothing_written(tmp_path, rec, case, capsys):
    path, code_expected, message = _bad_logs(tmp_path, rec)[case]
    out = tmp_path / "out.parquet"
    good = write_recording(tmp_path / "good.bag", "ros1-bag", rec)
    code, stdout, err = run(capsys, "ingest", good, path, "-o", out)
    assert code == code_expected
    assert err.count("\n") == 1 and err.startswith(f"headadapt: error: {path}")
    assert message in err, err
    assert not out.exists() and list(tmp_path.glob("*.tmp-part")) == []
    if case == "no_joints":
        assert "choose one with --joints-topic" in err and "/head_pose (geometry_msgs" in err


def test_json_summary(tmp_path, rec, capsys):
    path = write_recording(tmp_path / "bottle_7.bag", "ros1-bag", rec)
    out = tmp_path / "demos.parquet"
    code, stdout, _ = run(capsys, "ingest", path, "-o", out, "--json", "--rate", "10",
                          "--task", "water")
    assert code == 0
    summary = json.loads(stdout)
    assert summary["counts"] == {"logs": 1, "demos": 1, "samples": 21}
    (d,) = summary["demos"]
    assert d["name"] == "bottle_7" and d["task"] == "water" and d["arm"] == "left"
    assert d["duration_s"] == pytest.approx(2.0)
    assert summary["logs"][0]["head_topic"] == "/head_pose"
    (demo,) = read_demoset(out)
    assert demo.t_s[1] == pytest.approx(0.1)
    code, _, err = run(capsys, "ingest", path, "-o", out)
    assert code == 2 and "output exists (use --force to replace it)" in err
    assert run(capsys, "ingest", path, "-o", out, "--force")[0] == 0
    code, _, err = run(capsys, "ingest", path, "-o", out, "--force", "--head-source", "tf")
    assert code == 2 and "--head-source tf needs --head-frame FRAME" in err


def test_unusable_topics_beside_the_used_ones_are_warnings(tmp_path, rec):
    """An unknown type, rgb8 colour and 32FC1 depth beside the streams ingest needs."""
    t = int(rec.head_t_ns[0])
    image = {"header": {"stamp": t, "frame_id": CAM_FRAME}, "height": 2, "width": 2,
             "is_bigendian": 0}
    path = write_recording(tmp_path / "extra.bag", "ros1-bag", rec, extra=(
        ("/camera/rgb/image_color", "sensor_msgs/msg/Image",
         [(t, {**image, "encoding": "rgb8", "step": 6, "data": bytes(12)})]),
        ("/camera/depth/image", "sensor_msgs/msg/Image",
         [(t, {**image, "encoding": "32FC1", "step": 8, "data": bytes(16)})])))
    plain, _ = demos_from_log(write_recording(tmp_path / "plain.bag", "ros1-bag", rec),
                              load_options())
    from rosbags.rosbag1 import Writer

    with Writer(tmp_path / "unknown.bag") as w:  # a connection whose type nobody defines
        conn = w.add_connection("/lab/custom", "lab_msgs/msg/Custom", msgdef="",
                                md5sum="0123456789abcdef0123456789abcdef")
        w.write(conn, t, b"\x01\x02")
    merged = _merge_bags(tmp_path, path, tmp_path / "unknown.bag")
    demos, report = demos_from_log(merged, load_options())
    assert any(w.startswith("/lab/custom: 1 message(s) of lab_msgs/msg/Custom not read")
               for w in report.warnings)
    np.testing.assert_array_equal(demos[0].T_base_head, plain[0].T_base_head)
    np.testing.assert_array_equal(demos[0].q_rad, plain[0].q_rad)


def _merge_bags(tmp_path, *paths):
    """One bag holding every connection and message of ``paths`` (raw bytes)."""
    from rosbags.rosbag1 import Reader, Writer

    out = tmp_path / "merged" / "book_01.bag"
    out.parent.mkdir()
    with Writer(out) as w:
        for p in paths:
            with Reader(p) as r:
                conns = {c.id: w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data,
                                                md5sum=c.digest) for c in r.connections}
                for c, t, data in r.messages():
                    w.write(conns[c.id], t, data)
    return out


# --- what ingest decided, on -v ------------------------------------------------------------------

def test_verbose_logs_the_decisions_on_stderr_and_quiet_hides_them(tmp_path, rec):
    from test_logs_samples import _pose, _stamp

    from headadapt_cli.headtrack import write_head_track

    head = list(zip(rec.head_t_ns, rec.T_cam_head))
    head = head[:20] + head[35:]          # a 0.5 s dropout of the tracker
    msgs = [(int(t) + 2_000_000, {"header": _stamp(t, CAM_FRAME), "pose": _pose(T)})
            for t, T in head]
    path = write_recording(tmp_path / "gappy.bag", "ros1-bag", rec, head_topic=None,
                           extra=(("/head_pose", "geometry_msgs/msg/PoseStamped", msgs),))
    out = tmp_path / "v.parquet"
    verbose = run_main("-v", "ingest", path, "-o", out, "--max-gap", "0.3", "--head-topic",
                         "/head_pose")
    assert verbose.returncode == 0, verbose.stderr
    err = verbose.stderr
    assert f"INFO: {path}: joints topic /robot/joint_states (default)" in err
    assert f"INFO: {path}: head topic /head_pose (option)" in err
    assert f"INFO: {path}: head source topic (a head pose topic) from /head_pose" in err
    assert f"INFO: {path}: left arm (moves most (" in err
    assert f"INFO: {path}: end-effector poses from /robot/limb/left/endpoint_state" in err
    assert f"INFO: {path}: gap of 0.533 s in /head_pose at 0.633 s" in err
    assert f"INFO: wrote {out}: 1 demonstration(s) from 1 log(s)" in err
    for flags in ((), ("-q",), ("-v", "-q")):
        plain = run_main(*flags, "ingest", path, "-o", out, "--force", "--max-gap", "0.3",
                           "--head-topic", "/head_pose")
        assert plain.returncode == 0, plain.stderr
        assert "INFO" not in plain.stderr and "arm (moves most" not in plain.stderr
        assert plain.stdout == verbose.stdout    # what was made, on stdout, either way
    # a --head-track: its alignment to the log's clock
    track_csv = tmp_path / "head.csv"
    write_head_track(track_csv, head_track_from_log(path))
    aligned = run_main("-v", "ingest", path, "--head-track", track_csv, "-o",
                         tmp_path / "t.parquet")
    assert aligned.returncode == 0, aligned.stderr
    assert (f"INFO: {path}: head track {track_csv} shifted by +0.000 s (--align clock, "
            "--head-time-offset 0 s); overlap 1700000000.000-1700000002.000 s") in aligned.stderr
    assert "head source" not in aligned.stderr   # the log's own head is not read
