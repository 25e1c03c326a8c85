"""Head pose of one depth frame: a coarse pass finds the head, a dense pass votes for its pose.

1. The frame becomes a range integral image (:mod:`.features`); cells with depth in the
   foreground range can centre a patch.
2. Coarse pass: patches on a grid of ``coarse_stride`` cells whose surroundings bulge towards
   the camera (the mean range of the patch exceeds that of its centre by ``coarse_convex_mm``:
   flat walls and tables drop out here) go down the first ``coarse_trees`` trees; patches whose
   leaves say "head" (mean ``p_head ≥ coarse_p``) vote for a head centre and the densest vote
   cluster (mean shift) is the head candidate.
3. Dense pass: patches every ``fine_stride_m`` (metric, at the candidate's depth) within
   ``roi_m`` of the candidate go down the first ``fine_trees`` trees. Leaves with
   ``p_head ≥ vote_p`` and a small offset spread (``max_var_offset_m2``) vote for the centre;
   mean shift (``ms_radius_m``) from the candidate gives the head centre. Fewer than
   ``min_votes`` votes: no pose. With ``keep_points`` (the session mode's first pass), a head
   with at least ``session_min_votes`` of them is still fitted (4) and then refused for its
   votes, keeping its fitted pose for the session as a loose fit does (a head the forest knows
   poorly, or partly hidden: the session may find it on the person's own surface). The
   rotation is the mean (of quaternions) of the cluster's votes whose leaves agreed on the
   rotation (``max_var_rot_rad2``; the ``min_rot_votes`` most certain ones when fewer agreed).
4. Refinement (when the model has a head shape model): the depth points within
   ``refine_radius_m`` of the voted centre give no pose when more than ``max_planar_fraction``
   of them lie within the tolerance of two planes (:func:`planar_fraction`: a box),
   more than ``max_sphere_fraction`` of them on one sphere (:func:`sphere_fraction`: a ball) or
   more than ``max_quadric_fraction`` on one quadric (:func:`quadric_fraction`: an ellipsoid, a
   capsule's end, a rounded box; chosen on the training generator's widened frames, seed 5150,
   where head-sized objects without a person gave poses on 12 of 60 frames, 6 with it: a head
   seen from above, its crown alone, reaches 0.82). The tolerance is ``shape_tolerance_m`` or,
   where the points' median depth z is farther, ``shape_tolerance_per_m2``·z²: about half the
   depth step of a Kinect v1 there (3.07 mm·z², the disparity quantisation of
   :func:`headadapt_cli.sim.kinect.quantization_step_m`), so that a ball 1.9 m away, whose
   points scatter over 11 mm steps, still lies on its sphere. Beyond 1.4 m only: of 200 frames
   of the training generator without a person (widened seed 1212, own 9393) it refused one
   more object, a ball 1.89 m away (2 → 1 poses); of 150 heads 1.4-2 m away one more (at
   1.91 m), none of 150 widened ones nor of its 600 bench frames (0.6-1.5 m).
   Otherwise they are fitted to the shape model, pose, scale and shape together, from several
   starting rotations, the candidates scored by their cost and by how many of the cluster's
   rotation votes agree with them (every vote, or every k-th, k = votes // ``max_support_votes``)
   (:mod:`.refine`). No pose when the fit is worse than ``refine_max_rms_m`` or costs more than
   ``refine_max_cost + refine_cost_per_vote·votes`` (the more votes, the more surely a head is
   there, occluded or odd-shaped perhaps); when the fitted shape coefficients lie farther than
   ``max_shape_norm`` from the mean (each mode is scaled to unit spread over the subjects it was
   built from: 7.5 is far outside any head); when fewer than ``min_vote_support`` of the votes
   agree with the fitted orientation (votes scattered over all orientations: no head's
   surface); or when the fitted head would hide surfaces the camera sees behind it
   (:func:`see_through_fraction` above ``max_see_through``, with ``see_through_m`` of margin);
   or when nothing carries it: of the cells where the fitted head's neck must be seen (below the
   head, :func:`neck_gap_fraction`), more than ``max_neck_gap`` show a surface more than
   ``neck_gap_m`` behind the neck (a head-sized object in front of a wall floats in the air);
   or when no body is below it (:func:`body_support_fraction` under ``min_body_support``: of
   the points 18-24 cm below the head centre, or of those 12-15 cm to the side of them where
   a shoulder is, fewer show a surface there or in front of them, within ``body_margin_m``,
   than a torso and shoulders would; a head-sized object whose lower end the neck points still
   fall on, one on a narrow stand, or one with nothing behind it at all). Chosen on widened
   frames of the training generator (seeds 5151 and 7272, 200 frames without a person and 200
   heads each): the torso alone refused 14 of the 25 and 20 of the 29 objects the other checks
   let through, the shoulders 3 and 6 more, and neither any of the 366 heads.
   The fitted pose replaces the voted one when its centre stays near the voted one
   (``refine_max_step_m``); its rotation may differ by any angle. The checks of the head's
   surroundings (see-through, neck, body: :func:`surroundings_failure`) read only the cells'
   depth, so the session mode runs them again at the pose it finds for a refused frame, on the
   coarser cells the frame kept (:meth:`.RangeImage.coarse`, every other cell: on 340 frames
   of the training generator, heads and person-free ones, the same verdict as on every cell).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.geometry import matrix_to_quat, quat_to_matrix
from headadapt_cli.headpose.features import (
    DepthCells,
    PatchGeometry,
    RangeImage,
    foreground,
    prepare,
)
from headadapt_cli.headpose.forest import Forest
from headadapt_cli.headpose.frames import (
    absolute_rotation,
    rotvec_to_matrix,
    rotvec_to_quat,
)
from headadapt_cli.headpose.meanshift import densest_seed, mean_shift

if TYPE_CHECKING:
    from headadapt_cli.headpose.modelio import HeadPoseModel
    from headadapt_cli.headpose.params import EstimatorParams
    from headadapt_cli.headpose.shape import HeadShapeModel


@dataclass(frozen=True)
class HeadPoseEstimate:
    """Result for one frame: ``T_cam_head`` (7,) or ``None`` with ``reason``; ``n_votes`` in the
    winning cluster, ``confidence`` in [0, 1] (votes over ``4·min_votes``, capped);
    ``T_cam_head_forest`` the voted pose before refinement; ``refined`` whether refinement was
    accepted, with its RMS residual ``fit_rms_m`` [m], ``fit_cost`` (:class:`.RefineResult`)
    and head ``scale``; with ``keep_points``, the head's depth points ``points_cam_m`` (≤ 600, in
    the camera frame), a sample ``R_votes`` (≤ 64, (n, 3, 3)) of the cluster's rotation votes
    that the fit used and the fit's other candidates ``T_alternatives`` (k, 7)
    (:attr:`.RefineResult.T_alternatives`): the session mode, :mod:`.session`, fits them
    again. With ``keep_points``, a frame refused at its fitted pose (the head fits the shape
    model too loosely, has too few votes, at least ``session_min_votes``, or fails a check of
    its orientation votes or surroundings there) keeps its points, votes, candidates, that
    pose ``T_cam_head_refused`` and ``cells_m``, every other depth cell
    (:meth:`.RangeImage.coarse`): the session mode fits it to the person's own surface and
    checks the surroundings again at the pose found there (:func:`surroundings_failure`)."""

    T_cam_head: NDArray[np.float64] | None
    n_votes: int
    confidence: float
    reason: str | None = None
    T_cam_head_forest: NDArray[np.float64] | None = None
    refined: bool = False
    fit_rms_m: float = float("nan")
    fit_cost: float = float("nan")
    scale: float = float("nan")
    points_cam_m: NDArray[np.float32] | None = None
    R_votes: NDArray[np.float32] | None = None
    T_cam_head_refused: NDArray[np.float64] | None = None
    T_alternatives: NDArray[np.float64] | None = None
    cells_m: DepthCells | None = None

    @property
    def found(self) -> bool:
        return self.T_cam_head is not None


def _none(reason: str, n_votes: int = 0) -> HeadPoseEstimate:
    return HeadPoseEstimate(None, n_votes, 0.0, reason)


def _votes(forest: Forest, ri: RangeImage, v: NDArray, u: NDArray, geom: PatchGeometry,
           trees: NDArray | None, p_min: float, max_var_off: float):
    """Votes (centres (N, 3) [m], leaf ids (N,)) of the patches at cells ``(v, u)``."""
    from headadapt_cli.headpose.kernels import vote_centres

    z = ri.z_m[v, u]
    unit = geom.unit_px(ri.fx, z)
    leaves = forest.apply(ri, u.astype(np.float32) + 0.5, v.astype(np.float32) + 0.5, unit,
                          trees)
    keep = (forest.p_head[leaves] >= p_min) & (forest.var_offset_m2[leaves] <= max_var_off)
    pi, ti = np.nonzero(keep)
    lf = leaves[pi, ti]
    pts = ri.points(v[pi], u[pi])
    centres = vote_centres(pts, forest.offset_m[lf])
    return centres, lf, leaves


#: rows (RECT_ROWS order) of the test "mean range of the whole patch − that of its centre"
_BULGE = np.array([[-16, 16, -1, 1, -16, 16, -1, 1]], np.int8)


def _bulge_mm(ri: RangeImage, v: NDArray, u: NDArray, geom: PatchGeometry) -> NDArray:
    """(N,) how much farther the patch around each cell is than its centre [mm]
    (:func:`.features.rect_feature`, compiled: :func:`.kernels.rect_pair_features`)."""
    from headadapt_cli.headpose.features import COUNT_SCALE, EMPTY_MM, INV_COUNT_SCALE
    from headadapt_cli.headpose.kernels import rect_pair_features

    unit = np.ascontiguousarray(geom.unit_px(ri.fx, ri.z_m[v, u]), np.float32)
    return rect_pair_features(ri.ii, ri.width, ri.height, u.astype(np.float32) + 0.5,
                              v.astype(np.float32) + 0.5, unit, _BULGE, COUNT_SCALE,
                              INV_COUNT_SCALE, float(EMPTY_MM))


def estimate_frame(model: HeadPoseModel, depth: NDArray, intr: PinholeCamera, *,
                   keep_points: bool = False) -> HeadPoseEstimate:
    """Head pose ``T_cam_head`` in the depth image's optical frame, or no pose with a reason.

    ``depth`` (H, W) float metres (NaN or 0 = no return) or uint16 millimetres (0 = none).
    ``keep_points``: a refined estimate keeps the head's points and a sample of the votes.
    """
    forest, geom, params = model.forest, model.geometry, model.estimator
    ri = prepare(depth, intr)
    fg = foreground(ri, geom)
    s = params.coarse_stride
    cv, cu = np.nonzero(fg[::s, ::s])
    if cv.size == 0:
        return _none(f"no valid depth between {geom.z_min_m:g} and {geom.z_max_m:g} m")
    cv, cu = cv * s, cu * s
    if params.coarse_convex_mm > 0:
        bulge = _bulge_mm(ri, cv, cu, geom)
        keep = bulge >= params.coarse_convex_mm
        cv, cu = cv[keep], cu[keep]
        if cv.size == 0:
            return _none("no surface bulges like a head in the depth image")
    trees = np.arange(min(params.coarse_trees, forest.n_trees))
    centres, _, _ = _votes(forest, ri, cv, cu, geom, trees, params.coarse_p,
                           params.max_var_offset_m2 * 4)
    if len(centres) < 3:
        return _none("no head-like surface in the depth image")
    seed = densest_seed(centres, params.ms_radius_m * 2)
    c1, _ = mean_shift(centres, seed, params.roi_m / 2)
    z1 = float(c1[2])
    if z1 <= 0.05:
        return _none("no head-like surface in the depth image")
    # dense pass around the candidate
    step = max(1, int(round(ri.fx * params.fine_stride_m / z1)))
    u0, u1, v0, v1 = ri.box_around(c1, params.roi_m)
    if u0 >= u1 or v0 >= v1:
        return _none("head candidate outside the image")
    fv, fu = np.nonzero(fg[v0:v1:step, u0:u1:step])
    fv, fu = fv * step + v0, fu * step + u0
    pts = ri.points(fv, fu)
    near = ((pts - c1) ** 2).sum(1) < params.roi_m ** 2
    fv, fu = fv[near], fu[near]
    if fv.size == 0:
        return _none("no depth around the head candidate")
    fine = np.arange(min(params.fine_trees, forest.n_trees))
    centres, lf, _ = _votes(forest, ri, fv, fu, geom, fine, params.vote_p,
                            params.max_var_offset_m2)
    # with keep_points, a head with fewer votes is still fitted, then refused for its votes:
    # the session mode may find it on the person's own surface
    least = min(params.session_min_votes, params.min_votes) if keep_points else params.min_votes
    few = None
    if len(centres) < params.min_votes:
        few = f"too few head votes ({len(centres)} < {params.min_votes})"
        if len(centres) < least:
            return _none(few, len(centres))
    c, inside = mean_shift(centres, c1, params.ms_radius_m)
    n = int(inside.sum())
    if n < params.min_votes:
        few = few or f"too few head votes in the cluster ({n} < {params.min_votes})"
        if n < least:
            return _none(few, n)
    lf = lf[inside]
    var = forest.var_rot_rad2[lf]
    sure = var <= params.max_var_rot_rad2
    if sure.sum() < params.min_rot_votes:
        sure = np.argsort(var, kind="stable")[:params.min_rot_votes]
    q = rotvec_to_quat(forest.rotvec[lf[sure]].astype(float)).mean(0)
    R = absolute_rotation(c, quat_to_matrix(q / np.linalg.norm(q)))
    T_forest = np.concatenate([c, matrix_to_quat(R, orthonormal=True)])
    conf = float(min(1.0, n / (4.0 * params.min_votes)))
    if model.refine is None or model.shape is None:
        if few is not None:
            return _none(few, n)
        return HeadPoseEstimate(T_forest, n, conf, T_cam_head_forest=T_forest)
    every = max(1, n // params.max_support_votes)
    R_votes = absolute_rotation(c, rotvec_to_matrix(forest.rotvec[lf[::every]].astype(float)))
    return _refined(model, ri, fg, c, R, T_forest, n, conf, R_votes, keep_points, few)


#: at most this many head points and rotation votes kept per frame (``keep_points``)
KEEP_POINTS, KEEP_VOTES = 600, 64
#: a refused frame kept for the session mode keeps every ``CELLS_STEP``-th depth cell
CELLS_STEP = 2


def _refined(model: HeadPoseModel, ri: RangeImage, fg: NDArray, c: NDArray, R: NDArray,
             T_forest: NDArray, n: int, conf: float, R_votes: NDArray,
             keep_points: bool = False, few: str | None = None) -> HeadPoseEstimate:
    """The voted pose refined on the head shape model when the fit is good and near (step 4);
    ``few``: why the votes alone refuse the head (it is fitted for the session mode only)."""
    from headadapt_cli.headpose.refine import refine_head

    params = model.estimator
    shape, refine = model.shape, model.refine
    assert shape is not None and refine is not None  # estimate_frame refines only with both
    u0, u1, v0, v1 = ri.box_around(c, params.refine_radius_m)
    rv, ru = np.nonzero(fg[v0:v1, u0:u1])
    pts = ri.points(rv + v0, ru + u0)
    pts = pts[((pts - c) ** 2).sum(1) < params.refine_radius_m ** 2]
    if len(pts) < 50:
        if few is not None:
            return _none(few, n)
        return HeadPoseEstimate(T_forest, n, conf, T_cam_head_forest=T_forest)
    tol = max(params.shape_tolerance_m,
              params.shape_tolerance_per_m2 * float(np.median(pts[:, 2])) ** 2)
    flat = planar_fraction(pts, tol)
    if flat > params.max_planar_fraction:
        return _none(f"the surface at the voted head is flat ({100 * flat:.0f} % of its points "
                     f"on two planes > {100 * params.max_planar_fraction:.0f} %)", n)
    ball = sphere_fraction(pts, tol)
    if ball > params.max_sphere_fraction:
        return _none(f"the surface at the voted head is a ball ({100 * ball:.0f} % of its points "
                     f"on one sphere > {100 * params.max_sphere_fraction:.0f} %)", n)
    oval = quadric_fraction(pts, tol)
    if oval > params.max_quadric_fraction:
        return _none(f"the surface at the voted head is an ellipsoid ({100 * oval:.0f} % of its "
                     f"points on one quadric > {100 * params.max_quadric_fraction:.0f} %)", n)
    res = refine_head(shape, pts, R, c, refine, R_votes, ri, alternatives=keep_points)
    max_cost = params.refine_max_cost + params.refine_cost_per_vote * n
    shape_norm = float(np.linalg.norm(res.beta))
    loose = None
    if few is not None:             # refused for its votes, whatever the fit
        loose = few
    elif not (res.rms_m <= params.refine_max_rms_m and res.cost <= max_cost):
        loose = (f"the surface at the voted head does not fit a head (RMS "
                 f"{1000 * res.rms_m:.1f} mm, cost {res.cost:.2f}; at most "
                 f"{1000 * params.refine_max_rms_m:.1f} mm, {max_cost:.2f} for {n} votes)")
    elif shape_norm > params.max_shape_norm:
        loose = (f"the fitted shape is unlike any head ({shape_norm:.1f} standard deviations "
                 f"of the shape modes from the mean > {params.max_shape_norm:g})")
    if loose is not None and not keep_points:
        return _none(loose, n)

    # a frame refused for its loose fit keeps that reason, whatever else it would fail: the
    # other checks are not run for it (the session mode checks the surroundings again at the
    # pose it finds)
    reason = loose
    if reason is None and res.vote_support < params.min_vote_support:
        reason = (f"the fitted head's orientation agrees with too few rotation votes "
                  f"({100 * res.vote_support:.0f} % < {100 * params.min_vote_support:.0f} %)")
    elif reason is None:
        reason = surroundings_failure(shape, res.T_cam_head, res.scale, ri, c, params)
    ok = float(np.linalg.norm(res.T_cam_head[:3] - c)) <= params.refine_max_step_m
    kept: dict = {}
    if keep_points and ok:
        kept = {"points_cam_m": _evenly(pts, KEEP_POINTS).astype(np.float32),
                "R_votes": _evenly(R_votes, KEEP_VOTES).astype(np.float32),
                "T_alternatives": res.T_alternatives}
    if reason is not None:
        if not (keep_points and ok):
            return _none(reason, n)
        return HeadPoseEstimate(None, n, conf, reason, scale=res.scale,
                                T_cam_head_refused=res.T_cam_head,
                                cells_m=ri.coarse(CELLS_STEP), **kept)
    return HeadPoseEstimate(res.T_cam_head if ok else T_forest, n, conf,
                            T_cam_head_forest=T_forest, refined=ok, fit_rms_m=res.rms_m,
                            fit_cost=res.cost, scale=res.scale, **kept)


def _evenly(a: NDArray, n: int) -> NDArray:
    """At most ``n`` rows of ``a`` spread evenly over it."""
    return a[np.linspace(0, len(a) - 1, min(n, len(a))).astype(np.intp)]


def _spread(points_m: NDArray, max_points: int) -> NDArray:
    """Every k-th point, k = N // ``max_points`` (at least 1): between ``max_points`` and
    twice that many of N ≥ ``max_points`` points."""
    p = np.asarray(points_m, float)
    return p[::max(1, len(p) // max_points)]


def planar_fraction(points_m: NDArray, tolerance_m: float, n_planes: int = 2,
                    n_trials: int = 60, max_points: int = 400) -> float:
    """The fraction of ``points_m`` (N, 3) [m] (about ``max_points`` of them, :func:`_spread`)
    within ``tolerance_m`` of ``n_planes`` planes, each the best of ``n_trials`` planes through
    three of the points for the points the earlier ones left (the same draws every call:
    deterministic). A head's surface curves everywhere (about a third of its points near two
    planes, at most about 0.55); a box shows one to three planes."""
    p = _spread(points_m, max_points)
    if len(p) < 3:
        return 0.0
    tri = np.random.default_rng(0).integers(0, len(p), (n_trials, 3))
    a = p[tri[:, 0]]
    normal = np.cross(p[tri[:, 1]] - a, p[tri[:, 2]] - a)
    length = np.linalg.norm(normal, axis=1)
    good = length > 1e-12
    if not good.any():
        return 1.0                          # every triple on one line: no surface at all
    normal = normal[good] / length[good, None]
    near = np.abs(p @ normal.T - (a[good] * normal).sum(1)) < tolerance_m   # (points, planes)
    left = np.ones(len(p), bool)
    for _ in range(n_planes):
        k = int(np.argmax((near & left[:, None]).sum(0)))
        left &= ~near[:, k]
    return float(1.0 - left.mean())


def sphere_fraction(points_m: NDArray, tolerance_m: float, max_points: int = 400) -> float:
    """The fraction of ``points_m`` (N, 3) [m] (about ``max_points``, :func:`_spread`) within
    ``tolerance_m`` of the sphere fitted to them (linear least squares on |p|² = 2c·p + k):
    near 1 for a ball, at most about 0.7 for a head (nose, eye sockets, ears, chin)."""
    p = _spread(points_m, max_points)
    if len(p) < 4:
        return 0.0
    x, *_ = np.linalg.lstsq(np.c_[2.0 * p, np.ones(len(p))], (p * p).sum(1), rcond=None)
    c = x[:3]
    r = np.sqrt(max(float(x[3] + c @ c), 0.0))
    return float(np.mean(np.abs(np.linalg.norm(p - c, axis=1) - r) < tolerance_m))


def quadric_fraction(points_m: NDArray, tolerance_m: float, max_points: int = 400) -> float:
    """The fraction of ``points_m`` (N, 3) [m] (about ``max_points``, :func:`_spread`) within
    ``tolerance_m`` of the quadric fitted to them (linear least squares on
    ``q(p − p̄) = 1`` over the nine second- and first-order terms; the distance to first order,
    ``|q − 1| / |∇q|``): near 1 for an ellipsoid, a capsule's end or a rounded box, under about
    0.65 for a head (nose, eye sockets, chin, the neck below)."""
    p = _spread(points_m, max_points)
    if len(p) < 10:
        return 0.0
    x, y, z = (p - p.mean(0)).T
    A = np.stack([x * x, y * y, z * z, x * y, x * z, y * z, x, y, z], axis=1)
    k, *_ = np.linalg.lstsq(A, np.ones(len(p)), rcond=None)
    grad = np.stack([2 * k[0] * x + k[3] * y + k[4] * z + k[6],
                     2 * k[1] * y + k[3] * x + k[5] * z + k[7],
                     2 * k[2] * z + k[4] * x + k[5] * y + k[8]], axis=1)
    d = np.abs(A @ k - 1.0) / np.maximum(np.linalg.norm(grad, axis=1), 1e-12)
    return float(np.mean(d < tolerance_m))


#: Head-frame points [m] (at unit head scale) where a neck is: a disc of 2 cm radius below and
#: a little behind the head centre, 10–14 cm down.
_NECK_POINTS = np.array([[x, y, z] for z in (-0.10, -0.12, -0.14) for x in (-0.03, -0.01, 0.01)
                         for y in (-0.02, 0.0, 0.02)])


def neck_gap_fraction(T_cam_head: NDArray, scale: float, ri: DepthCells,
                      margin_m: float) -> float:
    """Of the neck points (:data:`_NECK_POINTS`, times ``scale``) of a head at ``T_cam_head``
    that project into the image onto a return, the fraction whose observed depth lies more than
    ``margin_m`` behind the point: a neck should be there or something in front of it (a hand,
    hair, a cup); only a head with nothing below it sees far behind. 0 when no point is seen
    (the neck outside the image, or no returns there)."""
    from headadapt_cli.headpose.kernels import carried_counts

    T, ri = np.asarray(T_cam_head, float), _compiled_cells(ri)
    _, n_seen, n_carried = carried_counts(T[:3], np.ascontiguousarray(quat_to_matrix(T[3:]).T),
                                          _NECK_POINTS * scale, ri.z_m, ri.fx, ri.fy, ri.cx,
                                          ri.cy, margin_m)
    if n_seen < 3:
        return 0.0
    return (n_seen - n_carried) / n_seen


#: Offsets [m] (at unit head scale) from the head centre along "down", to the side and along
#: the line of sight where a body must be: the torso 18-24 cm down, within 3 cm of the middle;
#: the shoulders 22-26 cm down, 12-15 cm to either side; each at the centre's depth and 3 cm
#: behind it.
_TORSO_OFFSETS = np.array([(down, side, back) for down in (0.18, 0.21, 0.24)
                           for side in (-0.03, 0.0, 0.03) for back in (0.0, 0.03)])
_SHOULDER_OFFSETS = np.array([(down, side, back) for down in (0.22, 0.26)
                              for side in (0.12, 0.15) for back in (0.0, 0.03)])
_MIRROR = np.array([1.0, -1.0, 1.0])


def _compiled_cells(ri: DepthCells) -> DepthCells:
    """``ri`` as the compiled checks read it: a frame's float32 cells as they are, the float16
    ones a refused frame keeps for the session mode as float32 (exactly; numba has no
    float16)."""
    return replace(ri, z_m=ri.z_m.astype(np.float32)) if ri.z_m.dtype == np.float16 else ri


def _carried(c: NDArray, axes: NDArray, offsets: NDArray, ri: DepthCells,
             margin_m: float) -> float | None:
    """Of the points ``c + offsets @ axes`` (``axes``: rows down, side, line of sight) that
    project into the image, the fraction whose observed depth is at most ``margin_m`` behind
    the point (a cell without a return does not carry); ``None`` when fewer than 4 do.
    ``ri``: cells as :func:`_compiled_cells` gives them."""
    from headadapt_cli.headpose.kernels import carried_counts

    n_in, _, n_carried = carried_counts(c, axes, np.ascontiguousarray(offsets, float), ri.z_m,
                                        ri.fx, ri.fy, ri.cx, ri.cy, margin_m)
    if n_in < 4:
        return None
    return n_carried / n_in


def body_support_fraction(T_cam_head: NDArray, scale: float, ri: DepthCells,
                          margin_m: float) -> float:
    """How well a body below a head at ``T_cam_head`` is seen: of the torso points
    (:data:`_TORSO_OFFSETS` times ``scale``) and of the points of the better seen shoulder
    (:data:`_SHOULDER_OFFSETS`, either side), the fraction that find a surface at most
    ``margin_m`` behind them or in front of them (:func:`_carried`), the smaller of the two; of
    two meanings of "down", the larger. Down is the image's down (a person sits or stands
    upright before the camera) or the head's own down, its -z axis, across the line of sight
    (a camera held rolled, a person lying). 1 when fewer than 4 torso points of either project
    into the image (the body is out of view: nothing to tell); a shoulder out of view likewise
    counts as seen (a body turned away shows its far shoulder behind the points)."""
    c = np.asarray(T_cam_head[:3], float)
    ray = c / np.linalg.norm(c)
    ri = _compiled_cells(ri)
    best = 0.0
    for down in (np.array([0.0, 1.0, 0.0]), -quat_to_matrix(T_cam_head[3:])[:, 2]):
        down = down - (down @ ray) * ray
        norm = float(np.linalg.norm(down))
        if norm < 1e-6:
            continue
        axes = np.stack([down / norm, np.cross(ray, down / norm), ray])
        torso = _carried(c, axes, _TORSO_OFFSETS * scale, ri, margin_m)
        if torso is None:
            return 1.0
        sides = [_carried(c, axes, o * scale, ri, margin_m)
                 for o in (_SHOULDER_OFFSETS, _SHOULDER_OFFSETS * _MIRROR)]
        shoulder = max(1.0 if x is None else x for x in sides)
        best = max(best, min(torso, shoulder))
    return best


def surroundings_failure(shape: HeadShapeModel, T_cam_head: NDArray, scale: float,
                         cells: DepthCells, c_m: NDArray, params: EstimatorParams) -> str | None:
    """Why a head at ``T_cam_head`` (``scale``) cannot be where it is fitted in a frame of depth
    ``cells``, or ``None``: it would hide surfaces seen behind it (:func:`see_through_fraction`
    over the cells within ``refine_radius_m`` of ``c_m``), nothing carries it
    (:func:`neck_gap_fraction`) or no body is below it (:func:`body_support_fraction`)."""
    cells = _compiled_cells(cells)          # once for the three checks
    box = cells.box_around(c_m, params.refine_radius_m)
    through = see_through_fraction(shape, T_cam_head, scale, cells, box, params.see_through_m)
    if through > params.max_see_through:
        return (f"the fitted head would hide surfaces seen behind it ({100 * through:.0f} % "
                f"of its cells > {100 * params.max_see_through:.0f} %)")
    gap = neck_gap_fraction(T_cam_head, scale, cells, params.neck_gap_m)
    if gap > params.max_neck_gap:
        return (f"nothing carries the fitted head ({100 * gap:.0f} % of the cells where "
                f"its neck must be show a surface {100 * params.neck_gap_m:.0f} cm or more "
                f"behind it > {100 * params.max_neck_gap:.0f} %)")
    body = body_support_fraction(T_cam_head, scale, cells, params.body_margin_m)
    if body < params.min_body_support:
        return (f"nothing carries the fitted head: no body below it ({100 * body:.0f} % of "
                f"the points where its torso and shoulders must be show a surface there "
                f"or in front < {100 * params.min_body_support:.0f} %)")
    return None


def see_through_fraction(shape: HeadShapeModel, T_cam_head: NDArray, scale: float,
                         ri: DepthCells, box: tuple[int, int, int, int], margin_m: float) -> float:
    """Of every second cell (of the half-resolution grid) in ``box`` = (u0, u1, v0, v1) whose ray
    passes through the fitted head (the point at the head centre's depth lies a centimetre
    inside it), the fraction whose observed depth lies more than ``margin_m`` behind that point:
    surfaces a head there would hide (cells without a return do not count, dark hair loses
    returns); 0 for an empty box. Compiled: :func:`.kernels.see_through_cells`."""
    from headadapt_cli.headpose.kernels import HALF_TO_FLOAT, see_through_cells

    u0, u1, v0, v1 = box
    if u0 >= u1 or v0 >= v1:
        return 0.0
    T = np.asarray(T_cam_head, float)
    ri = _compiled_cells(ri)
    return see_through_cells(ri.z_m, u0, u1, v0, v1, max(1, 2 // ri.step),
                             ri.fx, ri.fy, ri.cx, ri.cy, T[:3], quat_to_matrix(T[3:]), float(scale),
                             shape.taylor_bits(1), HALF_TO_FLOAT, shape.origin_m, shape.voxel_m,
                             shape.max_index, shape.voxel_strides, margin_m)
