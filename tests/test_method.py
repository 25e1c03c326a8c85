"""Property tests of METHOD.md's invariants: transfer, TF, blend, selection."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from headadapt_cli import geometry as g
from headadapt_cli.index import select
from headadapt_cli.transfer import adapt_waypoint, blend, rigid_transfer, translation_factor

coord = st.floats(-1.5, 1.5, allow_nan=False)
quat = st.tuples(coord, coord, coord, coord).filter(
    lambda q: np.linalg.norm(q) > 0.2).map(lambda q: np.asarray(q) / np.linalg.norm(q))
pose = st.tuples(st.tuples(coord, coord, coord), quat).map(
    lambda pq: np.concatenate([pq[0], pq[1]]))


def assert_pose_close(a, b, pos=1e-9, rot=1e-6):
    dp, dr = g.pose_distance(a, b)
    assert dp < pos and dr < rot, (dp, dr)


@given(pose, pose, pose)
def test_rigid_transfer_keeps_head_relative_pose(ee, head, head_new):
    T = rigid_transfer(ee, head, head_new)
    assert_pose_close(g.pose_mul(g.pose_inv(head_new), T), g.pose_mul(g.pose_inv(head), ee))


@given(pose, pose, pose)
def test_rigid_transfer_matches_method_equations(ee, head, head_new):
    # p' = p(h') + R_Δ (p(e) − p(h)),  R' = R_Δ R(e),  R_Δ = R(h') R(h)ᵀ
    R = lambda T: g.quat_to_matrix(T[3:])  # noqa: E731
    R_delta = R(head_new) @ R(head).T
    p = head_new[:3] + R_delta @ (ee[:3] - head[:3])
    T = rigid_transfer(ee, head, head_new)
    np.testing.assert_allclose(T[:3], p, atol=1e-9)
    np.testing.assert_allclose(R(T), R_delta @ R(ee), atol=1e-9)


@given(pose, pose, pose)
def test_tf_zero_gives_demo_and_one_gives_rigid(ee, head, head_new):
    T_rigid = rigid_transfer(ee, head, head_new)
    assert_pose_close(blend(ee, T_rigid, np.float64(0.0)), ee)
    assert_pose_close(blend(ee, T_rigid, np.float64(1.0)), T_rigid)


@given(pose, pose, st.floats(-50, 50), st.floats(0.1, 1.0))
def test_unchanged_head_gives_demo(ee, head, slope, midpoint):
    target, tf, _ = adapt_waypoint(ee, head, head, slope, midpoint, np.zeros(3), np.zeros(3))
    assert_pose_close(target, ee)
    assert 0.0 <= tf <= 1.0


@given(st.floats(0.0, 3.0), st.floats(0.0, 3.0), st.floats(1.0, 100.0), st.floats(0.05, 1.5))
def test_translation_factor_is_logistic_and_decreasing(d1, d2, k, mid):
    tf1, tf2 = translation_factor(d1, k, mid), translation_factor(d2, k, mid)
    assert 0.0 <= tf1 <= 1.0
    if d1 < d2:
        assert tf1 >= tf2
    np.testing.assert_allclose(translation_factor(mid, k, mid), 0.5)


@given(st.lists(pose, min_size=1, max_size=12), pose, st.floats(0.0, 1.0),
       st.integers(1, 4))
@settings(max_examples=200)
def test_selection_equals_brute_force(heads, now, beta, k):
    heads = np.array(heads)
    k = min(k, len(heads))
    sel = select(heads[:, None], now[None], beta, k)
    brute = []
    for i, h in enumerate(heads):
        dp = np.linalg.norm(h[:3] - now[:3])
        R = g.quat_to_matrix(h[3:]).T @ g.quat_to_matrix(now[3:])
        angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
        brute.append((dp + beta * angle, i))
    d_brute = np.array([d for d, _ in brute])
    np.testing.assert_allclose(sel.distances_m[:, 0], d_brute, atol=1e-6)
    chosen = np.sort(d_brute[sel.ids[0]])
    np.testing.assert_allclose(chosen, np.sort(d_brute)[:k], atol=1e-6)
    np.testing.assert_allclose(sel.weights.sum(), 1.0)


def test_hysteresis_keeps_current_choice_until_clearly_beaten():
    heads = np.tile(g.IDENTITY_POSE, (2, 1))
    heads[1, 0] = 0.10
    now = g.IDENTITY_POSE.copy()
    now[0] = 0.055  # demo 1 nearer by 1 cm
    H = heads[:, None]
    assert select(H, now[None], 0.1, 1).ids[0, 0] == 1
    assert select(H, now[None], 0.1, 1, current=0, hysteresis_m=0.02).ids[0, 0] == 0
    now[0] = 0.09  # nearer by 8 cm: beats a 2 cm hysteresis
    assert select(H, now[None], 0.1, 1, current=0, hysteresis_m=0.02).ids[0, 0] == 1
    # over a sequence the choice sticks until clearly beaten
    xs = np.array([0.04, 0.055, 0.065, 0.075, 0.05])
    seq = np.tile(g.IDENTITY_POSE, (5, 1))
    seq[:, 0] = xs
    ids = select(np.repeat(H, 5, axis=1), seq, 0.1, 1, hysteresis_m=0.02).ids[:, 0]
    assert ids.tolist() == [0, 0, 1, 1, 1]
