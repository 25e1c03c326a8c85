"""The head shape model (distance fields, PCA modes, sampling) and the fit of depth points to it."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headadapt_cli.geometry import matrix_to_quat, quat_to_matrix
from headadapt_cli.headpose.frames import matrix_from_ypr, rotvec_to_matrix
from headadapt_cli.headpose.refine import RefineParams, fit_from, refine_head
from headadapt_cli.headpose.shape import grid_points
from headadapt_cli.headpose.simshape import TRUNCATION_M, head_distance, simulator_shape_model
from headadapt_cli.headpose.validate import pose_errors
from headadapt_cli.sim.person import SubjectShape, head_parts, subject_shapes


@pytest.fixture(scope="module")
def small_model():
    """A coarse model (8 mm voxels) of 40 subjects, 6 modes: quick to build."""
    return simulator_shape_model(n_subjects=40, seed=5, n_modes=6, voxel_m=0.008)


@pytest.fixture(scope="module")
def shipped_shape():
    from headadapt_cli.headpose import load_model

    return load_model().shape


def test_distance_is_zero_on_the_surface_and_signed():
    s = SubjectShape()
    parts = head_parts(s)
    cranium = parts["cranium"]
    top = cranium.centre_m + cranium.R @ np.array([0.0, 0.0, cranium.axes_m[2]])
    pts = np.array([top, s.eye_head_m("left"), [0.0, 0.0, 0.0], [0.0, 0.0, 0.6]])
    d = head_distance(replace(s, hair_style="none"), pts)
    assert abs(d[0]) < 1e-6 and abs(d[1]) < 1e-3        # on the cranium; at an eye
    assert d[2] == -TRUNCATION_M and d[3] == TRUNCATION_M  # deep inside; far outside (clipped)


def test_modes_explain_new_subjects_better_than_the_mean(small_model):
    P, _ = grid_points(small_model.voxel_m)
    mean = small_model.fields[..., 0].ravel().astype(float)
    B = small_model.fields[..., 1:].reshape(-1, small_model.n_modes).astype(float)
    # the modes are orthogonal and scaled by their spread: decreasing norms
    G = B.T @ B
    assert np.allclose(G - np.diag(np.diag(G)), 0.0, atol=1e-6 * G.max())
    assert np.all(np.diff(np.diag(G)) <= 1e-12)
    errs = []
    for s in subject_shapes(5, 777):                     # subjects the model never saw
        x = head_distance(replace(s, head_scale=1.0), P).ravel() - mean
        beta, *_ = np.linalg.lstsq(B, x, rcond=None)
        errs.append(np.linalg.norm(x - B @ beta) / np.linalg.norm(x))
    assert max(errs) < 0.5 and np.mean(errs) < 0.4, errs


@settings(max_examples=30)
@given(st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3),
       st.lists(st.floats(-2.0, 2.0), min_size=6, max_size=6))
def test_trilinear_gradient_matches_finite_differences(small_model, q, beta):
    q = np.array([q])
    coef = np.array([[1.0] + beta])
    D, g, V, ok = small_model.sample_trilinear(q, coef, 7)
    assert np.isclose(D[0], V[0] @ coef[0])
    h = 1e-6
    fd = [(small_model.sample_trilinear(q + h * e, coef, 7)[0][0]
           - small_model.sample_trilinear(q - h * e, coef, 7)[0][0]) / (2 * h)
          for e in np.eye(3)]
    cell = np.abs(((q[0] - small_model.origin_m) / small_model.voxel_m + 1e-9) % 1.0)
    if np.all((cell > 1e-4) & (cell < 1 - 1e-4)):       # not on a cell face (kinks there)
        np.testing.assert_allclose(g[0], fd, atol=1e-6)


def test_nearest_sampling_agrees_near_the_surface(shipped_shape):
    P, _ = grid_points(shipped_shape.voxel_m)
    mean = shipped_shape.fields[..., 0]
    band = np.abs(mean) < 0.004
    rng = np.random.default_rng(0)
    q = P[band][rng.choice(band.sum(), 500, replace=False)]
    q = q + rng.uniform(-0.5, 0.5, q.shape) * shipped_shape.voxel_m
    coef = np.ones((len(q), 1))
    a = shipped_shape.sample_nearest(q, coef, 1)
    b = shipped_shape.sample_trilinear(q, coef, 1)
    assert np.median(np.abs(a[0] - b[0])) < 2e-4 and np.percentile(np.abs(a[0] - b[0]), 95) < 6e-4


@pytest.fixture(scope="module")
def mean_surface(shipped_shape):
    """Head-frame points of the mean head surface (|D| < 1 mm) and their outward normals."""
    P, _ = grid_points(shipped_shape.voxel_m / 2)
    q = P.reshape(-1, 3)
    D, g, _, _ = shipped_shape.sample_trilinear(q, np.ones((len(q), 1)), 1)
    on = np.abs(D) < 0.001
    return q[on], g[on]


def _visible(surface, T_cam_head, n=400, seed=0):
    """Up to ``n`` of the surface points that face the camera, in the camera frame."""
    q, g = surface
    R, t = quat_to_matrix(T_cam_head[3:]), T_cam_head[:3]
    p = q @ R.T + t
    p = p[((g @ R.T) * p).sum(1) < 0]
    return p[np.random.default_rng(seed).choice(len(p), min(n, len(p)), replace=False)]


@settings(max_examples=15)
@given(st.floats(-60, 60), st.floats(-40, 40), st.floats(-25, 25),
       st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
def test_fit_recovers_a_perturbed_pose_of_the_mean_head(shipped_shape, mean_surface, yaw, pitch,
                                                         roll, turn):
    R = matrix_from_ypr(*np.radians([yaw, pitch, roll]))
    T = np.concatenate([[0.05, -0.02, 1.0], matrix_to_quat(R)])
    p = _visible(mean_surface, T)
    R0 = R @ rotvec_to_matrix(np.radians(12.0) * np.array(turn) / max(np.linalg.norm(turn), 1))
    fit = fit_from(shipped_shape, p, R0[None], (T[:3] + [0.01, 0.0, -0.01])[None], np.ones(1),
                   4, 12, RefineParams())
    got = np.concatenate([fit.t[0], matrix_to_quat(fit.R[0])])
    err = pose_errors(got, T)
    assert err.geodesic_deg[0] < 1.0 and err.centre_mm[0] < 2.0
    assert abs(fit.s[0] - 1.0) < 0.02 and fit.rms[0] < 1e-3      # the points lie within 1 mm


def test_refinement_finds_profile_views_far_from_the_start(shipped_shape, mean_surface):
    """Starts 50° off in yaw (a mis-voted profile view): the spread of starts finds the head."""
    for yaw in (-65.0, 65.0):
        R = matrix_from_ypr(*np.radians([yaw, 10.0, -5.0]))
        T = np.concatenate([[-0.1, 0.05, 1.2], matrix_to_quat(R)])
        p = _visible(mean_surface, T, seed=1)
        R_bad = matrix_from_ypr(*np.radians([yaw - np.sign(yaw) * 50.0, 0.0, 0.0]))
        res = refine_head(shipped_shape, p, R_bad, T[:3] + [0.0, 0.01, 0.015])
        err = pose_errors(res.T_cam_head, T)
        assert err.geodesic_deg[0] < 2.0, (yaw, err.geodesic_deg)
