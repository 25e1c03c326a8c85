"""adapt keeps the head track's clock: the outputs are stamped in it, the truth must share it,
and trajectory.mcap carries the grippers as Baxter publishes them."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from entry import run_main
from scenario import moving_head_track, write_demo_index

from headadapt_cli.headtrack import clean_head_track, read_head_track, write_head_track
from headadapt_cli.kinematics import ArmKinematics

EPOCH_NS = 1_700_000_000_123_456_789


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("clock")
    write_demo_index(d, ArmKinematics("left"))
    t, T = moving_head_track(duration_s=8.0)
    write_head_track(d / "relative.csv", clean_head_track(t, T, "relative"))
    write_head_track(d / "epoch.csv", clean_head_track(EPOCH_NS * 1e-9 + t, T, "epoch"))
    return d


def test_head_track_file_keeps_its_times(files):
    back = read_head_track(files / "epoch.csv")
    assert abs(back.t_origin_ns - EPOCH_NS) < 1_000          # nanoseconds written in full
    assert back.t_s[0] == 0.0 and read_head_track(files / "relative.csv").t_origin_ns == 0


def _mcap(path):
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for conn, t_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t_ns, reader.deserialize(raw, conn.msgtype)))
    return out


@pytest.mark.parametrize("track, origin_ns", [("relative.csv", 0), ("epoch.csv", EPOCH_NS)])
def test_outputs_are_stamped_in_the_head_tracks_clock(files, track, origin_ns):
    out = files / f"run_{track}"
    r = run_main("adapt", files / "demos.index", files / track, "-o", out, "--no-plots")
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["clock"]["stamps"] == "head track"
    assert abs(summary["clock"]["head_track_origin_ns"] - origin_ns) < 1_000
    joints = pd.read_csv(out / "joints.csv")
    assert joints["time"].iloc[0] == 0.0                    # the SDK file plays from 0 s
    msgs = _mcap(out / "trajectory.mcap")
    t0 = summary["clock"]["head_track_origin_ns"]
    stamps = np.array([t for t, _ in msgs["/robot/joint_states"]])
    np.testing.assert_allclose((stamps - t0) * 1e-9, joints["time"], atol=1e-6)
    (t_traj, traj), = msgs["/headadapt/joint_trajectory"]
    assert t_traj == t0 and traj.header.stamp.sec == t0 // 10**9
    # the grippers, as Baxter publishes them, equal joints.csv
    for side in ("left", "right"):
        states = msgs[f"/robot/end_effector/{side}_gripper/state"]
        assert [t for t, _ in states] == stamps.tolist()
        np.testing.assert_allclose([m.position for _, m in states], joints[f"{side}_gripper"],
                                   atol=1e-4)
    assert len(msgs["/robot/joint_states"][0][1].name) == 14


def test_truth_in_another_clock_is_an_error_naming_both(files):
    out = files / "truth_run"
    r = run_main("adapt", files / "demos.index", files / "relative.csv", "-o", out,
                "--truth", files / "epoch.csv", "--no-plots")
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    for part in ("relative.csv", "epoch.csv", "0.000–", "1700000000.123–", "do not overlap",
                 "--truth-time-offset", "--align start"):
        assert part in r.stderr, part
    assert not out.exists()
    r = run_main("adapt", files / "demos.index", files / "relative.csv", "-o", out,
                "--truth", files / "epoch.csv", "--align", "start", "--no-plots")
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    a = summary["clock"]["truth_alignment"]
    assert a["mode"] == "start" and abs(a["shift_ns"] + EPOCH_NS) < 1_000
    # the truth is the track itself: the task figures against it equal those of the same
    # track given in its own clock, and differ from a truth two seconds off (the run above is
    # the shifted one: its task is the demonstrations', book)
    assert summary["settings"]["task"] == "book"
    runs = {"shifted": summary["task_metrics"]}
    for name, truth, extra in (("same", "relative.csv", ()),
                               ("late", "relative.csv", ("--truth-time-offset", "2"))):
        d = files / f"book_{name}"
        r = run_main("adapt", files / "demos.index", files / "relative.csv", "-o", d, "--task",
                    "book", "--truth", files / truth, *extra, "--no-plots")
        assert r.returncode == 0, r.stderr
        runs[name] = json.loads((d / "summary.json").read_text())["task_metrics"]
    assert runs["same"]["head"] == "truth"
    key = next(k for k, v in runs["same"].items() if isinstance(v, dict) and "max" in v)
    for stat in ("mean", "max", "min"):                       # figures rounded to 4 digits
        assert runs["shifted"][key][stat] == pytest.approx(runs["same"][key][stat], abs=2e-4)
    assert runs["late"][key]["mean"] != runs["same"][key]["mean"]


def test_summary_reads_back_as_one_typed_value(files):
    """summary.json <-> RunSummary: the same object back, typed sections, a /1 file of an older
    headadapt (no clock) read with defaults, another schema refused naming the file."""
    from headadapt_cli.errors import SchemaError
    from headadapt_cli.summary import RunSummary
    from headadapt_cli.tasks import TaskParams

    out = files / "typed"
    r = run_main("adapt", files / "demos.index", files / "epoch.csv", "-o", out, "--task", "book")
    assert r.returncode == 0, r.stderr
    raw = json.loads((out / "summary.json").read_text())
    s = RunSummary.from_json(raw, out / "summary.json")
    assert json.loads(json.dumps(s.to_json())) == raw
    assert s.task == "book" and isinstance(s.params, TaskParams) and s.params.name == "book"
    assert s.settings.alpha == pytest.approx(0.2) and s.inputs.head_track.endswith("epoch.csv")
    assert abs(s.clock.head_track_origin_ns - EPOCH_NS) < 1_000 and s.plots
    old = {k: v for k, v in raw.items() if k != "clock"}
    assert RunSummary.from_json(old).clock.head_track_origin_ns == 0
    with pytest.raises(SchemaError, match="x.json: summary schema is 'other/9'"):
        RunSummary.from_json({**raw, "schema": "other/9"}, "x.json")
    with pytest.raises(SchemaError, match="settings out of range"):
        RunSummary.from_json({**raw, "settings": {**raw["settings"], "alpha": 7}}, "x.json")
