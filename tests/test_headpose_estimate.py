"""The shipped head-pose model on rendered frames: accuracy, frames without a head, bad input."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headadapt_cli.errors import InputError
from headadapt_cli.headpose import estimate_frame, estimate_stream, load_model
from headadapt_cli.headpose.estimate import planar_fraction, quadric_fraction, sphere_fraction
from headadapt_cli.headpose.features import foreground, prepare
from headadapt_cli.headpose.frames import rotvec_to_matrix
from headadapt_cli.headpose.modelio import default_model_path
from headadapt_cli.headpose.scenes import empty_scene
from headadapt_cli.headpose.trainset import FrameSpec, render_frames
from headadapt_cli.headpose.validate import evaluate, pose_errors

SEED = 4711          # neither the training (1) nor the validation (1001) seed


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def frames():
    return list(render_frames(FrameSpec(10, SEED, n_subjects=10)))


def test_shipped_model_is_small_and_describes_its_training(model):
    assert default_model_path().stat().st_size <= 25e6
    t = model.training
    assert t["command"].startswith("headadapt train-head-model")
    assert t["seed"] == t["config"]["seed"]
    assert t["validation"]["seed"] == t["seed"] + 1000
    assert model.forest.n_trees >= 5 and model.shape is not None and model.shape.n_modes >= 8


def test_accuracy_on_new_subjects(model, frames):
    ests = [estimate_frame(model, f.depth_m, f.intrinsics) for f in frames]
    assert all(e.found for e in ests), [e.reason for e in ests]
    err = pose_errors(np.array([e.T_cam_head for e in ests]),
                      np.array([f.T_cam_head for f in frames]))
    assert np.median(err.geodesic_deg) < 2.5
    assert np.median(err.centre_mm) < 6.0
    assert np.mean(err.geodesic_deg < 5.0) >= 0.8       # profile views are the hard part
    assert all(e.refined and e.fit_rms_m < 0.003 for e in ests)
    for e in ests:
        assert 0.0 < e.confidence <= 1.0 and e.n_votes >= model.estimator.min_votes
        assert abs(np.linalg.norm(e.T_cam_head[3:]) - 1.0) < 1e-9


def test_shipped_model_reproduces_its_validation_figures(model):
    v = model.training["validation"]
    spec = FrameSpec(v["n_frames"], v["seed"], n_subjects=v["n_subjects"],
                     empty_fraction=v["empty_fraction"])
    figures, _ = evaluate(model, render_frames(spec))
    got, want = figures.to_dict(), v["figures"]
    # Another numpy/numba build may round a fit's last bits otherwise and tip one frame across
    # a threshold: the frame counts are exact, the outcomes may move by one frame.
    for key in ("n_person_frames", "n_empty_frames"):
        assert got[key] == want[key], key
    assert got["false_poses"] <= want["false_poses"] + 1
    one_frame = 1.0 / want["n_person_frames"]
    assert got["detection_rate"] == pytest.approx(want["detection_rate"], abs=one_frame + 1e-9)
    for key in ("mae_yaw_deg", "mae_pitch_deg", "mae_roll_deg", "median_geodesic_deg"):
        assert got[key] == pytest.approx(want[key], abs=0.25), key
    for key in ("median_centre_mm", "mean_centre_mm"):
        assert got[key] == pytest.approx(want[key], abs=0.5), key


def test_no_person_gives_no_pose_with_a_reason(model):
    from headadapt_cli.camera import PinholeCamera
    from headadapt_cli.sim.kinect import kinect_depth_camera
    from headadapt_cli.sim.person import subject_shapes
    from headadapt_cli.sim.render import render_depth

    cam = kinect_depth_camera()
    K = PinholeCamera(cam.fx, cam.fy, cam.cx, cam.cy)
    subject = subject_shapes(1, SEED)[0]
    for i in range(4):
        rng = np.random.default_rng([SEED, i])
        scene, T = empty_scene(rng, subject, cam)
        est = estimate_frame(model, render_depth(cam, scene, T, rng=rng).depth_m, K)
        assert not est.found and est.reason


@pytest.mark.parametrize("kind", ["zeros_mm", "zeros_m", "nan", "far"])
def test_empty_depth_images(model, frames, kind):
    K = frames[0].intrinsics
    depth = {"zeros_mm": np.zeros((480, 640), np.uint16),
             "zeros_m": np.zeros((480, 640), np.float32),
             "nan": np.full((480, 640), np.nan, np.float32),
             "far": np.full((480, 640), 3.5, np.float32)}[kind]
    est = estimate_frame(model, depth, K)
    assert not est.found and "no valid depth" in est.reason


def test_large_holes(model, frames):
    f = frames[0]
    K = f.intrinsics
    c = f.T_cam_head[:3]
    u, v = c[0] / c[2] * K.fx + K.cx, c[1] / c[2] * K.fy + K.cy
    r = int(K.fx * 0.15 / c[2])
    holed = f.depth_m.copy()
    holed[max(int(v) - r, 0):int(v) + r, max(int(u) - r, 0):int(u) + r] = np.nan
    est = estimate_frame(model, holed, K)          # the head is gone: no pose, or not there
    assert not est.found or np.linalg.norm(est.T_cam_head[:3] - c) > 0.1
    assert est.found or est.reason
    rng = np.random.default_rng(0)
    sparse = f.depth_m.copy()
    sparse[rng.random(sparse.shape) < 0.3] = np.nan  # 30 % of the returns lost at random
    est = estimate_frame(model, sparse, K)
    assert est.found and np.linalg.norm(est.T_cam_head[:3] - c) < 0.03


def test_millimetres_and_metres_agree(model, frames):
    f = frames[1]
    mm = np.where(np.isfinite(f.depth_m), np.rint(f.depth_m * 1000), 0).astype(np.uint16)
    a = estimate_frame(model, mm, f.intrinsics)
    b = estimate_frame(model, mm.astype(np.float32) / 1000, f.intrinsics)
    assert a.found and b.found
    err = pose_errors(a.T_cam_head, b.T_cam_head)     # float32 metres round differently
    assert err.geodesic_deg[0] < 0.1 and err.centre_mm[0] < 0.2


def test_stream_keeps_order_and_names_bad_frames(model, frames):
    K = frames[0].intrinsics
    items = [(1000 + i, "cam", f.depth_m, K) for i, f in enumerate(frames[:3])]
    items.append((2000, "cam", np.full((480, 640), np.nan, np.float32),
                  np.array([[K.fx, 0, K.cx], [0, K.fy, K.cy], [0, 0, 1]])))
    out = list(estimate_stream(items, model))
    assert [s.t_ns for s in out] == [1000, 1001, 1002, 2000]
    assert all(s.found for s in out[:3]) and not out[3].found and out[3].reason
    bad = [(3_000_000_000, "cam", np.zeros((480, 640, 3), np.float32), K)]
    with pytest.raises(InputError, match=r"t=3\.000 s.*2-D"):
        list(estimate_stream(bad, model))
    with pytest.raises(InputError, match="uint16"):
        list(estimate_stream([(0, "cam", np.zeros((480, 640), np.int32), K)], model))
    with pytest.raises(InputError, match="9 values"):
        list(estimate_stream([(0, "cam", frames[0].depth_m, [1.0, 2.0])], model))


def test_a_head_that_would_hide_the_wall_behind_is_no_head(model):
    """A box held up before a wall fits a head's surface well; the head fitted there would hide
    the wall the camera sees around the box, so there is no pose (whatever the fit's cost)."""
    spec = FrameSpec(240, 90210, n_subjects=240, empty_fraction=40 / 240)
    fr = next(render_frames(spec, range(53, 54)))
    assert fr.T_cam_head is None
    loose = model.with_settings(max_see_through=1.0, refine_max_cost=1.0,
                                max_planar_fraction=1.0, max_sphere_fraction=1.0,
                                max_neck_gap=1.0, max_quadric_fraction=1.0,
                                min_body_support=0.0)
    assert estimate_frame(loose, fr.depth_m, fr.intrinsics).found
    est = estimate_frame(model.with_settings(refine_max_cost=1.0, max_planar_fraction=1.0,
                                             max_sphere_fraction=1.0, max_quadric_fraction=1.0),
                         fr.depth_m, fr.intrinsics)
    assert not est.found and "hide surfaces seen behind it" in est.reason
    assert not estimate_frame(model, fr.depth_m, fr.intrinsics).found


def test_a_flat_surface_is_no_head_and_a_head_is_neither_flat_nor_a_ball(model, frames):
    """The box of the frame above shows one to three planes: most of its points lie on two of
    them, so it is refused before any fit; the rendered heads stay far below both limits."""
    spec = FrameSpec(240, 90210, n_subjects=240, empty_fraction=40 / 240)
    fr = next(render_frames(spec, range(53, 54)))
    est = estimate_frame(model.with_settings(refine_max_cost=1.0, max_see_through=1.0),
                         fr.depth_m, fr.intrinsics)
    assert not est.found and "flat" in est.reason
    limit = model.estimator.max_planar_fraction
    for f in frames[:20]:
        if f.T_cam_head is None:
            continue
        ri = prepare(f.depth_m, f.intrinsics)
        c = f.T_cam_head[:3]
        u0, u1, v0, v1 = ri.box_around(c, model.estimator.refine_radius_m)
        v, u = np.nonzero(foreground(ri, model.geometry)[v0:v1, u0:u1])
        p = ri.points(v + v0, u + u0)
        p = p[((p - c) ** 2).sum(1) < model.estimator.refine_radius_m ** 2]
        tol = model.estimator.shape_tolerance_m
        assert planar_fraction(p, tol) < 0.85 * limit
        assert sphere_fraction(p, tol) < 0.9 * model.estimator.max_sphere_fraction
        assert quadric_fraction(p, tol) < model.estimator.max_quadric_fraction


@settings(max_examples=25)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
       st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), st.floats(0.0, 0.5))
def test_plane_and_sphere_fractions_in_any_pose(w, t, plane_share):
    """Points on a plane, or on two faces of a box: all on two planes; a ball of a head's size:
    all on one sphere, under a fifth near two planes (a 6 mm band holds 1/30 of a 18 cm sphere,
    more by chance in 400 points); moving the points rigidly changes neither fraction."""
    rng = np.random.default_rng(7)
    d = rng.normal(size=(400, 3))
    ball = 0.09 * d / np.linalg.norm(d, axis=1, keepdims=True)
    flat = np.c_[rng.uniform(-0.1, 0.1, (300, 2)), np.zeros(300)]
    box = np.concatenate([flat[:150], flat[150:, [2, 0, 1]]])       # two faces at right angles
    n = int(round(plane_share * 400))
    mix = np.concatenate([flat[:n], ball[n:]])
    R, x = rotvec_to_matrix(np.array(w)), np.array(t)
    assert planar_fraction(flat @ R.T + x, 0.003) == 1.0
    assert planar_fraction(box @ R.T + x, 0.003) == 1.0
    assert planar_fraction(ball @ R.T + x, 0.003) < 0.2
    assert sphere_fraction(ball @ R.T + x, 0.003) == 1.0
    assert sphere_fraction(box @ R.T + x, 0.003) < 0.5
    for f in (planar_fraction, sphere_fraction):
        assert abs(f(mix @ R.T + x, 0.003) - f(mix, 0.003)) <= 0.01


def test_a_fitted_shape_far_from_every_head_is_no_head(model, frames):
    """Rendered heads of unseen subjects fit within 6 standard deviations of the shape modes
    (all found under that tighter limit); a limit no head's shape meets refuses them, naming
    the reason."""
    tight = model.with_settings(max_shape_norm=6.0)
    assert all(estimate_frame(tight, f.depth_m, f.intrinsics).found for f in frames)
    est = estimate_frame(model.with_settings(max_shape_norm=0.05), frames[0].depth_m,
                         frames[0].intrinsics)
    assert not est.found and "unlike any head" in est.reason


def test_a_head_with_nothing_below_it_is_refused(model, frames):
    from headadapt_cli.headpose.estimate import neck_gap_fraction

    f = frames[2]
    T = f.T_cam_head
    ri = prepare(f.depth_m, f.intrinsics)
    assert neck_gap_fraction(T, 1.0, ri, model.estimator.neck_gap_m) < 0.2   # a neck is there
    # the same head floating before a wall 1.5 m behind it: everything below the chin is gone
    K = f.intrinsics
    c = T[:3]
    v_chin = int(round((c[1] + 0.08) / c[2] * K.fy + K.cy))
    floating = f.depth_m.copy()
    floating[v_chin:] = np.float32(c[2] + 1.5)
    ri = prepare(floating, K)
    assert neck_gap_fraction(T, 1.0, ri, model.estimator.neck_gap_m) > 0.6
    est = estimate_frame(model, floating, K)
    assert not est.found and "nothing carries" in est.reason, est.reason


def test_a_body_carries_each_head_also_with_the_camera_rolled(model, frames):
    """At each frame's true pose the points below the head find the torso; with the image
    turned 90° (a camera held rolled) the body lies along the head's own down, and is found."""
    from headadapt_cli.camera import PinholeCamera
    from headadapt_cli.geometry import matrix_to_quat, quat_to_matrix
    from headadapt_cli.headpose.estimate import body_support_fraction

    margin = model.estimator.body_margin_m
    for f in frames[:6]:
        T, K = f.T_cam_head, f.intrinsics
        assert body_support_fraction(T, 1.0, prepare(f.depth_m, K), margin) >= 0.8
        # np.rot90: pixel (u, v) goes to (v, W - 1 - u); the camera turns about its optical axis
        W = f.depth_m.shape[1]
        K90 = PinholeCamera(K.fy, K.fx, K.cy, W - 1 - K.cx, f.depth_m.shape[0], W)
        R90 = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
        T90 = np.concatenate([R90 @ T[:3], matrix_to_quat(R90 @ quat_to_matrix(T[3:]))])
        rolled = prepare(np.ascontiguousarray(np.rot90(f.depth_m)), K90)
        assert body_support_fraction(T90, 1.0, rolled, margin) >= 0.8
        # the same head moved 35 cm up, in the air: nothing below it but the wall
        up = T.copy()
        up[1] -= 0.35
        assert body_support_fraction(up, 1.0, prepare(f.depth_m, K), margin) < 0.3


def test_the_coarse_cells_a_refused_frame_keeps_give_the_checks_of_every_cell(model, frames):
    """The checks of a head's surroundings read on every other cell (what a frame refused for
    the session keeps, 8 times smaller) find the fractions found on every cell: at the true pose
    (a neck and a body are there) and moved 35 cm up (nothing below it)."""
    from headadapt_cli.headpose.estimate import (
        body_support_fraction,
        neck_gap_fraction,
        see_through_fraction,
        surroundings_failure,
    )

    p = model.estimator
    for f in frames[:6]:
        ri = prepare(f.depth_m, f.intrinsics)
        cells = ri.coarse(2)
        assert cells.z_m.nbytes * 8 == ri.z_m.nbytes and cells.step == 2
        up = f.T_cam_head.copy()
        up[1] -= 0.35
        for T in (f.T_cam_head, up):
            fine = [see_through_fraction(model.shape, T, 1.0, ri,
                                         ri.box_around(T[:3], p.refine_radius_m), p.see_through_m),
                    neck_gap_fraction(T, 1.0, ri, p.neck_gap_m),
                    body_support_fraction(T, 1.0, ri, p.body_margin_m)]
            coarse = [see_through_fraction(model.shape, T, 1.0, cells,
                                           cells.box_around(T[:3], p.refine_radius_m),
                                           p.see_through_m),
                      neck_gap_fraction(T, 1.0, cells, p.neck_gap_m),
                      body_support_fraction(T, 1.0, cells, p.body_margin_m)]
            np.testing.assert_allclose(coarse, fine, atol=0.06)
            assert ((surroundings_failure(model.shape, T, 1.0, ri, T[:3], p) is None)
                    == (surroundings_failure(model.shape, T, 1.0, cells, T[:3], p) is None))
        assert surroundings_failure(model.shape, f.T_cam_head, 1.0, cells,
                                    f.T_cam_head[:3], p) is None
        assert surroundings_failure(model.shape, up, 1.0, cells, up[:3], p) is not None


def test_a_head_on_a_narrow_stand_is_no_head(model, frames):
    """A head whose neck goes down into a stand 12 cm wide, the wall 1.5 m behind on either
    side of it: the torso points find the stand, the shoulders' find the wall, so no pose."""
    from headadapt_cli.headpose.estimate import body_support_fraction

    f = frames[2]
    T, K = f.T_cam_head, f.intrinsics
    c = T[:3]
    v_chin = int(round((c[1] + 0.08) / c[2] * K.fy + K.cy))
    u0, u1 = (int(round((c[0] + dx) / c[2] * K.fx + K.cx)) for dx in (-0.06, 0.06))
    stand = f.depth_m.copy()
    below = stand[v_chin:]
    keep = below[:, u0:u1].copy()
    below[:] = np.float32(c[2] + 1.5)
    below[:, u0:u1] = keep
    ri = prepare(stand, K)
    margin = model.estimator.body_margin_m
    assert body_support_fraction(T, 1.0, ri, margin) < model.estimator.min_body_support
    assert body_support_fraction(T, 1.0, prepare(f.depth_m, K), margin) >= 0.8
    est = estimate_frame(model, stand, K)
    assert not est.found and "no body below it" in est.reason, est.reason


def test_a_head_sized_object_with_no_body_below_is_no_head(model):
    """A widened frame without a person (seed 7272, one of those the threshold was chosen on):
    an object that passes every other check, refused because no body is below it."""
    from headadapt_cli.headpose.widen import Widening

    w = Widening(fraction=1.0, camera_probs=(1.0, 0.0, 0.0), occlusion_prob=0.0)
    fr = next(render_frames(FrameSpec(200, 7272, n_subjects=6, empty_fraction=1.0, widening=w),
                            range(2, 3)))
    assert fr.T_cam_head is None
    assert estimate_frame(model.with_settings(min_body_support=0.0), fr.depth_m,
                          fr.intrinsics).found
    est = estimate_frame(model, fr.depth_m, fr.intrinsics)
    assert not est.found and "no body below it" in est.reason, est.reason


def test_an_ellipsoid_in_any_pose_lies_on_one_quadric():
    """The visible half of a head-sized ellipsoid, moved rigidly anywhere: all its points on the
    fitted quadric; a plane with a ball beside it: far fewer."""
    rng = np.random.default_rng(3)
    d = rng.normal(size=(2000, 3))
    e = d / np.linalg.norm(d, axis=1, keepdims=True) * [0.07, 0.09, 0.11]
    e = e[e[:, 2] < 0]
    flat = np.c_[rng.uniform(-0.1, 0.1, (200, 2)), np.zeros(200)]
    mix = np.concatenate([flat, 0.5 * e[:200] + [0.0, 0.0, -0.05]])
    for k in range(5):
        R, x = rotvec_to_matrix(rng.uniform(-3, 3, 3)), rng.uniform(-1, 1, 3) + [0, 0, 1.5]
        assert quadric_fraction(e @ R.T + x, 0.003) > 0.99, k
        assert quadric_fraction(mix @ R.T + x, 0.003) < 0.7, k


def test_a_head_sized_ellipsoid_without_a_person_is_no_head(model):
    """A widened frame without a person (seed 5150, the seed its threshold was chosen on): a
    head-sized object the forest and the fit take for a head without the quadric check, refused
    with it, naming the quadric."""
    from headadapt_cli.headpose.widen import Widening

    w = Widening(fraction=1.0, camera_probs=(1.0, 0.0, 0.0), occlusion_prob=0.0)
    spec = FrameSpec(180, 5150, n_subjects=6, empty_fraction=60 / 180, widening=w)
    fr = next(render_frames(spec, range(32, 33)))
    assert fr.T_cam_head is None
    assert estimate_frame(model.with_settings(max_quadric_fraction=1.0), fr.depth_m,
                          fr.intrinsics).found
    est = estimate_frame(model, fr.depth_m, fr.intrinsics)
    assert not est.found and "ellipsoid" in est.reason and "on one quadric" in est.reason


def test_a_far_ball_lies_on_its_sphere_within_the_depth_step_there(model):
    """A strongly widened frame without a person (seed 1212): a ball 1.9 m away, whose Kinect
    points scatter over depth steps of about 11 mm, found as a head with a fixed 3 mm tolerance
    and refused as a ball with the tolerance that grows with the depth step."""
    from headadapt_cli.headpose.widen import Widening

    w = Widening(fraction=1.0, proportion=0.25, n_bumps=20, bump_m=0.012, hair_volume_prob=0.6,
                 beard_prob=0.5, glasses_prob=0.5, camera_probs=(1.0, 0.0, 0.0),
                 occlusion_prob=0.0, max_blobs=3)
    fr = next(render_frames(FrameSpec(3, 1212, n_subjects=8, empty_fraction=1.0, widening=w),
                            range(2, 3)))
    assert fr.T_cam_head is None
    fixed = estimate_frame(model.with_settings(shape_tolerance_per_m2=0.0), fr.depth_m,
                           fr.intrinsics)
    assert fixed.found and fixed.T_cam_head[2] > 1.8
    est = estimate_frame(model, fr.depth_m, fr.intrinsics)
    assert not est.found and "is a ball" in est.reason


def test_the_camera_sees_through_a_misplaced_head_more_than_the_true_one(model, frames):
    """The free-space term of the fit's score: the mean head at each frame's true pose lets
    fewer rays through it than the same head turned 60° in yaw, 40° in pitch or 4 cm aside."""
    from headadapt_cli.geometry import quat_to_matrix
    from headadapt_cli.headpose.refine import (
        FREE_SPACE_BOX_M,
        RefineParams,
        fit_from,
        free_space_fraction,
    )

    for f in frames[:5]:
        ri = prepare(f.depth_m, f.intrinsics)
        R, c = quat_to_matrix(f.T_cam_head[3:]), f.T_cam_head[:3]
        Rs = np.stack([R, R @ rotvec_to_matrix(np.array([0.0, 0.0, np.radians(60)])),
                       R @ rotvec_to_matrix(np.array([0.0, np.radians(40), 0.0])), R])
        ts = np.stack([c, c, c, c + [0.04, 0.0, 0.0]])
        fits = fit_from(model.shape, np.zeros((5, 3)) + c, Rs, ts, np.ones(4),
                        model.shape.n_modes, 0, RefineParams())
        through = free_space_fraction(model.shape, fits, ri, ri.box_around(c, FREE_SPACE_BOX_M),
                                      0.01, 400)
        assert np.all((through >= 0) & (through <= 1))
        assert through[0] + 0.01 < through[1:].min(), through


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=1, max_size=40),
       st.lists(st.integers(0, 20), min_size=40, max_size=40),
       st.sampled_from([0.0, 0.5, 1.0]))
def test_candidates_come_in_the_order_of_their_whole_scores(partial, free, weight):
    """The refinement's candidates are taken in the order ``argsort`` of their whole scores
    (partial + weight·free space; ties by index) gives, while the free-space fraction is
    asked of each candidate once, and before the first is known of none whose partial score is
    above the whole score of the best partial one (it cannot come first). Values on a grid of
    1/8: ties happen."""
    from headadapt_cli.headpose.refine import _in_score_order

    part = np.array(partial, float) / 8.0
    fs = np.array(free[:len(part)], float) / 32.0
    asked: list[int] = []

    def ask(idx):
        asked.extend(int(i) for i in idx)
        return fs[idx]

    whole = part + weight * fs
    order = _in_score_order(part, ask, weight)
    assert next(order) == int(np.argmin(whole))
    first_bound = whole[int(np.argmin(part))]      # the best partial's whole score
    assert all(part[i] <= first_bound for i in asked)
    assert [int(np.argmin(whole)), *order] == np.argsort(whole, kind="stable").tolist()
    assert sorted(asked) == sorted(set(asked)) == list(range(len(part)))
    assert list(_in_score_order(part, None, weight)) == np.argsort(part, kind="stable").tolist()


def test_a_session_first_pass_keeps_distinct_other_candidates(model, frames):
    """With ``keep_points`` each refined frame keeps at most ``n_alternatives`` of the fit's
    other candidates, each more than ``alternative_deg`` from the chosen pose and from each
    other; without it, none."""
    from headadapt_cli.geometry import rotation_distance

    refine = model.refine
    kept = 0
    for f in frames[:12]:
        est = estimate_frame(model, f.depth_m, f.intrinsics, keep_points=True)
        assert estimate_frame(model, f.depth_m, f.intrinsics).T_alternatives is None
        if not est.found:
            continue
        A = est.T_alternatives
        assert A is not None and A.shape[1] == 7 and len(A) <= refine.n_alternatives
        kept += len(A)
        # the chosen pose is polished after the choice: a degree of slack
        for i, a in enumerate(A):
            assert np.degrees(rotation_distance(a[3:], est.T_cam_head[3:])) \
                > refine.alternative_deg - 1.0
            for b in A[:i]:
                assert np.degrees(rotation_distance(a[3:], b[3:])) > refine.alternative_deg
    assert kept > 0
