"""Head-pose building blocks: rotation frames, integral images, rectangle features, mean shift."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.errors import InputError
from headadapt_cli.geometry import matrix_to_quat, quat_to_matrix
from headadapt_cli.headpose import features as F  # noqa: N812
from headadapt_cli.headpose import frames as fr
from headadapt_cli.headpose.meanshift import densest_seed, mean_shift

INTR = PinholeCamera(575.8, 575.8, 319.5, 239.5)
unit3 = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(
    lambda v: np.linalg.norm(v) > 0.2).map(lambda v: np.asarray(v) / np.linalg.norm(v))
front = unit3.filter(lambda d: d[2] > 0.1)
rotvec = st.tuples(*[st.floats(-1.5, 1.5, allow_nan=False)] * 3).map(np.asarray)


@given(front, unit3)
@settings(deadline=None)
def test_los_rotation_takes_the_axis_to_the_ray_and_back(d, v):
    np.testing.assert_allclose(fr.los_rotate(d, [0.0, 0.0, 1.0]), d, atol=1e-9)
    back = fr.los_rotate(d, fr.los_rotate(d, v), inverse=True)
    np.testing.assert_allclose(back, v, atol=1e-9)
    R = fr.los_matrix(d)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R @ v, fr.los_rotate(d, v), atol=1e-12)
    batch = fr.los_matrix(np.stack([d, [0.0, 0.0, 2.0]]))      # many directions at once
    np.testing.assert_allclose(batch[0], R, atol=1e-15)
    np.testing.assert_allclose(batch[1], np.eye(3), atol=1e-15)


@given(rotvec)
@settings(deadline=None)
def test_rotation_vector_round_trips(r):
    R = fr.rotvec_to_matrix(r)
    np.testing.assert_allclose(fr.rotvec_to_matrix(fr.matrix_to_rotvec(R)), R, atol=1e-7)
    np.testing.assert_allclose(quat_to_matrix(fr.rotvec_to_quat(r)), R, atol=1e-9)


@given(st.floats(-1.4, 1.4), st.floats(-1.4, 1.4), st.floats(-1.4, 1.4), front)
@settings(max_examples=60, deadline=None)
def test_angles_and_line_of_sight_frames_round_trip(yaw, pitch, roll, d):
    R = fr.matrix_from_ypr(yaw, pitch, roll)
    np.testing.assert_allclose(fr.ypr_from_matrix(R), [yaw, pitch, roll], atol=1e-7)
    c = 1.2 * d
    np.testing.assert_allclose(fr.absolute_rotation(c, fr.relative_rotation(c, R)), R, atol=1e-9)


def test_frontal_head_faces_the_camera():
    R = fr.matrix_from_ypr(0.0, 0.0, 0.0)
    np.testing.assert_allclose(R[:, 0], [0, 0, -1])     # nose towards the camera
    np.testing.assert_allclose(R[:, 1], [1, 0, 0])      # the person's left is the image right
    np.testing.assert_allclose(R[:, 2], [0, -1, 0])     # up is image up
    # on the optical axis the line-of-sight frontal is the frontal
    np.testing.assert_allclose(fr.relative_rotation([0, 0, 1.0], R), np.eye(3), atol=1e-12)
    # a head turned to its left looks towards the image right (+x)
    assert fr.matrix_from_ypr(0.5, 0, 0)[0, 0] > 0


def _brute_means(depth, intr):
    """Cell sums of range [mm] and valid counts, the slow way."""
    H, W = depth.shape[0] // 2, depth.shape[1] // 2
    ok = np.isfinite(depth) & (depth > 0)
    x = (np.arange(W) * 2 + 0.5 - intr.cx) / intr.fx
    y = (np.arange(H) * 2 + 0.5 - intr.cy) / intr.fy
    norm = np.sqrt(x[None] ** 2 + y[:, None] ** 2 + 1)
    s = np.where(ok, depth, 0).reshape(H, 2, W, 2).sum((1, 3)) * 1000 * norm
    return np.rint(s), ok.reshape(H, 2, W, 2).sum((1, 3))


def test_rectangle_features_match_a_brute_force_sum():
    rng = np.random.default_rng(0)
    d = rng.uniform(0.5, 3.0, (96, 128)).astype(np.float32)
    d[rng.random(d.shape) < 0.3] = np.nan
    d[10:40, 20:60] = np.nan                      # a large hole: empty rectangles
    ri = F.prepare(d, INTR)
    sums, cnt = _brute_means(d, INTR)
    H, W = ri.height, ri.width
    M = 400
    uc = (rng.integers(0, W, M) + 0.5).astype(np.float32)
    vc = (rng.integers(0, H, M) + 0.5).astype(np.float32)
    unit = rng.uniform(0.3, 2.5, M).astype(np.float32)
    rects = np.sort(rng.integers(-16, 17, (M, 2, 2, 2)), axis=-1).reshape(M, 8).astype(np.float32)
    got = F.rect_feature(ri.ii, W + 1, W, H, uc, vc, unit,
                         np.ascontiguousarray(rects.T[F.RECT_ROWS]))

    def mean(i, r):
        def lim(c, a, n, end):
            return int(np.clip(np.floor(c + a * unit[i]) + end, 0, n))
        x0, x1 = lim(uc[i], r[0], W, 0), lim(uc[i], r[1], W, 1)
        y0, y1 = lim(vc[i], r[2], H, 0), lim(vc[i], r[3], H, 1)
        n = cnt[y0:y1, x0:x1].sum()
        return sums[y0:y1, x0:x1].sum() / n if n else F.EMPTY_MM

    want = np.array([mean(i, rects[i, :4]) - mean(i, rects[i, 4:]) for i in range(M)])
    np.testing.assert_allclose(got, want, atol=0.05)   # float32 rounding of the cell sums
    assert np.any(np.abs(got) > 5000)             # some rectangles fell into the hole
    # the training layout gives the very same numbers
    grid = F.rect_feature_grid(ri.ii, np.zeros(M, np.int64), np.full(M, W + 1),
                               np.full(M, W, np.float32), np.full(M, H, np.float32), uc, vc,
                               unit, rects[:3])
    for k in range(3):
        one = F.rect_feature(ri.ii, W + 1, W, H, uc, vc, unit,
                             np.ascontiguousarray(np.repeat(rects[k:k + 1], M, 0).T[F.RECT_ROWS]))
        np.testing.assert_array_equal(grid[k], one)


def test_millimetres_and_metres_give_the_same_integral_image():
    rng = np.random.default_rng(1)
    mm = rng.integers(0, 4000, (64, 80)).astype(np.uint16)
    mm[rng.random(mm.shape) < 0.2] = 0
    m = mm.astype(np.float32) / 1000
    m[mm == 0] = np.nan
    a, b = F.prepare(mm, INTR), F.prepare(m, INTR)
    np.testing.assert_array_equal(a.count, b.count)
    np.testing.assert_allclose(a.ii, b.ii, rtol=0, atol=a.ii.size)  # rounding of mm only
    np.testing.assert_allclose(a.z_m, b.z_m, rtol=1e-6, equal_nan=True)


def test_returns_without_a_usable_depth_do_not_count():
    """Negative, infinite and ≥ 65 m pixels are no return; a cell whose mean range exceeds
    10 m is dropped whole; the rest of a cell keeps its valid pixels' mean depth."""
    rng = np.random.default_rng(2)
    d = rng.uniform(0.5, 3.0, (32, 48)).astype(np.float32)
    bad = rng.random(d.shape) < 0.3
    d[bad] = rng.choice(np.array([-1.0, np.inf, -np.inf, 70.0, 65.0, np.nan], np.float32),
                        bad.sum())
    d[:2, :2] = 12.0                              # one cell beyond the 10 m range
    ri = F.prepare(d, INTR)
    ok = np.isfinite(d) & (d > 0) & (d < 65.0)
    cnt = ok.reshape(16, 2, 24, 2).sum((1, 3))
    cnt[0, 0] = 0
    np.testing.assert_array_equal(ri.count, cnt)
    mean = np.where(ok, d, 0).reshape(16, 2, 24, 2).sum((1, 3)) / np.maximum(cnt, 1)
    np.testing.assert_allclose(ri.z_m, np.where(cnt > 0, mean, np.nan), rtol=1e-6,
                               equal_nan=True)
    sums, _ = _brute_means(np.where(ok, d, np.nan), INTR)
    sums[0, 0] = 0
    packed = cnt * F.COUNT_SCALE + sums
    np.testing.assert_allclose(ri.ii.reshape(17, 25)[1:, 1:], packed.cumsum(0).cumsum(1),
                               rtol=0, atol=packed.size)


@pytest.mark.parametrize("bad, what", [
    (np.zeros((480, 640, 3), np.float32), "2-D"),
    (np.zeros(640, np.float32), "2-D"),
    (np.zeros((480, 640), np.int32), "uint16"),
    (np.zeros((480, 640), np.uint8), "uint16"),
    (np.zeros((8, 8), np.float32), "too small"),
])
def test_wrong_depth_arrays_are_refused(bad, what):
    with pytest.raises(InputError, match=what):
        F.prepare(bad, INTR)


def test_mean_shift_finds_the_mode_among_outliers():
    rng = np.random.default_rng(2)
    centre = np.array([0.1, -0.05, 0.9])
    votes = np.concatenate([centre + rng.normal(0, 0.008, (300, 3)),
                            rng.uniform([-0.5, -0.5, 0.4], [0.5, 0.5, 2.0], (200, 3)),
                            centre + [0.25, 0, 0] + rng.normal(0, 0.008, (120, 3))])
    seed = densest_seed(votes, 0.06)
    mode, inside = mean_shift(votes, seed, 0.03)
    assert np.linalg.norm(mode - centre) < 0.003
    assert 250 <= inside.sum() <= 320


def test_geometry_helpers_agree_with_the_project_quaternions():
    R = fr.matrix_from_ypr(0.3, -0.2, 0.1)
    q = matrix_to_quat(R)
    np.testing.assert_allclose(fr.quat_to_rotvec(q), fr.matrix_to_rotvec(R), atol=1e-12)
