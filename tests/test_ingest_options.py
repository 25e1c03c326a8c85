"""Ingest options: --split, --jobs, --config, head tracks, progress."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from entry import run
from test_logs_samples import make_recording, write_csv_and_track, write_recording, write_track_csv

from headadapt_cli.cli import group
from headadapt_cli.errors import UsageError
from headadapt_cli.ingest import demos_from_log, load_options
from headadapt_cli.model import read_demoset


@pytest.fixture(scope="module")
def two_grasps(tmp_path_factory):
    rec = make_recording(duration_s=6.0, grasps=((0.8, 2.0), (3.5, 5.0)))
    return write_recording(tmp_path_factory.mktemp("split") / "bottle_01.bag", "ros1-bag", rec)


def test_split_by_gripper(two_grasps):
    demos, report = demos_from_log(two_grasps, load_options(split="gripper", split_pad_s=0.5))
    assert [d.name for d in demos] == ["bottle_01_01", "bottle_01_02"]
    # closed (below 35 % of the range) from 0.9/3.6 s until open (above 65 %) at 2.1/5.1 s
    assert demos[0].duration_s == pytest.approx(2.2, abs=0.051)
    assert demos[1].duration_s == pytest.approx(2.5, abs=0.051)
    for d in demos:
        assert d.t_s[0] == 0.0 and d.gripper_pct[len(d.t_s) // 2, 0] < 15.0
        assert d.gripper_pct[0, 0] == pytest.approx(100.0)
    assert report.demos == ["bottle_01_01", "bottle_01_02"]


def test_split_by_time_ranges(two_grasps):
    demos, report = demos_from_log(two_grasps, load_options(split="0:2, 2.5:,9:10"))
    assert [len(d.t_s) for d in demos] == [41, 71]
    assert any("9:10: no sample" in w for w in report.warnings)
    demos, report = demos_from_log(two_grasps, load_options(split="0:0.5,1:3",
                                                            min_duration_s=1.0))
    assert len(demos) == 1 and any("dropped" in w for w in report.warnings)
    with pytest.raises(Exception, match="no demonstration left"):
        demos_from_log(two_grasps, load_options(split="0:0.5"))
    with pytest.raises(UsageError, match="expected 'gripper' or ranges"):
        load_options(split="grasp")


def test_jobs_give_the_same_set(tmp_path, two_grasps, capsys):
    logs = [write_recording(tmp_path / f"book_{i}.mcap", "mcap-ros2",
                            make_recording(duration_s=2.0 + 0.5 * i)) for i in range(3)]
    logs.append(two_grasps)
    one, many = tmp_path / "one.parquet", tmp_path / "many.parquet"
    assert run(capsys, "ingest", *logs, "-o", one)[0] == 0
    assert run(capsys, "ingest", *logs, "-o", many, "--jobs", "3", "--json")[0] == 0
    a, b = read_demoset(one), read_demoset(many)
    assert [d.name for d in a] == [d.name for d in b] == ["book_0", "book_1", "book_2",
                                                          "bottle_01"]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.T_base_head, y.T_base_head)
        np.testing.assert_array_equal(x.q_rad, y.q_rad)


def test_config_file_and_overrides(tmp_path, capsys):
    rec = make_recording(duration_s=2.0)
    path = write_recording(tmp_path / "demo.bag", "ros1-bag", rec, head_topic="/tracker/head")
    # a second pose topic makes the head ambiguous: the config names it
    write_recording(tmp_path / "two.bag", "ros1-bag", rec, head_topic="/tracker/head",
                    extra=(("/tracker/face", "geometry_msgs/msg/PoseStamped",
                            [(int(rec.head_t_ns[0]), {"header": {"stamp": 1}})]),))
    code, _, err = run(capsys, "ingest", tmp_path / "two.bag", "-o", tmp_path / "x.parquet")
    assert code == 1 and "several pose topics (/tracker/face, /tracker/head)" in err
    config = tmp_path / "ingest.toml"
    config.write_text('[ingest]\nrate_hz = 10.0\ntask = "video"\narm = "left"\n\n'
                      '[topics]\nhead = "/tracker/head"\n')
    out = tmp_path / "c.parquet"
    code, stdout, _ = run(capsys, "ingest", tmp_path / "two.bag", path, "-o", out,
                          "--config", config, "--rate", "5", "--json")
    assert code == 0
    summary = json.loads(stdout)
    assert [d["task"] for d in summary["demos"]] == ["video", "video"]
    assert [d["samples"] for d in summary["demos"]] == [11, 11]  # --rate 5 wins over 10
    config.write_text('[ingest]\nrate = 10\n')
    code, _, err = run(capsys, "ingest", path, "-o", tmp_path / "d.parquet", "--config", config)
    assert code == 2 and "unknown ingest setting(s) rate" in err
    config.write_text('[topic]\nhead = "/x"\n')
    code, _, err = run(capsys, "ingest", path, "-o", tmp_path / "d.parquet", "--config", config)
    assert code == 2 and "unknown config table(s) topic" in err
    code, _, err = run(capsys, "ingest", path, "-o", tmp_path / "d.parquet", "--topic",
                       "elbow=/x")
    assert code == 2 and "unknown topic role(s) elbow" in err


def test_head_track_pairing(tmp_path, capsys):
    rec = make_recording(duration_s=2.0)
    csv_path, track = write_csv_and_track(tmp_path, rec)
    code, _, err = run(capsys, "ingest", csv_path, "-o", tmp_path / "a.parquet")
    assert code == 2 and "a Baxter joint CSV has no head pose: give --head-track FILE" in err
    code, _, err = run(capsys, "ingest", csv_path, csv_path, "--head-track", track, "-o",
                       tmp_path / "a.parquet")
    assert code == 2 and "1 --head-track file(s) for 2 log(s)" in err
    bag = write_recording(tmp_path / "book_01.bag", "ros1-bag", rec, head_topic=None)
    out = tmp_path / "b.parquet"
    in_log_clock = write_track_csv(tmp_path / "epoch_head.csv", rec)
    assert run(capsys, "ingest", bag, "--head-track", in_log_clock, "-o", out)[0] == 0
    ref = tmp_path / "ref.parquet"
    assert run(capsys, "ingest", write_recording(tmp_path / "r" / "book_01.bag", "ros1-bag",
                                                 rec), "-o", ref)[0] == 0
    (a,), (b,) = read_demoset(out), read_demoset(ref)
    # epoch seconds in a CSV resolve 0.24 µs: the same head within a micrometre
    np.testing.assert_allclose(a.T_base_head, b.T_base_head, atol=1e-6)


def test_no_progress_bar_when_piped(tmp_path):
    rec = make_recording(duration_s=1.5)
    path = write_recording(tmp_path / "p.bag", "ros1-bag", rec)
    result = CliRunner().invoke(group, ["ingest", str(path), "-o", str(tmp_path / "p.parquet")])
    assert result.exit_code == 0
    assert "ingest  [" not in result.output and "wrote" in result.output
