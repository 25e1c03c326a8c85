"""The Biwi Kinect Head Pose Database layout, written here and read back."""

import struct

import numpy as np
import pytest

from headadapt_cli.errors import InputError
from headadapt_cli.geometry import matrix_to_quat, quat_to_matrix
from headadapt_cli.headpose import biwi
from headadapt_cli.headpose.frames import R_FRONTAL, matrix_from_ypr


def _cal(f=575.816):
    return biwi.BiwiCalibration(np.array([[f, 0, 320.0], [0, f, 240.0], [0, 0, 1]]),
                                np.zeros(4), np.eye(3), np.zeros(3), (640, 480))


def _depth(rng):
    d = np.zeros((480, 640), np.uint16)
    d[100:380, 200:460] = rng.integers(700, 1200, (280, 260))
    d[rng.random(d.shape) < 0.05] = 0
    d[0, :5] = 900                       # a full run at the very start
    return d


def test_depth_bin_round_trip_and_layout(tmp_path):
    rng = np.random.default_rng(0)
    d = _depth(rng)
    p = tmp_path / "frame_00004_depth.bin"
    biwi.write_depth_bin(p, d)
    np.testing.assert_array_equal(biwi.read_depth_bin(p), d)
    raw = p.read_bytes()
    assert struct.unpack_from("<ii", raw, 0) == (640, 480)
    assert struct.unpack_from("<ii", raw, 8) == (0, 5)        # runs: empty count, full count
    assert struct.unpack_from("<5h", raw, 16) == (900,) * 5
    # an all-empty image is a single run
    biwi.write_depth_bin(tmp_path / "e.bin", np.zeros((4, 6), np.uint16))
    assert (tmp_path / "e.bin").read_bytes() == struct.pack("<iiii", 6, 4, 24, 0)
    np.testing.assert_array_equal(biwi.read_depth_bin(tmp_path / "e.bin"), 0)


def test_damaged_depth_files_are_refused(tmp_path):
    rng = np.random.default_rng(1)
    p = tmp_path / "frame_00000_depth.bin"
    biwi.write_depth_bin(p, _depth(rng))
    raw = p.read_bytes()
    (tmp_path / "cut.bin").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(InputError, match="truncated|corrupt"):
        biwi.read_depth_bin(tmp_path / "cut.bin")
    (tmp_path / "big.bin").write_bytes(struct.pack("<iiii", 4, 4, 10, 10))
    with pytest.raises(InputError, match="corrupt run"):
        biwi.read_depth_bin(tmp_path / "big.bin")
    (tmp_path / "hdr.bin").write_bytes(struct.pack("<ii", -3, 4))
    with pytest.raises(InputError, match="implausible"):
        biwi.read_depth_bin(tmp_path / "hdr.bin")


def test_pose_and_calibration_files(tmp_path):
    R = matrix_from_ypr(0.3, -0.2, 0.1)
    T = np.concatenate([[0.04, -0.03, 0.91], matrix_to_quat(R)])
    biwi.write_pose_txt(tmp_path / "p.txt", T)
    text = (tmp_path / "p.txt").read_text()
    rows = [r for r in text.splitlines() if r.strip()]
    assert len(rows) == 4
    assert [float(v) for v in rows[3].split()] == pytest.approx([40.0, -30.0, 910.0])
    # the file's rotation has the head's axes with R = I when the head is frontal
    R_file = np.array([[float(v) for v in r.split()] for r in rows[:3]])
    np.testing.assert_allclose(R_file, R @ R_FRONTAL.T, atol=1e-8)
    back = biwi.read_pose_txt(tmp_path / "p.txt")
    np.testing.assert_allclose(back[:3], T[:3], atol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(back[3:]), R, atol=1e-8)
    (tmp_path / "bad.txt").write_text("1 2 3\n")
    with pytest.raises(InputError, match="12 numbers"):
        biwi.read_pose_txt(tmp_path / "bad.txt")
    biwi.write_cal(tmp_path / "depth.cal", _cal())
    cal = biwi.read_cal(tmp_path / "depth.cal")
    assert cal.intrinsics.fx == pytest.approx(575.816) and cal.size == (640, 480)
    (tmp_path / "x.cal").write_text("575 0 320\n0 575 240\n0 0 1\n")
    with pytest.raises(InputError, match="blocks"):
        biwi.read_cal(tmp_path / "x.cal")


def test_database_folder_is_read_in_order(tmp_path):
    rng = np.random.default_rng(2)
    truth = {}
    for seq in ("01", "02"):
        d = tmp_path / seq
        d.mkdir()
        biwi.write_cal(d / "depth.cal", _cal())
        biwi.write_cal(d / "rgb.cal", _cal(517.7))
        for i in (3, 4, 5):
            depth = _depth(rng)
            biwi.write_depth_bin(d / f"frame_{i:05d}_depth.bin", depth)
            T = np.concatenate([rng.uniform(-0.1, 0.1, 3) + [0, 0, 1.0],
                                matrix_to_quat(matrix_from_ypr(*rng.uniform(-0.5, 0.5, 3)))])
            if i != 5:                   # a frame without a pose file
                biwi.write_pose_txt(d / f"frame_{i:05d}_pose.txt", T)
            truth[seq, i] = (depth, T if i != 5 else None)
    (tmp_path / "README").write_text("not a sequence")
    frames = list(biwi.iter_biwi(tmp_path))
    assert [(f.sequence, f.index) for f in frames] == sorted(truth)
    for f in frames:
        depth, T = truth[f.sequence, f.index]
        np.testing.assert_array_equal(f.depth_mm, depth)
        if T is None:
            assert f.T_cam_head is None
        else:
            np.testing.assert_allclose(f.T_cam_head[:3], T[:3], atol=1e-9)
            np.testing.assert_allclose(quat_to_matrix(f.T_cam_head[3:]), quat_to_matrix(T[3:]),
                                       atol=1e-8)
        assert f.intrinsics.fx == pytest.approx(575.816)
    assert len(list(biwi.iter_biwi(tmp_path / "02", step=2))) == 2
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="not a Biwi folder"):
        list(biwi.iter_biwi(tmp_path / "empty"))
    with pytest.raises(InputError, match="no such Biwi folder"):
        list(biwi.iter_biwi(tmp_path / "README"))


def test_biwi_frames_become_labelled_training_frames(tmp_path):
    from headadapt_cli.headpose.trainset import biwi_frames

    d = tmp_path / "07"
    d.mkdir()
    biwi.write_cal(d / "depth.cal", _cal())
    depth = np.full((480, 640), 1800, np.uint16)
    depth[200:280, 280:360] = 950
    biwi.write_depth_bin(d / "frame_00000_depth.bin", depth)
    biwi.write_pose_txt(d / "frame_00000_pose.txt",
                        np.concatenate([[0.0, 0.0, 1.0], matrix_to_quat(R_FRONTAL)]))
    (fr,) = list(biwi_frames(tmp_path, step=1))
    assert fr.T_cam_head is not None and fr.label.shape == depth.shape
    assert fr.label[240, 320] == 1 and fr.label[20, 20] == 0
