"""The same demonstration written into every container gives the same demonstration set."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from test_logs_samples import (
    CONTAINERS,
    endpoint_poses,
    log_path,
    make_recording,
    with_layout,
    write_csv_and_track,
    write_recording,
)

from headadapt_cli.cli import group
from headadapt_cli.geometry import ema_filter, pose_distance
from headadapt_cli.model import read_demoset


@pytest.fixture(scope="module")
def rec():
    return make_recording(duration_s=3.0)


def _ingest(path, out, *extra):
    result = CliRunner().invoke(group, ["ingest", str(path), "-o", str(out), *extra])
    assert result.exit_code == 0, result.output
    (demo,) = read_demoset(out)
    return demo


def _assert_same(a, b, tol=1e-9):
    assert (a.name, a.task, a.arm) == (b.name, b.task, b.arm)
    np.testing.assert_allclose(a.t_s, b.t_s, atol=tol)
    for field in ("T_base_head", "T_base_ee", "q_rad", "gripper_pct"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), atol=tol,
                                   err_msg=field)


def test_every_container_and_the_csv_give_the_same_demonstration(tmp_path, rec):
    demos = {}
    for container in CONTAINERS:
        (tmp_path / container).mkdir()
        path = write_recording(log_path(tmp_path / container, container), container, rec)
        demos[container] = _ingest(path, tmp_path / f"{container}.parquet")
    csv_path, track = write_csv_and_track(tmp_path, rec)
    demos["csv"] = _ingest(csv_path, tmp_path / "csv.parquet", "--head-track", str(track))
    ref = demos["ros1-bag"]
    assert ref.name == "book_01" and ref.task == "book" and ref.arm == "left"
    assert len(ref.t_s) == 61 and ref.t_s[1] == pytest.approx(0.05)
    for kind, demo in demos.items():
        _assert_same(demo, ref, tol=1e-6 if kind == "csv" else 1e-12)


def test_demonstration_matches_the_recording(tmp_path, rec):
    demo = _ingest(write_recording(tmp_path / "book_01.bag", "ros1-bag", rec),
                   tmp_path / "d.parquet")
    every5 = slice(0, None, 5)  # the 20 Hz clock falls on every fifth 100 Hz sample
    np.testing.assert_allclose(demo.q_rad, rec.q_rad[every5], atol=1e-12)
    np.testing.assert_allclose(demo.T_base_ee, endpoint_poses(rec)["left"][every5], atol=1e-12)
    np.testing.assert_allclose(demo.gripper_pct, rec.gripper_pct, atol=1e-9)
    # the head is the EMA of the true head resampled on the clock (head at 30 Hz)
    t = demo.t_s
    from headadapt_cli.geometry import resample_poses

    truth = resample_poses((rec.head_t_ns - rec.head_t_ns[0]) * 1e-9, rec.T_base_head, t)
    np.testing.assert_allclose(demo.T_base_head, ema_filter(t, truth, 0.2, 0.5), atol=1e-9)
    dp, dr = pose_distance(demo.T_base_head, truth)
    assert 0 < dp.max() < 0.05 and 0 < dr.max() < 0.2  # filtered (lags ~0.2 s), but following


@pytest.mark.parametrize("layout", ["real", "sim"])
def test_joint_layouts_read_by_name(tmp_path, rec, layout):
    r = with_layout(rec, layout)
    path = write_recording(tmp_path / "book_01.mcap", "mcap-ros1", r)
    result = CliRunner().invoke(group, ["ingest", str(path), "-o", str(tmp_path / "o.parquet"),
                                        "--json"])
    assert result.exit_code == 0, result.output
    import json

    summary = json.loads(result.output)
    layouts = summary["logs"][0]["counts"]["joint_layouts"]
    assert layouts == ({"17": 301, "1": 122} if layout == "real" else {"19": 301})
    (demo,) = read_demoset(tmp_path / "o.parquet")
    np.testing.assert_allclose(demo.q_rad, rec.q_rad[::5], atol=1e-12)
