"""Property tests of the SE(3) helpers."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from headadapt_cli import geometry as g

finite = st.floats(-2.0, 2.0, allow_nan=False)
quat = st.tuples(finite, finite, finite, finite).filter(
    lambda q: np.linalg.norm(q) > 0.1).map(lambda q: np.asarray(q) / np.linalg.norm(q))
pose = st.tuples(st.tuples(finite, finite, finite), quat).map(
    lambda pq: np.concatenate([pq[0], pq[1]]))


@given(pose, pose)
def test_pose_mul_matches_matrices(a, b):
    M = g.pose_to_matrix(a) @ g.pose_to_matrix(b)
    np.testing.assert_allclose(g.pose_to_matrix(g.pose_mul(a, b)), M, atol=1e-9)


@given(pose)
def test_pose_inverse_cancels(a):
    ident = g.pose_mul(g.pose_inv(a), a)
    np.testing.assert_allclose(ident[:3], 0.0, atol=1e-9)
    assert g.quat_angle(ident[3:]) < 1e-6


@given(quat, quat, st.floats(0.0, 1.0))
def test_slerp_stays_on_geodesic(q0, q1, t):
    q = g.quat_slerp(q0, q1, t)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-9
    total = g.rotation_distance(q0, q1)
    np.testing.assert_allclose(g.rotation_distance(q0, q), t * total, atol=1e-6)
    np.testing.assert_allclose(g.rotation_distance(q, q1), (1 - t) * total, atol=1e-6)


@given(pose, st.integers(1, 40), st.floats(0.05, 1.0))
@settings(max_examples=50)
def test_ema_of_constant_track_is_that_track(p, n, alpha):
    t = np.arange(n) * 0.05
    T = np.repeat(p[None], n, axis=0)
    out = g.ema_filter(t, T, alpha, max_gap_s=0.5)
    np.testing.assert_allclose(out[:, :3], T[:, :3], atol=1e-9)
    assert np.all(g.rotation_distance(out[:, 3:], T[:, 3:]) < 1e-6)


def test_ema_restarts_after_gap_and_skips_missing():
    t = np.array([0.0, 0.05, 0.1, 2.0])
    T = np.zeros((4, 7))
    T[:, 6] = 1.0
    T[:, 0] = [0.0, 1.0, np.nan, 5.0]
    T[2] = np.nan
    out = g.ema_filter(t, T, 0.2, max_gap_s=0.5)
    assert out[1, 0] == 0.2
    assert np.isnan(out[2]).all()
    assert out[3, 0] == 5.0  # restarted, not smoothed across the 1.9 s gap


def test_normalize_poses_marks_zero_quaternion_missing():
    T = np.array([[0, 0, 0, 0, 0, 0, 2.0], [0, 0, 0, 0, 0, 0, 0.0], [np.nan] * 7])
    out, non_unit = g.normalize_poses(T)
    assert non_unit == 1
    np.testing.assert_allclose(out[0, 3:], [0, 0, 0, 1])
    assert np.isnan(out[1]).all() and np.isnan(out[2]).all()


@given(pose, st.tuples(finite, finite, finite))
def test_transform_point_is_the_pose_applied_to_a_point(a, p):
    M = g.pose_to_matrix(a)
    np.testing.assert_allclose(g.transform_point(a, p), M[:3, :3] @ np.asarray(p) + M[:3, 3],
                               atol=1e-9)
