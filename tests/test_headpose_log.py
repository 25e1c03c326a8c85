"""Head tracks from the depth frames of real bag and MCAP files (written here, read back)."""

import json

import numpy as np
import pytest
from entry import run

from headadapt_cli.errors import InputError
from headadapt_cli.geometry import pose_inv, pose_mul, rotation_distance
from headadapt_cli.headpose.logtrack import estimate_log
from headadapt_cli.headpose.trainset import FrameSpec, render_frames
from headadapt_cli.headtrack import read_head_track
from headadapt_cli.logs.writer import open_writer

T0 = 1_700_000_000_000_000_000
CAM = "camera_depth_optical_frame"
# the Kinect on the robot: 1.2 m in front of the base, looking back at the person's chair
T_BASE_CAM = np.array([0.9, 0.1, 0.45, -0.5, 0.5, -0.5, 0.5])


@pytest.fixture(scope="module")
def frames():
    return [f for f in render_frames(FrameSpec(6, 31, n_subjects=6)) if f.T_cam_head is not None]


def _tf_static(T, parent="base", child=CAM):
    return {"transforms": [{"header": {"stamp": T0, "frame_id": parent}, "child_frame_id": child,
                            "transform": {"translation": dict(zip("xyz", T[:3])),
                                          "rotation": dict(zip("xyzw", T[3:]))}}]}


def _info(fr, stamp):
    K = fr.intrinsics
    return {"header": {"stamp": stamp, "frame_id": CAM}, "height": 480, "width": 640,
            "distortion_model": "plumb_bob", "d": [0.0] * 5,
            "k": [K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1.0], "r": [1.0, 0, 0, 0, 1, 0, 0, 0, 1],
            "p": [K.fx, 0, K.cx, 0, 0, K.fy, K.cy, 0, 0, 0, 1.0, 0]}


def _image(depth, encoding):
    if encoding == "16UC1":
        data = np.where(np.isfinite(depth), np.rint(depth * 1000), 0).astype("<u2")
    elif encoding == "32FC1":
        data = depth.astype("<f4")
    else:                                   # a colour image on the depth topic
        data = np.zeros((480, 640, 3), np.uint8)
    step = data.strides[0]
    return encoding, step, np.ascontiguousarray(data).view(np.uint8).reshape(-1)


def write_log(path, container, frames, *, encoding="16UC1", info=True, tf=True):
    with open_writer(path, container) as w:
        w.add_topic("/tf_static", "tf2_msgs/msg/TFMessage", latched=True)
        w.add_topic("/camera/depth/image_raw", "sensor_msgs/msg/Image")
        if info:
            w.add_topic("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo")
        if tf:
            w.write("/tf_static", T0, _tf_static(T_BASE_CAM))
        for k, fr in enumerate(frames):
            stamp = T0 + (k + 1) * 33_333_333
            enc, step, data = _image(fr.depth_m, encoding)
            w.write("/camera/depth/image_raw", stamp,
                    {"header": {"stamp": stamp, "frame_id": CAM}, "height": 480, "width": 640,
                     "encoding": enc, "is_bigendian": 0, "step": step, "data": data})
            if info:
                w.write("/camera/depth/camera_info", stamp, _info(fr, stamp))
    return path


def _check_track(track, frames):
    assert track.n_frames == len(frames) and track.camera_frame == CAM
    assert track.n_found >= len(frames) - 1
    truth = np.array([f.T_cam_head for f in frames])
    ok = np.isfinite(track.T_cam_head).all(1)
    err = np.linalg.norm(track.T_cam_head[ok, :3] - truth[ok, :3], axis=1)
    assert np.median(err) < 0.02
    # the base-frame track is the camera track seen from the base
    np.testing.assert_allclose(track.T_base_head[ok], pose_mul(T_BASE_CAM, track.T_cam_head[ok]),
                               atol=1e-9)


def test_bag_with_millimetre_depth(frames, tmp_path):
    path = write_log(tmp_path / "s.bag", "ros1-bag", frames)
    track = estimate_log(path)
    _check_track(track, frames)
    assert track.depth_topic == "/camera/depth/image_raw"
    assert track.info_topic == "/camera/depth/camera_info"
    assert np.all(np.diff(track.t_ns) > 0)


def test_mcap_with_metre_depth_and_nan_holes(frames, tmp_path):
    path = write_log(tmp_path / "s.mcap", "mcap-ros2", frames, encoding="32FC1")
    _check_track(estimate_log(path), frames)


def test_missing_camera_info_and_transforms(frames, tmp_path):
    path = write_log(tmp_path / "n.bag", "ros1-bag", frames[:2], info=False, tf=False)
    with pytest.raises(InputError, match="--intrinsics"):
        estimate_log(path)
    from headadapt_cli.camera import PinholeCamera

    K = frames[0].intrinsics
    track = estimate_log(path, intrinsics=PinholeCamera(K.fx, K.fy, K.cx, K.cy))
    assert track.T_base_head is None and "not connected" in track.base_error
    ext = tmp_path / "ext.json"
    ext.write_text(json.dumps({"parent": "base", "child": CAM,
                               "translation": list(T_BASE_CAM[:3]),
                               "rotation": list(T_BASE_CAM[3:])}))
    track = estimate_log(path, intrinsics=PinholeCamera(K.fx, K.fy, K.cx, K.cy), extrinsics=ext)
    assert track.T_base_head is not None


def test_command_writes_both_tracks(frames, tmp_path, capsys):
    path = write_log(tmp_path / "s.bag", "ros1-bag", frames)
    out = tmp_path / "head.csv"
    code, stdout, err = run(capsys, "estimate-head", path, "-o", out, "--json")
    assert code == 0, err
    info = json.loads(stdout)
    assert info["frames"] == len(frames) and info["base_track"]
    base = read_head_track(out)
    cam = read_head_track(tmp_path / "head_cam.csv")
    assert len(base.t_s) == len(frames) and base.t_s[0] == 0.0
    ok = base.valid & cam.valid
    truth_base = pose_mul(T_BASE_CAM, np.array([f.T_cam_head for f in frames]))
    assert np.median(np.linalg.norm(base.T_base_head[ok, :3] - truth_base[ok, :3], axis=1)) < 0.02
    ang = rotation_distance(pose_mul(pose_inv(T_BASE_CAM), base.T_base_head[ok])[:, 3:],
                            cam.T_base_head[ok, 3:])
    assert np.all(ang < 1e-6)
    # the output exists now: refused without --force, accepted with it
    code, _, err = run(capsys, "estimate-head", path, "-o", out)
    assert code == 2 and "exists" in err
    code, stdout, err = run(capsys, "estimate-head", path, "-o", out, "--force", "--frame",
                            "camera", "--step", "2")
    assert code == 0, err
    assert "head found in" in stdout
    assert len(read_head_track(out).t_s) == (len(frames) + 1) // 2


@pytest.mark.parametrize("case, message", [
    ("rgb", "depth encoding 'rgb8' is not supported"),
    ("nodepth", "no depth image topic"),
    ("suffix", "must end in .csv or .parquet"),
    ("missing", "no such file"),
])
def test_command_errors_are_one_line(frames, tmp_path, capsys, case, message):
    path = tmp_path / "e.bag"
    out = tmp_path / "t.csv"
    if case == "rgb":
        write_log(path, "ros1-bag", frames[:1], encoding="rgb8")
    elif case == "nodepth":
        with open_writer(path, "ros1-bag") as w:
            w.add_topic("/tf_static", "tf2_msgs/msg/TFMessage", latched=True)
            w.write("/tf_static", T0, _tf_static(T_BASE_CAM))
    elif case == "suffix":
        write_log(path, "ros1-bag", frames[:1])
        out = tmp_path / "t.txt"
    else:
        path = tmp_path / "none.bag"
    code, stdout, err = run(capsys, "estimate-head", path, "-o", out)
    assert code in (1, 2), err
    assert message in err and "Traceback" not in err and stdout == ""
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()
