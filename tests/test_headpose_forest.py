"""Forest training and inference on synthetic depth with a known answer, and the model file."""

import json

import numpy as np
import pytest

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.errors import InputError, SchemaError
from headadapt_cli.geometry import matrix_to_quat
from headadapt_cli.headpose.estimate import estimate_frame
from headadapt_cli.headpose.features import PatchGeometry
from headadapt_cli.headpose.frames import R_FRONTAL, matrix_from_ypr
from headadapt_cli.headpose.modelio import MODEL_VERSION, HeadPoseModel, load_model, save_model
from headadapt_cli.headpose.params import EstimatorParams
from headadapt_cli.headpose.train import TrainParams, train_forest
from headadapt_cli.headpose.trainset import LabelledFrame, PatchSampling, build_training_patches

W, H = 160, 120
INTR = PinholeCamera(143.95, 143.95, 79.75, 59.75)      # the Kinect's 575.8 px at a quarter size
RADIUS = 0.09
GEOM = PatchGeometry(side_m=0.16, z_min_m=0.4, z_max_m=1.6)


def sphere_frame(c, wall_m=None, index=0) -> LabelledFrame:
    """Depth of a ball of radius RADIUS at ``c`` before a wall (exact ray casting)."""
    wall_m = c[2] + 0.3 if wall_m is None else wall_m
    x = (np.arange(W) - INTR.cx) / INTR.fx
    y = (np.arange(H) - INTR.cy) / INTR.fy
    d = np.stack(np.broadcast_arrays(x[None, :], y[:, None], np.ones((1, 1))), -1)
    b = d @ c
    a = (d * d).sum(-1)
    disc = b * b - a * (c @ c - RADIUS ** 2)
    t = (b - np.sqrt(np.maximum(disc, 0))) / a
    hit = disc > 0
    depth = np.where(hit, t, wall_m).astype(np.float32)
    label = hit.astype(np.uint8)
    T = None if c is None else np.concatenate([c, matrix_to_quat(R_FRONTAL)])
    return LabelledFrame(index, depth, label, INTR, T, False)


def random_centre(rng):
    z = rng.uniform(0.8, 1.2)
    return np.array([rng.uniform(-0.15, 0.15) * z, rng.uniform(-0.1, 0.1) * z, z])


@pytest.fixture(scope="module")
def ball_model():
    rng = np.random.default_rng(0)
    frames = [sphere_frame(random_centre(rng), index=i) for i in range(80)]
    frames += [LabelledFrame(80 + i, np.full((H, W), rng.uniform(0.9, 1.3), np.float32),
                             np.zeros((H, W), np.uint8), INTR, None, False) for i in range(8)]
    sampling = PatchSampling(n_head=10, n_near=6, n_far=4, n_pool=300)
    tp = build_training_patches(frames, 3, GEOM, sampling)
    forest = train_forest(tp, TrainParams(n_trees=3, max_depth=9, min_leaf=5, n_features=60),
                          seed=3)
    params = EstimatorParams(coarse_stride=2, min_votes=25, max_var_offset_m2=0.002,
                             max_var_rot_rad2=1.0)
    return HeadPoseModel(forest, GEOM, params, training={"seed": 3, "command": "test"})


def test_training_patches_have_consistent_targets():
    rng = np.random.default_rng(1)
    frames = [sphere_frame(random_centre(rng), index=i) for i in range(5)]
    tp = build_training_patches(frames, 1, GEOM, PatchSampling(n_pool=50))
    assert tp.X.shape == (tp.n, 50)
    # a point of the ball's front is less than a radius from the centre (line-of-sight frame)
    d = np.linalg.norm(tp.offset_m[tp.is_head], axis=1)
    assert np.mean((d < RADIUS + 0.01) & (d > RADIUS - 0.02)) > 0.9
    # every ball faces along the optical axis: relative to the line of sight it is turned by the
    # angle between the axis and the ray to its centre, the same for all patches of a frame
    for k, f in enumerate(frames):
        rv = tp.rotvec[tp.is_head & (tp.frame == k)]
        c = f.T_cam_head[:3]
        np.testing.assert_allclose(rv, rv[:1].repeat(len(rv), 0), atol=1e-6)
        assert np.linalg.norm(rv[0]) == pytest.approx(np.arccos(c[2] / np.linalg.norm(c)), abs=1e-5)


def test_forest_finds_the_ball_centre(ball_model):
    rng = np.random.default_rng(7)
    errs = []
    for _ in range(6):
        c = random_centre(rng)
        est = estimate_frame(ball_model, sphere_frame(c).depth_m, INTR)
        assert est.found, est.reason
        errs.append(np.linalg.norm(est.T_cam_head[:3] - c))
    assert np.median(errs) < 0.01
    assert max(errs) < 0.03


def test_forest_finds_no_ball_on_a_wall(ball_model):
    est = estimate_frame(ball_model, np.full((H, W), 1.1, np.float32), INTR)
    assert not est.found and est.reason, est.n_votes


def test_model_file_round_trip(ball_model, tmp_path):
    path = tmp_path / "m.npz"
    save_model(path, ball_model)
    back = load_model(path)
    for k in ("left", "rects", "thr", "p_head", "offset_m", "rotvec", "roots"):
        np.testing.assert_array_equal(getattr(back.forest, k), getattr(ball_model.forest, k))
    assert back.geometry == ball_model.geometry and back.estimator == ball_model.estimator
    assert back.training == {"seed": 3, "command": "test"}
    frame = sphere_frame(np.array([0.02, 0.01, 1.0]))
    a = estimate_frame(ball_model, frame.depth_m, INTR)
    b = estimate_frame(back, frame.depth_m, INTR)
    np.testing.assert_array_equal(a.T_cam_head, b.T_cam_head)


def test_model_file_errors(ball_model, tmp_path):
    with pytest.raises(InputError, match="no such"):
        load_model(tmp_path / "none.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(SchemaError, match="not a head-pose model"):
        load_model(junk)
    path = tmp_path / "m.npz"
    save_model(path, ball_model)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(bytes(arrays["meta"]).decode())
    meta["version"] = 99
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    np.savez(tmp_path / "v99.npz", **arrays)
    with pytest.raises(SchemaError, match="version 99"):
        load_model(tmp_path / "v99.npz")
    arrays.pop("meta")
    arrays["left"] = arrays["left"][:-3]
    meta["version"] = MODEL_VERSION
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(SchemaError, match="inconsistent"):
        load_model(tmp_path / "bad.npz")


def test_training_is_reproducible_from_its_seed():
    rng = np.random.default_rng(4)
    frames = [sphere_frame(random_centre(rng), index=i) for i in range(20)]
    tp = build_training_patches(frames, 5, GEOM, PatchSampling(n_pool=80))
    p = TrainParams(n_trees=2, max_depth=6, min_leaf=5, n_features=30)
    a, b = train_forest(tp, p, seed=9), train_forest(tp, p, seed=9)
    np.testing.assert_array_equal(a.thr, b.thr)
    np.testing.assert_array_equal(a.rects, b.rects)
    c = train_forest(tp, p, seed=10)
    assert a.n_nodes != c.n_nodes or not np.array_equal(a.thr, c.thr)


def test_rotation_regression_learns_a_turned_ball_nose():
    """Votes carry the rotation of the leaves: a forest trained on one pose returns it."""
    R = matrix_from_ypr(0.4, -0.2, 0.1)
    rng = np.random.default_rng(5)
    frames = []
    for i in range(30):
        f = sphere_frame(random_centre(rng), index=i)
        frames.append(LabelledFrame(i, f.depth_m, f.label, INTR,
                                    np.concatenate([f.T_cam_head[:3], matrix_to_quat(R)]), False))
    tp = build_training_patches(frames, 2, GEOM, PatchSampling(n_pool=60))
    forest = train_forest(tp, TrainParams(n_trees=2, max_depth=6, min_leaf=5, n_features=30), 2)
    model = HeadPoseModel(forest, GEOM, EstimatorParams(coarse_stride=2, min_votes=10,
                                                         max_var_rot_rad2=1.0))
    c = np.array([0.0, 0.0, 1.0])
    est = estimate_frame(model, sphere_frame(c).depth_m, INTR)
    assert est.found
    from headadapt_cli.geometry import quat_to_matrix
    from headadapt_cli.headpose.frames import relative_rotation
    # the learnt rotation is relative to the line of sight: at the axis it is the pose itself
    got = relative_rotation(est.T_cam_head[:3], quat_to_matrix(est.T_cam_head[3:]))
    want = relative_rotation(c, R)
    assert np.degrees(np.arccos(np.clip((np.trace(got.T @ want) - 1) / 2, -1, 1))) < 3.0
