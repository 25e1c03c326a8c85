"""Widened training frames: other head shapes, depth cameras, cups and head-sized objects."""

from dataclasses import replace

import numpy as np
import pytest

from headadapt_cli.headpose.shape import grid_points
from headadapt_cli.headpose.simshape import TRUNCATION_M, head_distance
from headadapt_cli.headpose.trainset import FrameSpec, render_frames
from headadapt_cli.headpose.widen import (
    HeadExtras,
    Widening,
    random_extras,
    stereo_depth,
    tof_depth,
    widen_subject,
    widened_head_distance,
)
from headadapt_cli.sim.kinect import apply_kinect_noise, kinect_depth_camera
from headadapt_cli.sim.person import LABEL_HEAD, subject_shapes

SEED = 5150


@pytest.fixture(scope="module")
def camera():
    return kinect_depth_camera(320, 240)


def _wall_spread_mm(camera, noise, z_m: float) -> float:
    """Spread [mm] of a frontal wall's depth at ``z_m`` through ``noise`` (a plane is flat:
    every deviation is noise), over the centre of the image."""
    z = np.full((240, 320), np.float32(z_m))
    cos = np.ones_like(z)
    d, _ = noise(camera, z, cos, None, np.random.default_rng(SEED))
    c = d[70:170, 110:210]
    return 1000.0 * float(np.nanstd(c))


def test_stereo_noise_grows_with_the_square_of_depth_and_tof_stays_flat(camera):
    kinect = lambda *a: apply_kinect_noise(*a)  # noqa: E731
    s1, s2 = _wall_spread_mm(camera, stereo_depth, 1.0), _wall_spread_mm(camera, stereo_depth, 2.0)
    assert 1.0 < s1 < 8.0                      # D4xx at 1 m: a few millimetres
    assert 2.5 < s2 / s1 < 6.0                 # ~ z²: four times at twice the depth
    t1, t2 = _wall_spread_mm(camera, tof_depth, 1.0), _wall_spread_mm(camera, tof_depth, 2.0)
    assert 0.8 < t1 < 3.0 and t2 < 5.0         # time of flight: about 2 mm, slowly growing
    k1 = _wall_spread_mm(camera, kinect, 1.0)
    assert t1 < k1 + 1.0


def test_tof_has_no_shadow_band_and_stereo_loses_returns_at_edges(camera):
    z = np.full((240, 320), np.float32(2.0))
    z[90:150, 130:190] = 1.0                   # a box in front of a wall
    cos = np.ones_like(z)
    tof, _ = tof_depth(camera, z, cos, None, np.random.default_rng(1))
    st, _ = stereo_depth(camera, z, cos, None, np.random.default_rng(1))
    # the wall just left of the box: the occlusion band of a 5 cm baseline is
    # fx·B·(1/1 m − 1/2 m) = 7 px wide at 320x240
    left = (slice(93, 147), slice(124, 129))
    assert np.isfinite(tof[left]).mean() > 0.9
    assert np.isfinite(st[left]).mean() < 0.2
    assert np.isfinite(st[93:147, 95:115]).mean() > 0.8
    # flying pixels: between the two surfaces, on the box's border
    border = tof[85:155, 127:133]
    mid = (border > 1.05) & (border < 1.95)
    assert mid.sum() >= 5


def test_widened_head_distance_moves_the_surface_by_the_displacement():
    s = replace(subject_shapes(1, SEED)[0], head_scale=1.0)
    P, _ = grid_points(0.008)
    own = head_distance(s, P, clip=False)
    rng = np.random.default_rng(3)
    extras = random_extras(rng, s, Widening(hair_volume_prob=0.0, beard_prob=0.0,
                                            glasses_prob=0.0))
    assert extras.prims == ()
    wide = widened_head_distance(own, extras, P)
    band = np.abs(own) < 0.008
    disp = extras.displacement_m(P[band])
    assert np.abs(disp).max() > 0.002          # the field does move the surface
    np.testing.assert_allclose(wide[band], own[band] - disp, atol=1e-12)
    none = HeadExtras((), np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    np.testing.assert_allclose(widened_head_distance(own, none, P)[band], own[band])
    # a beard and glasses only add to the head: the distance never grows
    full = random_extras(np.random.default_rng(4), s, Widening(beard_prob=1.0, glasses_prob=1.0))
    assert len(full.prims) >= 4
    still = replace(full, amp_m=np.zeros_like(full.amp_m))
    grown = widened_head_distance(own, still, P)
    finite = np.isfinite(own)
    assert np.all(grown[finite] <= own[finite] + 1e-12)
    assert np.count_nonzero(grown[finite] < own[finite] - 0.003) > 20


def test_a_cap_and_long_hair_add_to_the_head_above_the_brow_and_behind_the_neck():
    """A cap (a dome over the crown, a brim) and long hair only add to the head: in front of
    the eyes only above them (the brim), below the eyes only behind the head (the hair)."""
    s = replace(subject_shapes(1, SEED)[0], head_scale=1.0)
    P, _ = grid_points(0.006)
    own = head_distance(s, P, clip=False)
    extras = random_extras(np.random.default_rng(6), s,
                           Widening(hair_volume_prob=0.0, beard_prob=0.0, glasses_prob=0.0,
                                    long_hair_prob=1.0, cap_prob=1.0, bump_m=0.0))
    assert len(extras.prims) == 3
    wide = widened_head_distance(own, extras, P)
    finite = np.isfinite(own)
    assert np.all(wide[finite] <= own[finite] + 1e-12)
    added = P[finite & (wide < own - 0.004) & (wide < 0.0)]
    eye = s.eyes_centre_head_m
    front, low = added[:, 0] > eye[0], added[:, 2] < eye[2] - 0.05
    crown = added[:, 2] > eye[2] + 0.06
    assert front.sum() > 10 and np.all(added[front, 2] > eye[2] + 0.02)
    assert low.sum() > 50 and np.all(added[low, 0] < 0.0)
    assert crown.sum() > 50


def test_widened_subjects_span_the_scale_range():
    base = subject_shapes(1, SEED)[0]
    w = Widening()
    scales = [widen_subject(np.random.default_rng([SEED, i]), base, w).head_scale
              for i in range(200)]
    assert min(scales) < 0.87 and max(scales) > 1.13
    assert all(w.scale_range[0] <= k <= w.scale_range[1] for k in scales)


@pytest.fixture(scope="module")
def frame_sets():
    n = 4
    plain = FrameSpec(n, SEED, n_subjects=n, width=320, height=240, empty_fraction=1 / 4)
    wide = replace(plain, widening=Widening(fraction=0.5))
    return list(render_frames(plain)), list(render_frames(wide))


def test_frames_not_widened_are_the_plain_sets_frames(frame_sets):
    plain, wide = frame_sets
    draws = [np.random.default_rng([SEED, i, 7]).random() < 0.5 for i in range(len(plain))]
    assert any(draws) and not all(draws)
    for p, w, widened in zip(plain, wide, draws, strict=True):
        assert (p.T_cam_head is None) == (w.T_cam_head is None)
        if not widened:
            np.testing.assert_array_equal(p.depth_m, w.depth_m)
            np.testing.assert_array_equal(p.label, w.label)
        else:
            assert not np.array_equal(np.isfinite(p.depth_m), np.isfinite(w.depth_m))
        if w.T_cam_head is not None:
            assert np.count_nonzero(w.label == LABEL_HEAD) > 300
        else:
            assert np.count_nonzero(w.label == LABEL_HEAD) == 0
    assert TRUNCATION_M > 0


def test_widened_training_keeps_the_simulators_own_shape_model():
    """A small model trained end to end on widened frames: its shape model is the one over the
    simulator's own subjects, as ``TrainingConfig.shape_widening`` says, unless that is given."""
    from headadapt_cli.headpose.simshape import simulator_shape_model
    from headadapt_cli.headpose.train import TrainParams
    from headadapt_cli.headpose.training import TrainingConfig, train_model

    config = TrainingConfig(n_frames=10, n_subjects=4, seed=SEED, widening=Widening(fraction=1.0),
                            forest=TrainParams(n_trees=1, max_depth=6, n_features=20),
                            shape_subjects=3, shape_modes=2, n_val_frames=1,
                            val_empty_fraction=0.0)
    own = simulator_shape_model(3, SEED, 2)
    model = train_model(config, "test")
    np.testing.assert_array_equal(model.shape.fields,
                                  own.fields.astype(np.float16).astype(np.float32))
    assert "widened" not in model.training["shape_model"]
    assert model.training["config"]["widening"]["fraction"] == 1.0
    assert model.training["config"]["shape_widening"] is None
    wide = train_model(replace(config, shape_widening=Widening(fraction=1.0)), "test")
    assert "widened" in wide.training["shape_model"]
    assert np.abs(wide.shape.fields - model.shape.fields).max() > 0.003
