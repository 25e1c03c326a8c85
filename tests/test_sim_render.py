"""Rendered Kinect depth against analytic geometry, and the noise model against its formulas."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headadapt_cli.geometry import pose_inv, pose_mul, quat_rotate
from headadapt_cli.sim import (
    LABEL_BODY,
    LABEL_HEAD,
    LABEL_OCCLUDER,
    LABEL_SCENE,
    KinectNoise,
    Occluder,
    Scene,
    SubjectShape,
    depth_to_mm,
    kinect_axial_sigma_m,
    kinect_depth_camera,
    kinect_rgb_camera,
    mm_to_depth,
    random_occluder,
    render_depth,
    render_rgb,
    subject_shapes,
)
from headadapt_cli.sim.kinect import quantization_step_m, quantize_depth
from headadapt_cli.sim.person import Ellipsoid, head_parts

CAM = kinect_depth_camera()
IDENTITY = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


def pose_at(x, y, z):
    return np.array([x, y, z, 0.0, 0.0, 0.0, 1.0])


def empty_scene(**kw) -> Scene:
    return Scene(None, **kw)


def pixel_rays(cam):
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    return np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(u.shape)], -1)


def analytic_sphere_depth(cam, centre, r):
    """z-depth of the first ray-sphere hit (NaN if missed), in float64."""
    d = pixel_rays(cam)
    dc = d @ centre
    dd = np.sum(d * d, -1)
    disc = dc ** 2 - dd * (centre @ centre - r * r)
    with np.errstate(invalid="ignore"):
        t = (dc - np.sqrt(disc)) / dd
    return np.where(disc > 0, t, np.nan), disc / dd


def test_camera_intrinsics_scale_with_resolution():
    assert (CAM.fx, CAM.fy, CAM.cx, CAM.cy) == (575.8, 575.8, 319.5, 239.5)
    half = kinect_depth_camera(320, 240)
    assert half.fx == pytest.approx(287.9) and half.cx == pytest.approx(159.5)
    assert kinect_rgb_camera().fx == 525.0
    rays = CAM.rays()
    assert rays.shape == (480, 640, 3) and np.all(rays[..., 2] == 1.0)
    # a point on the ray of pixel (u, v) projects back to (u, v)
    uv = CAM.project(rays[123, 456] * 1.7)
    np.testing.assert_allclose(uv[0], [456, 123], atol=1e-4)


@given(st.floats(-0.5, 0.5), st.floats(-0.4, 0.4), st.floats(0.3, 5.0))
def test_project_backproject_round_trip(x, y, z):
    p = np.array([[x, y, z]])
    np.testing.assert_allclose(CAM.backproject(CAM.project(p), [z]), p, atol=1e-12)


def test_wall_depth_matches_ray_plane_exactly():
    n = np.array([0.25, -0.15, 1.0])
    n /= np.linalg.norm(n)
    frame = render_depth(CAM, empty_scene(wall_distance_m=1.6, wall_normal_cam=tuple(n)), IDENTITY,
                         noise=False)
    truth = 1.6 / (pixel_rays(CAM) @ n)
    np.testing.assert_allclose(frame.depth_m, truth, rtol=2e-6)
    assert np.all(frame.label == LABEL_SCENE)


def test_sphere_depth_and_label_match_ray_sphere_exactly():
    centre, r = np.array([0.12, -0.05, 1.1]), 0.09
    occ = Occluder("sphere", pose_at(*centre), (r, r, r))
    frame = render_depth(CAM, empty_scene(wall_distance_m=2.5, occluders=(occ,)), IDENTITY,
                         noise=False)
    truth, disc = analytic_sphere_depth(CAM, centre, r)
    clear = np.abs(disc) > 1e-5          # leave out rays within float rounding of the silhouette
    hit = np.isfinite(truth)
    assert hit.sum() > 3000
    np.testing.assert_allclose(frame.depth_m[hit & clear], truth[hit & clear], atol=2e-6)
    np.testing.assert_array_equal(frame.label[clear], np.where(hit, LABEL_OCCLUDER,
                                                                LABEL_SCENE)[clear])
    wall = ~hit & clear
    np.testing.assert_allclose(frame.depth_m[wall], 2.5, rtol=1e-6)


def test_other_resolution_renders_the_same_geometry():
    cam = kinect_depth_camera(320, 240)
    centre, r = np.array([0.0, 0.0, 1.0]), 0.1
    scene = empty_scene(wall_distance_m=2.0, occluders=(Occluder("sphere", pose_at(*centre),
                                                                 (r, r, r)),))
    frame = render_depth(cam, scene, IDENTITY, noise=False)
    assert frame.depth_m.shape == (240, 320)
    truth, _ = analytic_sphere_depth(cam, centre, r)
    both = np.isfinite(truth) & (frame.label == LABEL_OCCLUDER)
    np.testing.assert_allclose(frame.depth_m[both], truth[both], atol=2e-6)
    noisy = render_depth(cam, scene, IDENTITY, rng=np.random.default_rng(0))
    assert np.isnan(noisy.depth_m[:, -4:]).all()       # 8 invalid columns at 640 → 4 at 320


@pytest.mark.parametrize("z_m", [1.0, 2.0])
def test_noise_spread_of_a_flat_wall_matches_the_formula(z_m):
    scene = empty_scene(wall_distance_m=z_m)
    rng = np.random.default_rng(11)
    samples = np.stack([render_depth(CAM, scene, IDENTITY, rng=rng).depth_m[140:340, 170:470]
                        for _ in range(3)])
    assert np.isfinite(samples).mean() > 0.999
    sigma = kinect_axial_sigma_m(z_m, 0.0)
    assert np.nanstd(samples) == pytest.approx(sigma, rel=0.08)
    assert abs(np.nanmean(samples) - z_m) < 0.1 * sigma
    # every value lies on the 11-bit disparity grid
    np.testing.assert_allclose(quantize_depth(samples[0, :5, :5]), samples[0, :5, :5], rtol=1e-6)
    steps = np.diff(np.unique(samples))
    assert np.median(steps) == pytest.approx(quantization_step_m(z_m), rel=0.05)


def test_axial_sigma_formula_values():
    assert kinect_axial_sigma_m(1.0, 0.0) == pytest.approx(0.0012 + 0.0019 * 0.36)
    assert kinect_axial_sigma_m(2.0, 0.0) == pytest.approx(0.006064)
    th = np.deg2rad(60.0)
    expected = 0.0012 + 0.0019 * 0.36 + 0.0001 * th ** 2 / (np.pi / 2 - th) ** 2
    assert kinect_axial_sigma_m(1.0, th) == pytest.approx(expected)


def test_projector_shadow_lies_left_of_a_foreground_object_with_the_expected_width():
    centre, r, z_bg = np.array([0.0, 0.0, 1.0]), 0.1, 2.0
    scene = empty_scene(wall_distance_m=z_bg, occluders=(Occluder("sphere", pose_at(*centre),
                                                                  (r, r, r)),))
    frame = render_depth(CAM, scene, IDENTITY, rng=np.random.default_rng(4))
    widths_left, widths_right = [], []
    for row in range(225, 256, 5):
        fg = np.flatnonzero(frame.depth_exact_m[row] < 1.5)
        edge_l, edge_r = fg.min(), fg.max()
        z_edge = frame.depth_exact_m[row, edge_l]
        expected = CAM.fx * 0.075 * (1.0 / z_edge - 1.0 / z_bg)
        lost = np.isnan(frame.depth_m[row])
        # contiguous run of missing returns on the wall left of the silhouette
        run = 0
        while lost[edge_l - 1 - run] or lost[edge_l - 2 - run]:
            run += 1
        widths_left.append(run - expected)
        run = 0
        while lost[edge_r + 1 + run]:
            run += 1
        widths_right.append(run)
    assert abs(np.mean(widths_left)) < 3.0
    assert np.max(widths_right) <= 4          # only edge drop-outs on the right side


def test_out_of_range_and_invalid_columns_return_nothing():
    rng = np.random.default_rng(2)
    for z in (0.40, 4.3):
        assert np.isnan(render_depth(CAM, empty_scene(wall_distance_m=z), IDENTITY,
                                     rng=rng).depth_m).all()
    ok = render_depth(CAM, empty_scene(wall_distance_m=3.6), IDENTITY, rng=rng).depth_m
    assert np.isnan(ok[:, -8:]).all()
    assert np.isfinite(ok[:, :-8]).mean() > 0.999
    left = KinectNoise(invalid_side="left")
    ok = render_depth(CAM, empty_scene(wall_distance_m=3.6), IDENTITY, rng=rng,
                      kinect=left).depth_m
    assert np.isnan(ok[:, :8]).all() and np.isfinite(ok[:, -8:]).all()


def test_grazing_surfaces_lose_their_returns():
    # a wall seen at ~80° everywhere in the central image: almost nothing comes back
    n = np.array([np.sin(np.deg2rad(80.0)), 0.0, np.cos(np.deg2rad(80.0))])
    frame = render_depth(CAM, empty_scene(wall_distance_m=0.4, wall_normal_cam=tuple(n)),
                         IDENTITY, rng=np.random.default_rng(1))
    centre = frame.depth_exact_m[200:280, 280:360]
    assert np.all((centre > 0.45) & (centre < 4.0))
    assert np.isnan(frame.depth_m[200:280, 280:360]).mean() > 0.95


def test_same_seed_same_arrays_and_another_seed_differs():
    subject = subject_shapes(1, 5)[0]
    scene = Scene.facing(subject, (0.0, 0.0, 1.0))
    T = scene.head_pose(0.4, 0.2, -0.1)
    a = render_depth(CAM, scene, T, rng=np.random.default_rng(9))
    b = render_depth(CAM, scene, T, rng=np.random.default_rng(9))
    c = render_depth(CAM, scene, T, rng=np.random.default_rng(10))
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    np.testing.assert_array_equal(a.label, b.label)
    assert not np.array_equal(a.depth_m, c.depth_m, equal_nan=True)
    np.testing.assert_array_equal(render_rgb(CAM, scene, T), render_rgb(CAM, scene, T))


def test_subject_shapes_are_deterministic_prefixes_and_varied():
    a, b = subject_shapes(6, 3), subject_shapes(3, 3)
    assert a[:3] == b
    assert len({s.head_scale for s in a}) == 6
    assert subject_shapes(2, 4)[0] != a[0]


def _implicit(e: Ellipsoid, p_head):
    """|S⁻¹Rᵀ(p − c)|: 1 on the surface, < 1 inside."""
    return np.linalg.norm(((p_head - e.centre_m) @ e.R) / e.axes_m, axis=-1)


def test_labels_agree_with_the_geometry_of_the_person():
    subject = SubjectShape(hair_style="none")
    scene = Scene.facing(subject, (0.03, -0.02, 0.9))
    T = scene.head_pose(0.5, -0.2, 0.15)
    frame = render_depth(CAM, scene, T, noise=False)
    v, u = np.mgrid[0:CAM.height, 0:CAM.width]
    p_cam = CAM.backproject(np.stack([u.ravel(), v.ravel()], -1), frame.depth_exact_m.ravel())
    T_head_cam = pose_inv(T)
    p_head = quat_rotate(T_head_cam[3:], p_cam) + T_head_cam[:3]
    inside = np.min([_implicit(e, p_head) for e in head_parts(subject).values()], axis=0)
    label = frame.label.ravel()
    assert (label == LABEL_HEAD).sum() > 2000 and (label == LABEL_BODY).sum() > 5000
    # head pixels lie on a head primitive; no other pixel does (the neck joins just below)
    assert np.all(inside[label == LABEL_HEAD] < 1.0 + 1e-4)
    others = (label != LABEL_HEAD) & np.isfinite(inside)
    assert np.all(inside[others] > 1.0 - 1e-4)
    assert np.all(np.linalg.norm(p_head[label == LABEL_HEAD], axis=-1) < 0.2)
    wall = label == LABEL_SCENE
    assert np.all(frame.depth_exact_m.ravel()[wall] > 0.9)


def test_nose_points_along_head_x_and_left_is_head_y():
    subject = subject_shapes(1, 21)[0]
    scene = Scene.facing(subject, (0.0, 0.0, 0.9))
    for yaw, pitch in [(0.0, 0.0), (0.5, 0.0), (-0.5, 0.2), (0.2, 0.4)]:
        T = scene.head_pose(yaw, pitch, 0.0)
        frame = render_depth(CAM, scene, T, noise=False)
        nose_cam = quat_rotate(T[3:], subject.nose_tip_head_m) + T[:3]
        uv_nose = CAM.project(nose_cam)[0]
        uv_centre = CAM.project(T[:3])[0]
        u, v = np.rint(uv_nose).astype(int)
        # the surface seen at the nose tip's pixel is the nose tip, well before the head centre
        assert frame.label[v, u] == LABEL_HEAD
        assert abs(frame.depth_exact_m[v, u] - nose_cam[2]) < 0.006
        assert frame.depth_exact_m[v, u] < T[2] - 0.08
        if yaw == 0.0 and pitch == 0.0:    # facing the camera, the nose tip is the nearest point
            head = np.where(frame.label == LABEL_HEAD, frame.depth_exact_m, np.inf)
            vm, um = np.unravel_index(np.argmin(head), head.shape)
            assert np.hypot(um - uv_nose[0], vm - uv_nose[1]) < 3.0
        if yaw >= 0.5:    # turned to the person's left = the image's right when facing the camera
            assert uv_nose[0] > uv_centre[0] + 20
        if yaw <= -0.5:
            assert uv_nose[0] < uv_centre[0] - 20
        if pitch > 0.3:   # looking down: the nose goes down in the image
            assert uv_nose[1] > uv_centre[1] + 5
    # the left eye (+y of the head) appears right of the right eye when facing the camera
    T = scene.head_pose()
    left = CAM.project(quat_rotate(T[3:], subject.eye_head_m("left")) + T[:3])[0]
    right = CAM.project(quat_rotate(T[3:], subject.eye_head_m("right")) + T[:3])[0]
    assert left[0] > right[0] + 20


def test_landmarks_sit_on_the_face():
    for s in [SubjectShape()] + subject_shapes(5, 8):
        eyes, mouth, nose = s.eyes_centre_head_m, s.mouth_head_m, s.nose_tip_head_m
        assert 0.07 < eyes[0] < 0.11 and abs(eyes[1]) < 1e-12
        assert mouth[2] < nose[2] < eyes[2] and nose[0] > max(eyes[0], mouth[0])
        np.testing.assert_allclose(s.face_centre_head_m, 0.5 * (eyes + mouth))
        assert np.linalg.norm(s.eye_head_m("left") - s.eye_head_m("right")) > 0.05


def test_head_turns_on_the_neck_about_the_pivot():
    s = SubjectShape()
    for angles in [(0.0, 0.0, 0.0), (1.3, 0.0, 0.0), (0.0, 1.0, 0.0), (0.3, -0.8, 0.5)]:
        T = s.T_torso_head(*angles)
        pivot = quat_rotate(T[3:], s.neck_pivot_head_m) + T[:3]
        np.testing.assert_allclose(pivot, s.neck_pivot_torso_m, atol=1e-12)
    scene = Scene.facing(s, (0.1, -0.1, 1.2))
    np.testing.assert_allclose(scene.head_pose()[:3], [0.1, -0.1, 1.2], atol=1e-12)


def test_dark_hair_drops_returns():
    base = SubjectShape(hair_style="short", hair_thickness_m=0.02, hairline_m=0.012)
    lost = {}
    for p in (0.0, 0.9):
        scene = Scene.facing(SubjectShape(**{**base.__dict__, "hair_dropout": p}),
                             (0.0, 0.0, 1.0))
        T = scene.head_pose(0.0, 0.5, 0.0)          # looking down: the hair faces the camera
        f = render_depth(CAM, scene, T, rng=np.random.default_rng(3))
        lost[p] = np.isnan(f.depth_m[f.label == LABEL_HEAD]).mean()
    assert lost[0.0] < 0.25
    assert lost[0.9] - lost[0.0] > 0.3


def test_occluder_in_front_of_the_face_covers_part_of_it():
    rng = np.random.default_rng(6)
    subject = subject_shapes(1, 1)[0]
    scene = Scene.facing(subject, (0.0, 0.0, 1.0))
    T = scene.head_pose(0.2, 0.1, 0.0)
    bare = render_depth(CAM, scene, T, noise=False)
    for kind in ("hand", "sphere", "box"):
        occ = random_occluder(rng, subject, T, kind)
        f = render_depth(CAM, scene.with_occluders((occ,)), T, noise=False)
        covered = (bare.label == LABEL_HEAD) & (f.label == LABEL_OCCLUDER)
        assert covered.sum() > 50
        assert (f.label == LABEL_HEAD).sum() > 0.2 * (bare.label == LABEL_HEAD).sum()
        assert np.all(f.depth_exact_m[covered] < bare.depth_exact_m[covered])


def test_scene_in_another_camera_frame_renders_the_same_surfaces():
    subject = SubjectShape()
    occ = Occluder("box", pose_at(0.15, 0.1, 0.8), (0.03, 0.05, 0.02))
    scene = Scene.facing(subject, (0.0, 0.0, 1.0), occluders=(occ,))
    T = scene.head_pose(0.3, 0.0, 0.0)
    # the camera turned half a turn about its optical axis sees the image upside down
    T_new_cam = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    a = render_depth(CAM, scene, T, noise=False)
    b = render_depth(CAM, scene.transformed(T_new_cam), pose_mul(T_new_cam, T), noise=False)
    np.testing.assert_allclose(b.depth_exact_m, a.depth_exact_m[::-1, ::-1], atol=2e-5)
    assert np.mean(b.label == a.label[::-1, ::-1]) > 0.999
    # a tilted wall seen from 10 cm further back
    n = np.array([0.0, 0.3, 1.0]) / np.hypot(0.3, 1.0)
    wall = empty_scene(wall_distance_m=1.5, wall_normal_cam=tuple(n))
    moved = wall.transformed(pose_at(0.0, 0.0, 0.1))
    assert moved.wall_distance_m == pytest.approx(1.5 + 0.1 * n[2])
    c = render_depth(CAM, moved, IDENTITY, noise=False)
    np.testing.assert_allclose(c.depth_exact_m, moved.wall_distance_m / (pixel_rays(CAM) @ n),
                               rtol=2e-6)


def test_rgb_image_is_bgr8_and_shows_skin_on_the_face():
    subject = SubjectShape()
    scene = Scene.facing(subject, (0.0, 0.0, 1.0))
    T = scene.head_pose()
    img = render_rgb(kinect_rgb_camera(), scene, T)
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    cheek = quat_rotate(T[3:], [0.09, 0.04, -0.03]) + T[:3]
    u, v = np.rint(kinect_rgb_camera().project(cheek)[0]).astype(int)
    b, g, r = img[v, u].astype(int)
    assert r > g > b                                  # skin: BGR ordered like the subject's
    assert np.all(np.abs(img[5, 5].astype(int) - scene.wall_bgr) < 90)


def test_millimetre_conversion_round_trips():
    z = np.array([[0.5, np.nan, 1.2344, 70.0], [0.0004, -1.0, 3.9996, 2.0]], np.float32)
    mm = depth_to_mm(z)
    assert mm.dtype == np.uint16
    np.testing.assert_array_equal(mm, [[500, 0, 1234, 0], [0, 0, 4000, 2000]])
    back = mm_to_depth(mm)
    assert back.dtype == np.float32
    np.testing.assert_array_equal(np.isnan(back), mm == 0)
    ok = mm > 0
    assert np.all(np.abs(back[ok] - z[ok]) <= 0.0005 + 1e-6)
    with pytest.raises(ValueError):
        mm_to_depth(np.zeros(3, np.float32))


@settings(max_examples=15, deadline=None)
@given(st.floats(-0.15, 0.15), st.floats(-0.1, 0.1), st.floats(0.6, 2.0), st.floats(0.03, 0.12))
def test_sphere_anywhere_renders_exactly_at_low_resolution(x, y, z, r):
    cam = kinect_depth_camera(160, 120)
    centre = np.array([x, y, z])
    frame = render_depth(cam, empty_scene(wall_distance_m=3.0,
                                          occluders=(Occluder("sphere", pose_at(*centre),
                                                              (r, r, r)),)),
                         IDENTITY, noise=False)
    truth, disc = analytic_sphere_depth(cam, centre, r)
    clear = np.abs(disc) > 1e-5
    hit = np.isfinite(truth) & clear
    np.testing.assert_allclose(frame.depth_m[hit], truth[hit], atol=5e-6)
    assert np.all(frame.label[hit] == LABEL_OCCLUDER)
    assert np.all(frame.label[~np.isfinite(truth) & clear] == LABEL_SCENE)


def test_incidence_cosines_match_sphere_and_plane_normals():
    from headadapt_cli.sim.person import scene_primitives
    from headadapt_cli.sim.render import cast_primitives

    centre, r = np.array([-0.1, 0.05, 1.2]), 0.15
    n = np.array([0.2, 0.1, 1.0]) / np.linalg.norm([0.2, 0.1, 1.0])
    scene = empty_scene(wall_distance_m=2.2, wall_normal_cam=tuple(n),
                        occluders=(Occluder("sphere", pose_at(*centre), (r, r, r)),))
    z, pid, cos = cast_primitives(CAM, scene_primitives(scene, IDENTITY))
    d = pixel_rays(CAM)
    p = d * z[..., None]
    unit = d / np.linalg.norm(d, axis=-1, keepdims=True)
    on_sphere = pid == 1
    expected = np.abs(np.sum((p - centre) / r * unit, -1))
    np.testing.assert_allclose(cos[on_sphere], expected[on_sphere], atol=2e-3)
    np.testing.assert_allclose(cos[pid == 2], np.abs(unit @ n)[pid == 2], atol=1e-5)
    # a box turned 30° about the camera's y axis: two faces, each with its own normal
    q = np.array([0.0, np.sin(np.pi / 12), 0.0, np.cos(np.pi / 12)])
    box = Occluder("box", np.concatenate([[0.0, 0.0, 1.0], q]), (0.1, 0.08, 0.1))
    z, pid, cos = cast_primitives(CAM, scene_primitives(empty_scene(occluders=(box,)), IDENTITY))
    faces = np.array([[np.cos(np.pi / 6), 0.0, -np.sin(np.pi / 6)],
                      [np.sin(np.pi / 6), 0.0, np.cos(np.pi / 6)]])
    expected = np.abs(unit @ faces.T)               # (H, W, 2)
    hit = pid == 1
    err = np.min(np.abs(cos[hit][:, None] - expected[hit]), axis=1)
    assert np.all(err < 1e-5)
    assert np.ptp(cos[hit]) > 0.3                   # both faces are seen


def test_eye_and_mouth_landmarks_are_the_visible_surface():
    for subject in [SubjectShape()] + subject_shapes(4, 30):
        scene = Scene.facing(subject, (0.0, 0.0, 0.8))
        T = scene.head_pose(0.1, 0.05, 0.0)
        frame = render_depth(CAM, scene, T, noise=False)
        for point in (subject.eye_head_m("left"), subject.eye_head_m("right"),
                      subject.mouth_head_m, subject.nose_tip_head_m):
            p = quat_rotate(T[3:], point) + T[:3]
            u, v = np.rint(CAM.project(p)[0]).astype(int)
            assert frame.label[v, u] == LABEL_HEAD
            assert abs(frame.depth_exact_m[v, u] - p[2]) < 0.004
