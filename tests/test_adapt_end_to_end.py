"""index + adapt end to end, on demonstrations taught on the real Baxter URDF."""

import json

import numpy as np
import pandas as pd
import pytest
from entry import run_cli, run_main
from scenario import make_demos, moving_head_track

from headadapt_cli.adapt import AdaptSettings, adapt
from headadapt_cli.headtrack import clean_head_track, write_head_track
from headadapt_cli.index import build_index
from headadapt_cli.kinematics import ArmKinematics
from headadapt_cli.model import write_demoset
from headadapt_cli.outputs import SDK_CSV_COLUMNS
from headadapt_cli.tasks import task_params
from headadapt_cli.timing import accel_limits

PARAMS = task_params("generic")


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics("left")


@pytest.fixture(scope="module")
def demos(kin):
    return make_demos(kin, 3)


@pytest.fixture(scope="module")
def moving_run(kin, demos):
    t, T = moving_head_track()
    return adapt(build_index(demos), clean_head_track(t, T, "moving.csv"),
                 AdaptSettings(params=PARAMS), kin)


def test_head_relative_error_at_task_point_with_moving_head(moving_run):
    m = moving_run.metrics["metrics"]
    assert m["task_time_s"] > 1.0          # the hold was reached and lasted
    assert m["task_error_mm"] <= 1.0
    assert m["task_error_deg"] <= 0.5
    assert m["ik_failures"] == 0 and m["completed"]


def test_outputs_within_joint_limits_and_finite(moving_run, kin):
    tr = moving_run.timed
    assert np.isfinite(tr.q_rad).all() and np.isfinite(moving_run.q_all_rad).all()
    assert np.all(tr.q_rad >= kin.lower_rad - 1e-9) and np.all(tr.q_rad <= kin.upper_rad + 1e-9)
    h = np.diff(tr.t_s)[:, None]
    v = np.diff(tr.q_rad, axis=0) / h
    a = np.diff(v, axis=0) / h[1:]
    assert np.all(np.abs(v) <= kin.velocity_limit_rad_s * (1 + 1e-6))
    assert np.all(np.abs(a) <= accel_limits(kin.velocity_limit_rad_s,
                                            PARAMS.accel_limit_rad_s2) * (1 + 1e-6))


def test_unchanged_head_reproduces_the_demonstration(kin, demos):
    d = demos[0]
    track = clean_head_track(d.t_s, d.T_base_head, "same.csv")
    res = adapt(build_index([d]), track, AdaptSettings(params=PARAMS), kin)
    # the achieved tool path is the demonstrated one, on the demonstration's schedule
    assert abs(res.metrics["metrics"]["duration_adapted_s"] - d.duration_s) < 0.2
    from headadapt_cli.geometry import resample_poses

    demo_at = resample_poses(d.t_s, d.T_base_ee, np.clip(res.timed.t_s, 0, d.t_s[-1]))
    err = np.linalg.norm(res.T_base_ee_achieved[:, :3] - demo_at[:, :3], axis=1)
    assert np.median(err) < 2e-3 and err.max() < 0.02


def test_head_that_leaves_reach_is_reported_unreachable(kin, demos):
    t, T = moving_head_track(shift=(0.8, 0.6, 0.5))
    res = adapt(build_index(demos), clean_head_track(t, T), AdaptSettings(params=PARAMS), kin)
    assert res.metrics["metrics"]["ik_failures"] > 0
    assert res.metrics["ik"]["times_s"]


@pytest.fixture(scope="module")
def files(tmp_path_factory, demos):
    d = tmp_path_factory.mktemp("cli")
    write_demoset(d / "demos.parquet", demos)
    t, T = moving_head_track()
    T = T.copy()
    T[40:50] = np.nan                                  # a dropout
    T[60, 3:] = 0.0                                    # a zero quaternion
    write_head_track(d / "track.csv", clean_head_track(t, T, "track"))
    return d


def test_cli_index_and_adapt(files):
    r = run_cli("index", files / "demos.parquet", "-o", files / "demos.index", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["arm"] == "left"
    out = files / "run"
    r = run_cli("adapt", files / "demos.index", files / "track.csv", "-o", out, "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["head_track"]["missing"] == 11
    assert json.loads((out / "summary.json").read_text())["metrics"] == summary["metrics"]
    joints = pd.read_csv(out / "joints.csv")
    assert tuple(joints.columns) == SDK_CSV_COLUMNS
    assert joints["time"].iloc[0] == 0.0 and joints["time"].is_monotonic_increasing
    traj = pd.read_parquet(out / "trajectory.parquet")
    assert len(traj) == len(joints) and {"tf", "phase", "demo_0", "error_mm"} <= set(traj.columns)
    for png in ("ee_path.png", "joints.png", "head_relative_error.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    from rosbags.highlevel import AnyReader

    with AnyReader([out / "trajectory.mcap"]) as reader:
        topics = {c.topic: c.msgcount for c in reader.connections}
        assert topics["/robot/joint_states"] == len(joints)
        assert topics["/headadapt/joint_trajectory"] == 1
        conn = [c for c in reader.connections if c.topic == "/robot/joint_states"]
        _, _, raw = next(reader.messages(connections=conn))
        msg = reader.deserialize(raw, conn[0].msgtype)
        np.testing.assert_allclose(msg.position, joints.iloc[0, [1, 2, 3, 4, 5, 6, 7, 9, 10, 11,
                                                                 12, 13, 14, 15]], atol=1e-6)
    # an existing output is refused, and nothing changes
    r = run_cli("adapt", files / "demos.index", files / "track.csv", "-o", out)
    assert r.returncode == 2 and "exists" in r.stderr and "Traceback" not in r.stderr


def test_cli_bad_inputs_fail_cleanly(files, tmp_path):
    (tmp_path / "back.csv").write_text(
        "time,x,y,z,qx,qy,qz,qw\n0,1,0,0,0,0,0,1\n-1,1,0,0,0,0,0,1\n")
    index = files / "demos.index"
    if not index.exists():
        assert run_main("index", files / "demos.parquet", "-o", index).returncode == 0
    r = run_main("adapt", index, tmp_path / "back.csv", "-o", tmp_path / "o1")
    assert r.returncode == 1 and "backwards" in r.stderr and "Traceback" not in r.stderr
    (tmp_path / "bad.index").write_bytes(b"garbage")
    r = run_main("adapt", tmp_path / "bad.index", tmp_path / "back.csv", "-o", tmp_path / "o2")
    assert r.returncode == 1 and "bad.index" in r.stderr
    far = tmp_path / "far.csv"
    t, T = moving_head_track(shift=(0.8, 0.6, 0.5))
    write_head_track(far, clean_head_track(t, T))
    r = run_main("adapt", index, far, "-o", tmp_path / "o3")
    assert r.returncode == 3 and "unreachable" in r.stderr
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o3").exists()
    assert not list(tmp_path.glob(".o*"))            # no partial output left behind
    r = run_main("adapt", index, far, "-o", tmp_path / "o4", "--allow-unreachable", "--no-plots")
    assert r.returncode == 0 and (tmp_path / "o4" / "joints.csv").exists()


def test_k_nearest_blend_with_hysteresis(kin, demos):
    t, T = moving_head_track()
    params = PARAMS.replace(knn_k=2, hysteresis_m=0.01)
    res = adapt(build_index(demos), clean_head_track(t, T), AdaptSettings(params=params), kin)
    m = res.metrics["metrics"]
    assert m["completed"] and m["ik_failures"] == 0
    assert res.plan.selected.shape[1] == 2
    np.testing.assert_allclose(res.plan.weights.sum(axis=1), 1.0)
    # a blend of demonstrations that all hold the same head-relative pose keeps that pose
    assert m["task_error_mm"] <= 1.0 and m["task_error_deg"] <= 0.5
