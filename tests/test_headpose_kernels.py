"""The compiled kernels against their numpy counterparts, and the rotation-vote support."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headadapt_cli.geometry import matrix_to_quat, quat_to_matrix
from headadapt_cli.headpose.features import prepare, rect_feature
from headadapt_cli.headpose.frames import matrix_from_ypr, rotvec_to_matrix
from headadapt_cli.headpose.refine import (
    RefineParams,
    fit_from,
    vote_mode,
    vote_support,
)
from headadapt_cli.headpose.shape import grid_points
from headadapt_cli.headpose.trainset import FrameSpec, render_frames


def _residuals(model, p, R, t, s, beta, nearest: bool):
    """The numpy counterpart of the kernels' residuals: head-frame points ``q`` (S, N, 3),
    residuals ``r = s·D`` (S, N), their gradient ``g`` w.r.t. ``q`` (S, N, 3), the modes'
    values (S, N, K) and whether inside the grid (``nearest``: sampled by
    :meth:`HeadShapeModel.sample_nearest`, else trilinearly)."""
    S, N, K = len(R), len(p), beta.shape[1]
    q = ((p[None] - t[:, None]) @ R) * (1.0 / s)[:, None, None]
    coef = np.repeat(np.concatenate([np.ones((S, 1)), beta], axis=1), N, axis=0)
    sample = model.sample_nearest if nearest else model.sample_trilinear
    D, g, V, ok = sample(q.reshape(-1, 3), coef, 1 + K)
    V = V[:, 1:]
    return (q, s[:, None] * D.reshape(S, N), g.reshape(S, N, 3), V.reshape(S, N, K),
            ok.reshape(S, N))


@pytest.fixture(scope="module")
def model():
    from headadapt_cli.headpose import load_model

    return load_model()


@pytest.fixture(scope="module")
def frame():
    """One rendered Kinect frame with a person (a subject no training saw)."""
    return next(f for f in render_frames(FrameSpec(4, 4242, n_subjects=4))
                if f.T_cam_head is not None)


@settings(max_examples=25)
@given(st.floats(-70, 70), st.floats(-50, 50), st.floats(-30, 30),
       st.lists(st.floats(-2.0, 2.0), min_size=12, max_size=12), st.floats(0.9, 1.1))
def test_compiled_fit_costs_what_numpy_sampling_gives(model, yaw, pitch, roll, beta, scale):
    """With no iteration the kernel only scores the start: the same cost, robust RMS and
    inliers as the numpy nearest-voxel sampling of the shape model."""
    shape = model.shape
    P, _ = grid_points(shape.voxel_m)
    band = np.abs(shape.fields[..., 0]) < 0.006
    rng = np.random.default_rng(1)
    q = P[band][rng.choice(band.sum(), 150, replace=False)]
    R = matrix_from_ypr(*np.radians([yaw, pitch, roll]))
    t = np.array([0.05, -0.03, 1.1])
    p = (scale * q) @ R.T + t + rng.normal(0, 0.002, q.shape)
    R0 = np.stack([R, R @ rotvec_to_matrix(np.array([0.2, -0.1, 0.3]))])
    t0, s0 = np.stack([t, t + 0.01]), np.array([scale, 1.0])
    b0 = np.stack([beta, np.zeros(12)])
    params = RefineParams()
    fit = fit_from(shape, p, R0, t0, s0, 12, 0, params, nearest=True, beta0=b0)
    _, r, _, _, ok = _residuals(shape, p, R0, t0, s0, b0, nearest=True)
    sig2 = params.sigma_m ** 2
    w = ok * (sig2 / (sig2 + r * r)) ** 2
    np.testing.assert_allclose(fit.cost, np.where(ok, r * r / (r * r + sig2), 1.0).mean(1),
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fit.rms, np.sqrt((w * r * r).sum(1) / w.sum(1)), rtol=1e-9)
    # a count over a float threshold: a weight within rounding of 0.25 may fall either way
    assert ((w > 0.25 + 1e-9).sum(1) <= fit.inliers).all()
    assert (fit.inliers <= (w > 0.25 - 1e-9).sum(1)).all()
    np.testing.assert_array_equal(fit.R, R0)                     # no iteration: no step


@pytest.fixture(scope="module")
def head_points(model):
    """200 noisy points of the mean head's surface (a few far outside the grid) at a turned
    pose, and that pose ``(R, t)``."""
    shape = model.shape
    P, _ = grid_points(shape.voxel_m)
    band = np.abs(shape.fields[..., 0]) < 0.006
    rng = np.random.default_rng(7)
    q = P[band][rng.choice(band.sum(), 200, replace=False)]
    R = matrix_from_ypr(*np.radians([40.0, -20.0, 10.0]))
    t = np.array([0.05, -0.03, 1.1])
    p = 1.05 * q @ R.T + t + rng.normal(0, 0.002, q.shape)
    p[:8] += 0.4
    return p, R, t


def _starts(R, t, n, spread_deg, seed):
    rng = np.random.default_rng(seed)
    R0 = R @ rotvec_to_matrix(np.radians(rng.uniform(-spread_deg, spread_deg, (n, 3))))
    return R0, t + rng.normal(0, 0.01, (n, 3)), np.ones(n)


def test_trilinear_fit_kernel_scores_what_numpy_sampling_gives(model, head_points):
    """With no iteration the trilinear kernel scores its starts as the numpy trilinear
    sampling does (cost, robust RMS, inliers); iterating lowers every start's cost."""
    shape, params = model.shape, RefineParams()
    p, R, t = head_points
    R0, t0, s0 = _starts(R, t, 3, 8.0, 9)
    b0 = np.random.default_rng(10).normal(0, 0.5, (3, 12))
    fit = fit_from(shape, p, R0, t0, s0, 12, 0, params, beta0=b0)
    _, r, _, _, ok = _residuals(shape, p, R0, t0, s0, b0, nearest=False)
    sig2 = params.sigma_m ** 2
    w = ok * (sig2 / (sig2 + r * r)) ** 2
    np.testing.assert_allclose(fit.cost, np.where(ok, r * r / (r * r + sig2), 1.0).mean(1),
                               rtol=1e-9)
    np.testing.assert_allclose(fit.rms, np.sqrt((w * r * r).sum(1) / w.sum(1)), rtol=1e-9)
    assert ((w > 0.25 + 1e-9).sum(1) <= fit.inliers).all()
    assert (fit.inliers <= (w > 0.25 - 1e-9).sum(1)).all()
    done = fit_from(shape, p, R0, t0, s0, 12, 4, params, beta0=b0)
    assert (done.cost < fit.cost).all()        # convergence: test_headpose_shape's fits


def test_compiled_vote_centres_are_the_points_plus_their_offsets_out_of_the_line_of_sight():
    """Each vote's centre is its point plus its leaf's offset rotated by the point's
    line-of-sight frame, as numpy's :func:`los_rotate` gives it; an offset along the optical
    axis lands along the point's ray."""
    from headadapt_cli.headpose.frames import los_rotate
    from headadapt_cli.headpose.kernels import vote_centres

    rng = np.random.default_rng(5)
    pts = np.concatenate([rng.uniform([-0.6, -0.5, 0.5], [0.6, 0.5, 2.0], (500, 3)),
                          [[0.0, 0.0, 1.0]]])
    off = (rng.normal(0.0, 0.08, (len(pts), 3))).astype(np.float32)
    np.testing.assert_allclose(vote_centres(pts, off), pts + los_rotate(pts, off), atol=1e-12)
    along = np.tile(np.array([[0.0, 0.0, 0.1]], np.float32), (len(pts), 1))
    ray = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    np.testing.assert_allclose(vote_centres(pts, along), pts + 0.1 * ray, atol=1e-9)


def _numpy_see_through(shape, T, scale, ri, box, margin):
    """The see-through fraction in numpy: the cells' rays at the head centre's depth, the mean
    shape sampled at their nearest voxels."""
    u0, u1, v0, v1 = box
    if u0 >= u1 or v0 >= v1:
        return 0.0
    v, u = np.mgrid[v0:v1:max(1, 2 // ri.step), u0:u1:max(1, 2 // ri.step)]
    v, u = v.ravel(), u.ravel()
    z_obs = ri.z_m[v, u].astype(float)
    seen = np.isfinite(z_obs)
    v, u, z_obs = v[seen], u[seen], z_obs[seen]
    zc = T[2]
    x = np.stack([(u - ri.cx) / ri.fx * zc, (v - ri.cy) / ri.fy * zc, np.full(u.size, zc)], -1)
    D, _, _, ok = shape.sample_nearest(((x - T[:3]) @ quat_to_matrix(T[3:])) / scale,
                                       np.ones((len(x), 1)), 1)
    inside = ok & (D < -0.01)
    return float(np.mean(z_obs[inside] > zc + margin)) if inside.any() else 0.0


def _numpy_carried(c, axes, offsets, ri, margin):
    """(points in the image, those with a return, those with a return at most ``margin``
    behind them) in numpy."""
    p = c + offsets @ axes
    z = p[:, 2]
    zs = np.where(z > 0.05, z, 1.0)
    u = np.rint(p[:, 0] / zs * ri.fx + ri.cx).astype(int)
    v = np.rint(p[:, 1] / zs * ri.fy + ri.cy).astype(int)
    inside = (z > 0.05) & (u >= 0) & (u < ri.width) & (v >= 0) & (v < ri.height)
    z_obs = ri.z_m[v[inside], u[inside]].astype(float)
    return (int(inside.sum()), int(np.isfinite(z_obs).sum()),
            int((np.isfinite(z_obs) & (z_obs <= z[inside] + margin)).sum()))


def test_compiled_surroundings_checks_count_what_numpy_counts(model, frame):
    """The see-through fraction and the body's carried points, compiled, are what numpy gives
    on a rendered frame, on its cells and on the float16 cells a refused frame keeps, at the
    true pose, turned and moved (nearer the camera, where it would hide the face it was fitted
    to; up in the air; out of the image)."""
    from headadapt_cli.headpose.estimate import see_through_fraction
    from headadapt_cli.headpose.kernels import carried_counts

    ri = prepare(frame.depth_m, frame.intrinsics)
    T0 = np.asarray(frame.T_cam_head, float)
    poses = [T0]
    for turn, shift in (([0.0, 0.0, 0.8], [0.0, 0.0, 0.0]), ([0.5, 0.0, 0.0], [0.0, 0.0, -0.1]),
                        ([0.0, 0.0, 0.0], [0.0, 0.0, -0.06]), ([0.0, 0.0, 0.0], [0.0, -0.35, 0.0]),
                        ([0.0, 0.3, 0.0], [0.9, 0.0, 0.0])):
        R = quat_to_matrix(T0[3:]) @ rotvec_to_matrix(np.array(turn))
        poses.append(np.concatenate([T0[:3] + shift, matrix_to_quat(R)]))
    rng = np.random.default_rng(3)
    checked = 0
    for cells in (ri, ri.coarse(2)):
        for T in poses:
            for scale in (0.9, 1.1):
                box = cells.box_around(T[:3], 0.12)
                want = _numpy_see_through(model.shape, T, scale, cells, box, 0.03)
                assert see_through_fraction(model.shape, T, scale, cells, box, 0.03) == \
                    pytest.approx(want, abs=1e-12)
                axes = rotvec_to_matrix(rng.normal(size=3))
                offsets = rng.uniform(-0.3, 0.3, (18, 3))
                assert carried_counts(T[:3], axes, offsets, np.asarray(cells.z_m, np.float32),
                                      cells.fx, cells.fy, cells.cx, cells.cy, 0.05) == \
                    _numpy_carried(T[:3], axes, offsets, cells, 0.05)
                checked += want > 0
    assert checked >= 4                 # some poses do hide surfaces seen behind them


def test_compiled_mean_shift_moves_as_the_numpy_steps_do():
    """The compiled mean shift stops where plain numpy steps of the flat kernel stop, with
    the same votes inside, on clusters with outliers from several starts."""
    from headadapt_cli.headpose.meanshift import mean_shift

    rng = np.random.default_rng(11)
    votes = np.concatenate([rng.normal([0.1, 0.0, 1.0], 0.01, (300, 3)),
                            rng.normal([0.16, 0.02, 1.05], 0.02, (200, 3)),
                            rng.uniform([-0.5, -0.5, 0.5], [0.5, 0.5, 1.5], (300, 3))])
    for start in ([0.1, 0.0, 1.0], [0.2, 0.0, 1.1], [0.13, 0.01, 1.02], [2.0, 2.0, 2.0]):
        c = np.array(start)
        for _ in range(20):
            inside = ((votes - c) ** 2).sum(1) < 0.03 ** 2
            if not inside.any():
                break
            new = votes[inside].mean(0)
            step = np.linalg.norm(new - c)
            c = new
            if step < 2e-4:
                break
        got, got_inside = mean_shift(votes, np.array(start), 0.03)
        np.testing.assert_allclose(got, c, atol=1e-12)
        np.testing.assert_array_equal(got_inside, ((votes - c) ** 2).sum(1) < 0.03 ** 2)


def test_compiled_inside_test_agrees_with_numpy_sampling(model):
    """Points near and far from two fitted heads (pose, scale and shape): the kernel of the
    free-space term puts the same ones inside each head as the numpy nearest-voxel sampling
    (those within rounding of the surface aside), points outside the grid never."""
    from headadapt_cli.headpose.kernels import HALF_TO_FLOAT, inside_fits

    shape = model.shape
    rng = np.random.default_rng(5)
    R = np.stack([matrix_from_ypr(*np.radians([30.0, -20.0, 10.0])), np.eye(3)])
    t, s = np.array([[0.05, -0.03, 1.1], [0.0, 0.0, 0.9]]), np.array([1.05, 0.9])
    beta = rng.normal(0.0, 1.0, (2, shape.n_modes))
    x = t[:, None] + rng.uniform(-0.16, 0.16, (2, 600, 3))
    got = inside_fits(x, R, t, s, beta, shape.taylor_bits(1 + shape.n_modes), HALF_TO_FLOAT,
                      shape.origin_m, shape.voxel_m, shape.max_index, shape.voxel_strides)
    for k in range(2):
        q = ((x[k] - t[k]) @ R[k]) / s[k]
        coef = np.repeat(np.concatenate([[1.0], beta[k]])[None], len(q), axis=0)
        D, _, _, ok = shape.sample_nearest(q, coef, 1 + shape.n_modes)
        want = ok & (D < 0.0)
        clear = np.abs(D) > 1e-6
        assert 50 < want.sum() < 550 and (~ok).sum() > 10
        np.testing.assert_array_equal(got[k][clear], want[clear])
        assert not got[k][~ok].any()


def test_compiled_forest_reaches_the_leaves_of_a_walk_with_rect_feature(model, frame):
    """Every (patch, tree) leaf of the kernel equals a plain walk down the node arrays that
    evaluates each test with the numpy rectangle feature."""
    forest, geom = model.forest, model.geometry
    ri = prepare(frame.depth_m, frame.intrinsics)
    rng = np.random.default_rng(2)
    v = rng.integers(0, ri.height, 60)
    u = rng.integers(0, ri.width, 60)
    z = np.nan_to_num(ri.z_m[v, u], nan=1.0)
    unit = geom.unit_px(ri.fx, z)
    uc, vc = u.astype(np.float32) + 0.5, v.astype(np.float32) + 0.5
    leaves = forest.apply(ri, uc, vc, unit)
    from headadapt_cli.headpose.features import RECT_ROWS

    for i in range(len(u)):
        for k, node in enumerate(forest.roots):
            while forest.left[node] >= 0:
                rects = forest.rects[node, RECT_ROWS].astype(np.float32)[:, None]
                f = rect_feature(ri.ii, ri.width + 1, ri.width, ri.height, uc[i:i + 1],
                                 vc[i:i + 1], unit[i:i + 1], rects)[0]
                node = forest.left[node] + int(f >= forest.thr[node])
            assert leaves[i, k] == node, (i, k)


def test_compiled_rectangle_pair_is_the_numpy_rectangle_feature(model, frame):
    """One rectangle pair at many patches, compiled (the estimator's bulge test), equals
    :func:`rect_feature` given that pair for every patch, with patches at the image's border,
    on cells without returns and far off it."""
    from headadapt_cli.headpose.features import COUNT_SCALE, EMPTY_MM, INV_COUNT_SCALE
    from headadapt_cli.headpose.kernels import rect_pair_features

    ri = prepare(frame.depth_m, frame.intrinsics)
    rng = np.random.default_rng(8)
    v = np.concatenate([rng.integers(0, ri.height, 300), [0, ri.height - 1, 5]])
    u = np.concatenate([rng.integers(0, ri.width, 300), [0, ri.width - 1, ri.width + 40]])
    unit = model.geometry.unit_px(ri.fx, np.nan_to_num(ri.z_m[np.minimum(v, ri.height - 1),
                                                                np.minimum(u, ri.width - 1)],
                                                       nan=1.0))
    uc, vc = u.astype(np.float32) + 0.5, v.astype(np.float32) + 0.5
    for pair in ([-16, 16, -1, 1, -16, 16, -1, 1], [-5, 3, 2, 9, -8, -1, 4, 12]):
        rect = np.array([pair], np.int8)
        want = rect_feature(ri.ii, ri.width + 1, ri.width, ri.height, uc, vc, unit,
                            np.repeat(rect.T.astype(np.float32), len(u), axis=1))
        got = rect_pair_features(ri.ii, ri.width, ri.height, uc, vc, unit, rect, COUNT_SCALE,
                                 INV_COUNT_SCALE, float(EMPTY_MM))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        assert len(np.unique(want)) > 50        # the patches differ: a real comparison


@settings(max_examples=30)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
       st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3))
def test_vote_support_counts_votes_within_the_angle_and_ignores_the_frame(w, x):
    """Votes 10°–40° about a rotation: all within 45°, none within 5°; turning the rotation
    and every vote by the same rotation changes no count (a bi-invariant distance)."""
    rng = np.random.default_rng(3)
    R = rotvec_to_matrix(np.array(w))
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    votes = R @ rotvec_to_matrix(axes * np.radians(rng.uniform(10, 40, 50))[:, None])
    assert vote_support(R[None], votes, 45.0)[0] == 1.0
    assert vote_support(R[None], votes, 5.0)[0] == 0.0
    X = rotvec_to_matrix(np.array(x))
    for angle in (15.0, 25.0, 35.0):
        assert vote_support((X @ R)[None], X @ votes, angle)[0] == \
            vote_support(R[None], votes, angle)[0]


def test_vote_mode_picks_the_dense_cluster_over_the_mean():
    """Two thirds of the votes near one rotation, a third scattered: the mode lies in the
    cluster although the scattered votes pull a mean away."""
    rng = np.random.default_rng(4)
    R = matrix_from_ypr(*np.radians([60.0, -20.0, 10.0]))
    near = R @ rotvec_to_matrix(rng.normal(0, np.radians(5), (80, 3)))
    far = rotvec_to_matrix(rng.normal(0, 1.5, (40, 3)))
    votes = np.concatenate([near, far])[rng.permutation(120)]
    mode = vote_mode(votes, 64, 20.0)
    angle = np.degrees(np.arccos(np.clip((np.trace(R.T @ mode) - 1) / 2, -1, 1)))
    assert angle < 12.0


def _numpy_icp_step(q, j, Ps, Ns, s2, pair2):
    """One point-to-plane Gauss-Newton step in numpy for one frame: the step (6,) ``x`` of
    ``q' = q + ω×q + δ`` and the scores (RMS, pair count, Σ log(1 + r²/s²))."""
    ok = j >= 0
    diff = q - Ps[np.where(ok, j, 0)]
    ok &= (diff * diff).sum(1) < pair2
    n = Ns[np.where(ok, j, 0)]
    r = (diff * n).sum(1) * ok
    w = ok / (1.0 + r * r / s2)
    J = np.concatenate([np.cross(q, n), n], axis=1)
    H = (J * w[:, None]).T @ J + 1e-9 * np.eye(6)
    x = -np.linalg.solve(H, (J * w[:, None]).T @ r)
    return x, np.sqrt((w * r * r).sum() / w.sum()), ok.sum(), np.log1p(r[ok] ** 2 / s2).sum()


@pytest.mark.parametrize("seed", range(6))
def test_compiled_icp_step_moves_and_scores_frames_as_numpy_does(seed):
    """The session's ICP step (surface_kernels.icp_step) for three frames side by side: each
    takes the numpy Gauss-Newton step (R·exp(−ω), t − R'·δ), or is scored with numpy's
    figures; a frame with fewer than 6 pairs neither steps nor scores."""
    from headadapt_cli.headpose.surface_kernels import icp_step

    rng = np.random.default_rng(seed)
    Ps = rng.uniform(-0.1, 0.1, (400, 3))
    Ns = rng.normal(size=(400, 3))
    Ns /= np.linalg.norm(Ns, axis=1, keepdims=True)
    counts = np.array([120, 90, 5], np.intp)
    q = np.zeros((3, 120, 3))
    j = np.full((3, 120), -1, np.intp)
    for f, c in enumerate(counts):
        j[f, :c] = rng.integers(-1, 400, c)
        q[f, :c] = Ps[np.maximum(j[f, :c], 0)] + rng.normal(0, 0.004, (c, 3))
    R = np.stack([rotvec_to_matrix(rng.normal(0, 0.3, 3)) for _ in range(3)])
    t = rng.normal(0, 0.5, (3, 3))
    R0, t0 = R.copy(), t.copy()
    s2, pair2 = 0.004 ** 2, 0.012 ** 2
    rms, inliers, cost = np.full(3, np.inf), np.zeros(3), np.full(3, np.inf)
    last = np.array([False, True, False])
    act = np.arange(3)
    stepped = icp_step(q, j, counts, act, Ps, Ns, s2, pair2, 2.0, False, last, R, t,
                       np.radians(0.02), 2e-5, rms, inliers, cost)
    assert stepped.tolist() == [True, False, False]
    x, *_ = _numpy_icp_step(q[0], j[0], Ps, Ns, s2, pair2)
    R_want = R0[0] @ rotvec_to_matrix(x[:3]).T
    assert np.allclose(R[0], R_want, atol=1e-12)
    assert np.allclose(t[0], t0[0] - R_want @ x[3:], atol=1e-12)
    _, rms1, n_pair, log_sum = _numpy_icp_step(q[1, :90], j[1, :90], Ps, Ns, s2, pair2)
    assert rms[1] == pytest.approx(rms1, rel=1e-12)
    assert inliers[1] == pytest.approx(n_pair / 90, rel=1e-12)
    assert cost[1] == pytest.approx((log_sum + (90 - n_pair) * 2.0) / 90, rel=1e-12)
    assert np.array_equal(R[1], R0[1]) and np.array_equal(t[1], t0[1])
    assert np.array_equal(R[2], R0[2]) and rms[2] == np.inf and inliers[2] == 0.0


def test_compiled_neighbour_scatter_is_the_numpy_scatter():
    from headadapt_cli.headpose.surface_kernels import neighbour_scatter

    rng = np.random.default_rng(5)
    P = rng.normal(size=(200, 3))
    nb = rng.integers(0, 200, (150, 12))
    X = P[nb] - P[nb].mean(1, keepdims=True)
    assert np.allclose(neighbour_scatter(P, nb), np.einsum("nki,nkj->nij", X, X), atol=1e-12)


def test_compiled_free_space_fraction_is_the_inside_test_along_the_rays(model):
    """kernels.through_fits: for each fit, the fraction of rays inside it at the observed point
    brought the margin nearer, or at the fit's centre depth where the surface lies farther
    than that depth plus the margin: what the inside test of both points gives."""
    from headadapt_cli.headpose.kernels import HALF_TO_FLOAT, inside_fits, through_fits

    shape = model.shape
    rng = np.random.default_rng(8)
    R = np.stack([matrix_from_ypr(*np.radians([40.0, 10.0, -5.0])), np.eye(3)])
    t, s = np.array([[0.02, 0.01, 1.0], [-0.03, 0.02, 0.8]]), np.array([1.0, 1.1])
    beta = rng.normal(0.0, 1.0, (2, shape.n_modes))
    uv = rng.uniform(-0.15, 0.15, (500, 2))
    ray = np.concatenate([uv, np.ones((500, 1))], axis=1)
    z_obs = rng.uniform(0.7, 1.4, 500)
    margin = 0.01
    fields = (shape.taylor_bits(1 + shape.n_modes), HALF_TO_FLOAT, shape.origin_m,
              shape.voxel_m, shape.max_index, shape.voxel_strides)
    got = through_fits(ray, z_obs, margin, R, t, s, beta, *fields)
    x = np.concatenate([ray[None] * t[:, 2, None, None],
                        np.broadcast_to(ray * (z_obs - margin)[:, None], (2, 500, 3))], axis=1)
    inside = inside_fits(x, R, t, s, beta, *fields)
    want = ((inside[:, :500] & (z_obs[None] > t[:, 2, None] + margin)) | inside[:, 500:]).mean(1)
    assert np.array_equal(got, want)
    assert (want > 0.02).all()


def test_compiled_voxel_means_are_numpys_unique_and_bincount():
    """surface_kernels.voxel_means: the voxels in numpy.unique's order of their flat index, each
    one's mean point summed as numpy.bincount sums it (to rounding), and the number of
    distinct frames among its points."""
    from headadapt_cli.headpose.surface_kernels import voxel_means

    rng = np.random.default_rng(11)
    frame = np.repeat(np.arange(7), rng.integers(50, 400, 7))
    P = rng.normal(0.0, 0.03, (len(frame), 3)) + np.array([0.1, -0.2, 1.0])
    voxel = 0.006
    key = np.floor(P / voxel).astype(np.int64)
    key -= key.min(0)
    span = key.max(0) + 1
    _, inv = np.unique((key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2],
                       return_inverse=True)
    n = int(inv.max()) + 1
    count = np.bincount(inv, minlength=n)
    want = np.stack([np.bincount(inv, P[:, j], n) for j in range(3)], 1) / count[:, None]
    seen = np.array([len(set(frame[inv == v])) for v in range(n)])
    mean, got_seen = voxel_means(P, frame, voxel)
    np.testing.assert_allclose(mean, want, rtol=0, atol=1e-12)   # [m]; sums of another build
    assert np.array_equal(got_seen, seen)
    assert seen.max() > 1 and (count > 1).sum() > 20
