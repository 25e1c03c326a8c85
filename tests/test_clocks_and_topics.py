"""Real logs of other stacks: clocks used as given, head options reaching a head-track log,
errors naming the file, ROS 1 ``tf/tfMessage``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from entry import run
from test_logs_samples import (
    make_recording,
    write_csv_and_track,
    write_recording,
    write_track_csv,
)

from headadapt_cli.logs.baxter_csv import write_joint_csv
from headadapt_cli.logs.writer import open_writer
from headadapt_cli.model import read_demoset

EPOCH_S = 1_700_000_000.0


def _joint_csv(path, t_s, rec):
    n = len(t_s)
    write_joint_csv(path, t_s, rec.q_rad[:n], np.full((n, 2), 100.0))
    return path


def _step_track(path, t_s, step_at_s, x0=0.7, step_m=0.1):
    rows = np.zeros((len(t_s), 8))
    rows[:, 0] = t_s
    rows[:, 1:4] = (x0, 0.0, 0.3)
    rows[t_s >= step_at_s, 1] += step_m
    rows[:, 7] = 1.0
    np.savetxt(path, rows, delimiter=",", header="time,x,y,z,qx,qy,qz,qw", comments="",
               fmt="%.17g")
    return path


def test_joint_csv_and_head_track_keep_their_times(tmp_path, capsys):
    """The issue's case: joints from 0.48 s, the head from 2.0 s stepping 10 cm at 5.0 s."""
    rec = make_recording(duration_s=12.0)
    t_csv = 0.48 + (rec.t_ns - rec.t_ns[0]) * 1e-9
    csv = _joint_csv(tmp_path / "book_01.csv", t_csv, rec)
    track = _step_track(tmp_path / "head.csv", np.arange(2.0, 12.0, 1 / 30), 5.0)
    out = tmp_path / "d.parquet"
    code, stdout, err = run(capsys, "ingest", csv, "--head-track", track, "--alpha", "1",
                            "-o", out)
    assert code == 0, err
    assert "as recorded" in stdout and "overlap 2.000–11.967 s" in stdout, stdout
    (demo,) = read_demoset(out)
    # the demonstration starts where both were recorded (2.0 s of the shared clock)
    step = int(np.flatnonzero(demo.T_base_head[:, 0] > 0.75)[0])
    assert demo.t_s[step] == pytest.approx(3.0, abs=0.051)
    # ... and the joints at the step are those the CSV recorded at 5.0 s, not at 3.03 s
    q_at_5 = np.array([np.interp(5.0, t_csv, rec.q_rad[:, k]) for k in range(14)])
    np.testing.assert_allclose(demo.q_rad[step], q_at_5, atol=0.02)
    settings = json.loads(__import__("pyarrow.parquet", fromlist=["x"]).read_schema(out)
                          .metadata[b"headadapt.settings"])
    (alignment,) = settings["head_alignment"]
    assert alignment["mode"] == "clock" and alignment["shift_s"] == 0.0
    assert alignment["overlap_s"][0] == pytest.approx(2.0)


def test_clocks_that_do_not_overlap_are_an_error_naming_both(tmp_path, capsys):
    rec = make_recording(duration_s=6.0)
    t_csv = (rec.t_ns - rec.t_ns[0]) * 1e-9
    csv = _joint_csv(tmp_path / "book_01.csv", t_csv, rec)
    track = _step_track(tmp_path / "epoch_head.csv", EPOCH_S + np.arange(0.0, 6.0, 1 / 30), 3.0)
    out = tmp_path / "d.parquet"
    code, _, err = run(capsys, "ingest", csv, "--head-track", track, "-o", out)
    assert code == 1 and len(err.strip().splitlines()) == 1
    for part in (str(csv), str(track), "0.000–6.000 s", "1700000000.000–1700000005.",
                 "do not overlap", "--head-time-offset", "--align start"):
        assert part in err, part
    assert not out.exists()
    # stating the offset, or lining up the starts on purpose, is accepted and said
    code, stdout, err = run(capsys, "ingest", csv, "--head-track", track, "-o", out,
                            "--align", "start")
    assert code == 0, err
    assert "shifted by -1700000000.000 s (start)" in stdout
    code, stdout, err = run(capsys, "ingest", csv, "--head-track", track, "-o",
                            tmp_path / "e.parquet", "--head-time-offset", f"{-EPOCH_S}")
    assert code == 0, err
    (a,), (b,) = read_demoset(out), read_demoset(tmp_path / "e.parquet")
    np.testing.assert_allclose(a.T_base_head, b.T_base_head, atol=1e-9)
    code, _, err = run(capsys, "ingest", csv, "--head-track", track, "-o",
                       tmp_path / "f.parquet", "--head-time-offset", "nan")
    assert code == 2 and "--head-time-offset" in err


def test_head_track_in_the_logs_clock(tmp_path, capsys):
    """A head-track CSV written in the joint CSV's clock gives the log's own head."""
    rec = make_recording(duration_s=3.0)
    csv, track = write_csv_and_track(tmp_path, rec)
    bag = write_recording(tmp_path / "ref" / "book_01.bag", "ros1-bag", rec)
    assert run(capsys, "ingest", csv, "--head-track", track, "-o", tmp_path / "a.parquet")[0] == 0
    assert run(capsys, "ingest", bag, "-o", tmp_path / "b.parquet")[0] == 0
    (a,), (b,) = read_demoset(tmp_path / "a.parquet"), read_demoset(tmp_path / "b.parquet")
    np.testing.assert_allclose(a.T_base_head, b.T_base_head, atol=1e-6)


def _two_pose_topics(path, rec, shift_m=0.05):
    """A head-track log with two PoseStamped topics in ``base``: truth and a shifted tracker."""
    with open_writer(path, "ros1-bag") as w:
        for topic in ("/groundtruth", "/vision/pose"):
            w.add_topic(topic, "geometry_msgs/msg/PoseStamped")
        for t, T in zip(rec.head_t_ns, rec.T_base_head):
            for topic, dx in (("/groundtruth", 0.0), ("/vision/pose", shift_m)):
                w.write(topic, int(t), {"header": {"stamp": int(t), "frame_id": "base"},
                                        "pose": {"position": {"x": T[0] + dx, "y": T[1],
                                                              "z": T[2]},
                                                 "orientation": dict(zip("xyzw", T[3:]))}})
    return path


@pytest.mark.parametrize("how", ["--head-topic", "--topic", "--config"])
def test_head_options_reach_a_head_track_log(tmp_path, capsys, how):
    rec = make_recording(duration_s=3.0)
    csv, _ = write_csv_and_track(tmp_path, rec)
    head_log = _two_pose_topics(tmp_path / "heads.bag", rec)
    base = ["ingest", csv, "--head-track", head_log, "--align", "start", "--alpha", "1"]
    code, _, err = run(capsys, *base, "-o", tmp_path / "x.parquet")
    assert code == 1 and str(head_log) in err and "choose one with --head-topic" in err
    config = tmp_path / "c.toml"
    config.write_text('[topics]\nhead = "/groundtruth"\n')
    choose = {"--head-topic": ["--head-topic", "/groundtruth"],
              "--topic": ["--topic", "head=/groundtruth"],
              "--config": ["--config", config]}[how]
    out = tmp_path / "d.parquet"
    code, _, err = run(capsys, *base, *choose, "-o", out)
    assert code == 0, err
    (demo,) = read_demoset(out)
    t = rec.head_t_ns - rec.head_t_ns[0]
    x_truth = np.interp(demo.t_s * 1e9, t, rec.T_base_head[:, 0])
    np.testing.assert_allclose(demo.T_base_head[5:, 0], x_truth[5:], atol=2e-3)


def test_joint_messages_that_do_not_decode_are_named(tmp_path, capsys):
    rec = make_recording(duration_s=2.0)
    bag = tmp_path / "broken.bag"
    with open_writer(bag, "ros1-bag") as w:
        w.add_topic("/robot/joint_states", "sensor_msgs/msg/JointState")
        w.write("/robot/joint_states", int(rec.t_ns[0]), b"\x01\x02\x03")
    track = write_track_csv(tmp_path / "head.csv", rec)
    for extra in ((), ("--salvage",)):
        code, _, err = run(capsys, "ingest", bag, "--head-track", track, *extra,
                           "-o", tmp_path / "d.parquet")
        assert code == 1 and len(err.strip().splitlines()) == 1, err
        assert str(bag) in err and "/robot/joint_states: 1 message(s) did not decode" in err


def test_a_head_topic_of_the_wrong_type_is_bad_input(tmp_path, capsys):
    rec = make_recording(duration_s=2.0)
    odom = [(int(t), {"header": {"stamp": int(t), "frame_id": "odom"},
                      "child_frame_id": "base_link", "pose": {"pose": {
                          "position": {"x": 0.0, "y": 0.0, "z": 0.0},
                          "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}})
            for t in rec.head_t_ns[:10]]
    log = write_recording(tmp_path / "nav2.mcap", "mcap-ros2", rec,
                          extra=(("/odom", "nav_msgs/msg/Odometry", odom),))
    code, _, err = run(capsys, "ingest", log, "--head-topic", "/odom", "-o", tmp_path / "d.pq")
    assert code == 1 and len(err.strip().splitlines()) == 1
    for part in (str(log), "/odom", "nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped"):
        assert part in err, part
    code, _, err = run(capsys, "ingest", log, "--head-topic", "/nope", "-o", tmp_path / "d.pq")
    assert code == 1 and str(log) in err and "no such topic" in err


def test_ros1_tf_tfmessage_is_the_tf_role(tmp_path, capsys):
    rec = make_recording(duration_s=2.0)
    new = write_recording(tmp_path / "new" / "book_01.bag", "ros1-bag", rec)
    old = write_recording(tmp_path / "old" / "book_01.bag", "ros1-bag", rec,
                          tf_type="tf/msg/tfMessage")
    code, out, err = run(capsys, "inspect", old, "--json")
    assert code == 0, err
    info = json.loads(out)
    info = info[0] if isinstance(info, list) else info
    assert "/tf_static" in json.dumps(info["roles"] if "roles" in info else info)
    for path, name in ((new, "new"), (old, "old")):
        assert run(capsys, "ingest", path, "-o", tmp_path / f"{name}.parquet")[0] == 0
    (a,), (b,) = (read_demoset(tmp_path / f"{n}.parquet") for n in ("new", "old"))
    np.testing.assert_allclose(a.T_base_head, b.T_base_head, atol=1e-12)
