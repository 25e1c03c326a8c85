"""Refinement of a head pose: the head's depth points fitted to the shape model's distance field.

Given points ``p`` (camera frame) near a first estimate, Gauss-Newton with robust
(Geman-McClure) weights minimises ``Σ w·(s·D(q; β))² + λ‖β‖²`` over the pose, a scale ``s`` of
the head (people's heads differ in size) and the shape coefficients ``β`` of
:class:`~headadapt_cli.headpose.shape.HeadShapeModel`, with ``q = s⁻¹·Rᵀ(p − t)``; points that
map outside the grid do not count. Updates: ``R ← R·exp(δω)``, ``t ← t + δt``,
``s ← s·exp(δs)`` (kept within ``scale_range``), ``β ← β + δβ``.

The fit is local, and the forest's rotation can be tens of degrees off on profile views, so
:func:`refine_head` first fits the mean shape (pose and scale only, few points) from a set of
starting rotations: the voted one and the vote with most votes near it (:func:`vote_mode`),
each turned about the head's vertical and lateral axes, and orientations spread over the pose
range; the ``n_candidates`` cheapest then get the full fit (scale and shape too) sampled at the
nearest voxels (the compiled :func:`~headadapt_cli.headpose.kernels.fit_nearest`). When the best
of them still costs more than ``retry_cost`` (a head the shape model fits loosely, where the
cheapest mean-shape fits often miss the true pose's basin), the next cheapest up to
``loose_candidates`` get the full fit too, and so do the best of a second search from a denser
grid of orientations (yaw, pitch and roll, a wider robust scale while ranking: a wider basin). A
candidate's score is its cost minus ``vote_weight`` times its :func:`vote_support` (capped at
``vote_cap``): the fraction of the forest's rotation votes that agree with it, evidence the
surface fit lacks on profile views, where a head turned the other way can fit the same surface
nearly as well; plus ``free_space_weight`` times its :func:`free_space_fraction`, the
symmetric half of the cost: the cost measures the data's points against the model, this the
fitted head (pose, scale and shape) against the rays of the depth image, where the camera
sees through it (a head fitted turned the wrong way puts its nose or chin where the camera sees
the wall). The best-scoring candidate is polished with trilinear sampling. Every fit runs in
a compiled kernel (:mod:`.kernels`: ``fit_nearest`` for the ranking and the full fits,
``fit_trilinear`` for the polish).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.geometry import matrix_to_quat
from headadapt_cli.headpose.frames import absolute_rotation, rotvec_to_matrix
from headadapt_cli.headpose.shape import HeadShapeModel

if TYPE_CHECKING:
    from headadapt_cli.headpose.features import RangeImage


@dataclass(frozen=True)
class RefineParams:
    """Fit settings. Full fit: ``iterations`` from the nearest voxels for each candidate, then
    ``trilinear_iterations`` with trilinear sampling for the best one; ``max_points``, modes
    ``n_modes`` with the prior weight ``shape_prior_m2`` [m²] (the squared residual that one
    unit of a mode's coefficient is worth); robust scale ``sigma_m`` [m]; damping; scale range.
    Starts: the voted rotation (and the mode of ``mode_samples`` votes, ``mode_angle_deg``)
    turned by every (``turn_yaw_deg``, ``turn_pitch_deg``) pair about the head's own axes, plus
    the line-of-sight orientations of every (``grid_yaw_deg``, ``grid_pitch_deg``) pair [deg],
    fitted (mean shape, nearest voxels) with ``start_points`` points for ``start_iterations``;
    the ``n_candidates`` cheapest go on to the full fit. When the best of those costs more than
    ``retry_cost`` (0: never), the next cheapest up to ``loose_candidates`` get the full fit
    too, and so do the ``retry_candidates`` best of a second search: the ``retry_grid_*``
    orientations ranked with ``retry_points`` points, ``retry_iterations`` and robust scale
    ``retry_sigma_m``. Candidates are scored by cost − ``vote_weight``·min(support,
    ``vote_cap``), the support counting votes within ``vote_angle_deg``, + ``free_space_weight``
    times the fraction of ``free_space_rays`` rays that pass through the fitted head
    ``free_space_m`` [m] or more before their surface (:func:`free_space_fraction`; only with
    the depth image). The best-scored ``n_alternatives`` of the other candidates, each more than
    ``alternative_deg`` from the chosen one and from each other, are kept for the session mode
    (:attr:`RefineResult.T_alternatives`).
    The free-space weight was chosen on widened frames of the training generator (seed 5150)
    and on its own frames (seeds 1001 and 6060). The candidate counts of a loose fit (20 of the
    33 starts, 12 of the second search's; 6 and 4 before) were chosen on the strongly widened
    sessions of the training generator (seed 4242, 240 frames), checked on seed 4343 and on
    its own frames (seeds 6060 and 7070): on heads the shape model fits loosely, the cheapest
    mean-shape fits of the ranking often do not hold the true pose's basin. A tight fit keeps
    ``n_candidates``: 20 for every frame cost a third more time on the generator's own
    frames. The second search's grid is 30° apart (90 orientations; 20° before, 189): on the
    strongly widened frames (seed 4242) the first pass took 16 % less time (33.3 → 27.9 ms a
    frame, same process), the session mode's frames more than 20° off 6.2 → 5.8 % (4242),
    12.6 → 12.5 % (4343), 3.1 → 2.2 % (time of flight, 5150), 0.9 % both (stereo, 6161), its
    mean error 12.0 → 11.0°, 12.0 → 12.8°, 5.7 → 5.9°, 5.8 → 6.3°; the generator's own frames
    (6060) unchanged; on the check set (4444, looked at after the choice) 3.4 → 4.7 % and 7.7
    → 8.1°. A grid without the rolled orientations (63), 60 ranking points or 5 iterations
    saved less or were worse on more sets."""

    iterations: int = 5
    trilinear_iterations: int = 2
    sigma_m: float = 0.006
    damping: float = 1e-6
    scale_range: tuple[float, float] = (0.85, 1.15)
    max_points: int = 200
    n_modes: int = 12
    shape_prior_m2: float = 5e-6
    turn_yaw_deg: tuple[float, ...] = (-30.0, 0.0, 30.0)
    turn_pitch_deg: tuple[float, ...] = (-25.0, 0.0, 25.0)
    grid_yaw_deg: tuple[float, ...] = (-60.0, -30.0, 0.0, 30.0, 60.0)
    grid_pitch_deg: tuple[float, ...] = (-30.0, 0.0, 30.0)
    mode_samples: int = 64
    mode_angle_deg: float = 30.0
    start_points: int = 60
    start_iterations: int = 4
    n_candidates: int = 6
    loose_candidates: int = 20
    retry_cost: float = 0.1
    retry_grid_yaw_deg: tuple[float, ...] = (-75.0, -45.0, -15.0, 15.0, 45.0, 75.0)
    retry_grid_pitch_deg: tuple[float, ...] = (-60.0, -30.0, 0.0, 30.0, 60.0)
    retry_grid_roll_deg: tuple[float, ...] = (-25.0, 0.0, 25.0)
    retry_sigma_m: float = 0.015
    retry_points: int = 100
    retry_iterations: int = 8
    retry_candidates: int = 12
    vote_weight: float = 0.5
    vote_cap: float = 0.4
    vote_angle_deg: float = 50.0
    free_space_weight: float = 1.0
    free_space_m: float = 0.01
    free_space_rays: int = 400
    n_alternatives: int = 4
    alternative_deg: float = 15.0


@dataclass(frozen=True)
class RefineResult:
    """Refined ``T_cam_head`` (7,), head ``scale``, shape coefficients ``beta``, robust RMS
    residual [m], inlier count, ``cost``: the mean Geman-McClure loss ``r²/(r² + σ²)`` over all
    points (1 for a point outside the model's grid), ``vote_support``: the fraction of the
    rotation votes that agree with the fit (:func:`vote_support`; NaN without votes), and
    ``T_alternatives`` (k, 7): the poses of the best-scored other candidates
    (:class:`RefineParams`), fitted with the nearest voxels, not polished."""

    T_cam_head: NDArray[np.float64]
    scale: float
    beta: NDArray[np.float64]
    rms_m: float
    n_inliers: int
    cost: float
    vote_support: float = float("nan")
    T_alternatives: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 7)))


@dataclass(frozen=True)
class _Fits:
    """Fits from S starts: ``R`` (S, 3, 3), ``t`` (S, 3), ``s`` (S,), ``beta`` (S, K), and per
    start ``cost``, ``rms`` [m], ``inliers``."""

    R: NDArray
    t: NDArray
    s: NDArray
    beta: NDArray
    cost: NDArray
    rms: NDArray
    inliers: NDArray


def _subsample(p: NDArray, n: int) -> NDArray:
    return p if len(p) <= n else p[np.linspace(0, len(p) - 1, n).astype(np.intp)]


def _kernel_fields(model: HeadShapeModel, n_modes: int
                   ) -> tuple[NDArray, NDArray, NDArray, float, NDArray, NDArray]:
    """The shape model's fields (the mean and ``n_modes`` modes) as the compiled kernels sample
    them at the nearest voxel: their table, the half-float decoding, the grid's origin [m],
    voxel [m], largest index and strides."""
    from headadapt_cli.headpose.kernels import HALF_TO_FLOAT

    return (model.taylor_bits(1 + n_modes), HALF_TO_FLOAT, model.origin_m, model.voxel_m,
            model.max_index, model.voxel_strides)


def fit_from(model: HeadShapeModel, points_cam: NDArray, R0: NDArray, t0: NDArray,
             s0: NDArray, n_modes: int, iterations: int, params: RefineParams,
             nearest: bool = False, beta0: NDArray | None = None) -> _Fits:
    """Gauss-Newton from S starts ``(R0 (S, 3, 3), t0 (S, 3), s0 (S,))`` on ``points_cam``
    (N, 3) [m], with the first ``n_modes`` shape modes from ``beta0`` (S, n_modes) (default 0)
    (module docstring); ``nearest``: fields sampled at the nearest voxels (cheaper, coarser),
    each start stopping on its own; trilinear: the starts stop together once every step is
    below 1e-5 (compiled kernels, :mod:`.kernels`)."""
    p = np.asarray(points_cam, float)
    R, t = np.array(R0, float), np.array(t0, float)
    s = np.array(s0, float)
    S, K = len(R), n_modes
    beta = np.zeros((S, K)) if beta0 is None else np.array(beta0, float)
    lo, hi = params.scale_range
    sig2 = params.sigma_m ** 2
    if nearest:
        from headadapt_cli.headpose.kernels import fit_nearest

        cost, rms, inliers = fit_nearest(p, R, t, s, beta, iterations, *_kernel_fields(model, K),
                                         sig2, params.damping, params.shape_prior_m2, lo, hi)
        return _Fits(R, t, s, beta, cost, rms, inliers)
    from headadapt_cli.headpose.kernels import fit_trilinear

    cost, rms, inliers = fit_trilinear(p, R, t, s, beta, iterations,
                                       model.fields.reshape(-1, model.fields.shape[3]),
                                       model.origin_m, model.voxel_m, model.max_index,
                                       model.voxel_strides, sig2, params.damping,
                                       params.shape_prior_m2, lo, hi)
    return _Fits(R, t, s, beta, cost, rms, inliers)


@lru_cache(maxsize=8)
def _turns(yaw_deg: tuple[float, ...], pitch_deg: tuple[float, ...],
           roll_deg: tuple[float, ...] = (0.0,)) -> NDArray:
    """(n, 3, 3) ``Rz(yaw)·Ry(pitch)·Rx(roll)`` of every triple [deg], read-only."""
    y, p, r = np.radians(np.array([(a, b, c) for a in yaw_deg for b in pitch_deg
                                   for c in roll_deg]).reshape(-1, 3)).T
    zero = np.zeros_like(y)
    out = (rotvec_to_matrix(np.stack([zero, zero, y], -1))
           @ rotvec_to_matrix(np.stack([zero, p, zero], -1))
           @ rotvec_to_matrix(np.stack([r, zero, zero], -1)))
    out.setflags(write=False)
    return out


def start_rotations(c_cam_m: NDArray, R_voted: NDArray, params: RefineParams) -> NDArray:
    """(S, 3, 3) starting ``R_cam_head`` for a head at ``c_cam_m``: the voted rotation turned
    about the head's z (yaw) and y (pitch) axes, and line-of-sight orientations over a grid."""
    out = [R_voted @ _turns(params.turn_yaw_deg, params.turn_pitch_deg)]
    if params.grid_yaw_deg and params.grid_pitch_deg:
        out.append(absolute_rotation(c_cam_m, _turns(params.grid_yaw_deg,
                                                     params.grid_pitch_deg)))
    R0 = np.concatenate(out)
    return R0 if len(R0) else np.array([R_voted])


def _take(f: _Fits, k) -> _Fits:
    return _Fits(*(getattr(f, n)[k] for n in _Fits.__dataclass_fields__))


def _join(a: _Fits, b: _Fits) -> _Fits:
    return _Fits(*(np.concatenate([getattr(a, n), getattr(b, n)])
                   for n in _Fits.__dataclass_fields__))


def vote_support(R_cam_head: NDArray, R_votes: NDArray, angle_deg: float) -> NDArray:
    """(S,) fraction of the rotation votes ``R_votes`` (M, 3, 3) within ``angle_deg`` of each
    of the rotations ``R_cam_head`` (S, 3, 3)."""
    if len(R_votes) == 0:
        return np.zeros(len(R_cam_head))
    S, M = len(R_cam_head), len(R_votes)
    tr = np.reshape(R_cam_head, (S, 9)) @ np.reshape(R_votes, (M, 9)).T      # traces of RᵀR_m
    return (tr > 1.0 + 2.0 * np.cos(np.radians(angle_deg))).mean(1)


def vote_mode(R_votes: NDArray, n_samples: int, angle_deg: float) -> NDArray:
    """The vote (3, 3), among ``n_samples`` spread over ``R_votes`` (M, 3, 3), with the most
    votes within ``angle_deg`` of it."""
    pick = R_votes[np.linspace(0, len(R_votes) - 1, min(n_samples, len(R_votes))).astype(int)]
    return pick[int(np.argmax(vote_support(pick, R_votes, angle_deg)))]


def _ranked(model: HeadShapeModel, p: NDArray, R0: NDArray, c: NDArray,
            params: RefineParams, n_points: int, iterations: int) -> _Fits:
    """Mean-shape fits (``n_points`` points, ``iterations``, ``params``; nearest voxels) from
    the starts ``R0`` at the head centre ``c``, cheapest first."""
    S = len(R0)
    ranked = fit_from(model, _subsample(p, n_points), R0, np.repeat(c[None], S, axis=0),
                      np.ones(S), 0, iterations, params, nearest=True)
    return _take(ranked, np.argsort(ranked.cost, kind="stable"))


def _full(model: HeadShapeModel, p: NDArray, starts: _Fits, params: RefineParams) -> _Fits:
    """Full fits (pose, scale and shape; ``params``' settings, nearest voxels) from ``starts``."""
    K = min(params.n_modes, model.n_modes)
    return fit_from(model, _subsample(p, params.max_points), starts.R, starts.t, starts.s, K,
                    params.iterations, params, nearest=True)


#: half the side of the box of cells the free-space term looks along [m] (a head's size)
FREE_SPACE_BOX_M = 0.12


@dataclass(frozen=True)
class _Rays:
    """The rays of the free-space term: directions at unit z (M, 3), the observed surface's
    depth along them (M,) [m] and ``margin_m`` [m]."""

    ray: NDArray
    z_obs: NDArray
    margin_m: float


def _free_space_rays(depth: RangeImage, box: tuple[int, int, int, int], margin_m: float,
                     n_rays: int) -> _Rays:
    """About ``n_rays`` rays of the cells with a return in ``box`` = (u0, u1, v0, v1)."""
    u0, u1, v0, v1 = box
    v, u = np.mgrid[v0:v1, u0:u1]
    v, u = v.ravel(), u.ravel()
    z_obs = depth.z_m[v, u].astype(float)
    seen = np.isfinite(z_obs)
    v, u, z_obs = v[seen], u[seen], z_obs[seen]
    k = max(1, len(z_obs) // n_rays)
    v, u, z_obs = v[::k], u[::k], z_obs[::k]
    ray = np.stack([(u - depth.cx) / depth.fx, (v - depth.cy) / depth.fy, np.ones(len(u))], -1)
    return _Rays(ray, z_obs, margin_m)


def free_space_fraction(model: HeadShapeModel, f: _Fits, depth: RangeImage,
                        box: tuple[int, int, int, int], margin_m: float,
                        n_rays: int) -> NDArray:
    """(S,) for each fit of ``f`` (pose, scale and shape): of about ``n_rays`` cells with a
    return in ``box`` = (u0, u1, v0, v1) of ``depth``, the fraction whose ray passes through the
    fitted head more than ``margin_m`` before the observed surface: at the head centre's depth
    with the surface seen farther behind, or at the observed point brought ``margin_m`` nearer
    the camera. Where the camera sees through the fitted head: the symmetric half of the fit's
    cost, which measures the data against the model (a head turned the wrong way puts its nose
    or chin where the camera sees the wall)."""
    return _through(model, f, _free_space_rays(depth, box, margin_m, n_rays))


def _through(model: HeadShapeModel, f: _Fits, rays: _Rays) -> NDArray:
    """(S,) :func:`free_space_fraction` of each fit of ``f`` along ``rays``."""
    if len(rays.z_obs) == 0:
        return np.zeros(len(f.R))
    from headadapt_cli.headpose.kernels import through_fits

    return through_fits(rays.ray, rays.z_obs, rays.margin_m, np.ascontiguousarray(f.R, float),
                        np.ascontiguousarray(f.t, float), np.ascontiguousarray(f.s, float),
                        np.ascontiguousarray(f.beta, float),
                        *_kernel_fields(model, f.beta.shape[1]))


def refine_head(model: HeadShapeModel, points_cam: NDArray, R_voted: NDArray,
                c_voted: NDArray, params: RefineParams = RefineParams(),
                R_votes: NDArray | None = None, depth: RangeImage | None = None,
                alternatives: bool = False) -> RefineResult:
    """Fit ``points_cam`` (N, 3) [m] from the voted pose; ``R_votes`` (M, 3, 3) the forest's
    rotation votes ``R_cam_head``; ``depth`` the frame's range image, for the free-space term
    of the score (module docstring); ``alternatives``: keep the other candidates
    (:attr:`RefineResult.T_alternatives`, for the session mode; none otherwise)."""
    p = np.asarray(points_cam, float)
    c = np.asarray(c_voted, float)
    R_votes = np.zeros((0, 3, 3)) if R_votes is None else np.asarray(R_votes, float)
    rays = None
    if depth is not None and params.free_space_weight > 0:
        rays = _free_space_rays(depth, depth.box_around(c, FREE_SPACE_BOX_M),
                                params.free_space_m, params.free_space_rays)

    def partial(f: _Fits) -> NDArray:
        """The score without its free-space term."""
        support = vote_support(f.R, R_votes, params.vote_angle_deg)
        return f.cost - params.vote_weight * np.minimum(support, params.vote_cap)

    through: dict[int, float] = {}      # free-space fraction of candidate i of ``cand``

    def in_order(f: _Fits, part: NDArray) -> Iterator[int]:
        def free(idx: NDArray) -> NDArray:
            assert rays is not None
            new = [int(i) for i in idx if int(i) not in through]
            if new:
                through.update(zip(new, _through(model, _take(f, np.array(new)), rays)))
            return np.array([through[int(i)] for i in idx])
        return _in_score_order(part, None if rays is None else free,
                               params.free_space_weight)

    R0 = start_rotations(c, np.asarray(R_voted, float), params)
    if params.mode_samples and len(R_votes):
        R_mode = vote_mode(R_votes, params.mode_samples, params.mode_angle_deg)
        R0 = np.concatenate([R0, R_mode @ _turns(params.turn_yaw_deg, params.turn_pitch_deg)])
    ranked = _ranked(model, p, R0, c, params, params.start_points, params.start_iterations)
    first = max(1, params.n_candidates)
    cand = _full(model, p, _take(ranked, slice(0, first)), params)
    part = partial(cand)
    order = in_order(cand, part)
    k = next(order)
    if params.retry_cost > 0 and cand.cost[k] > params.retry_cost:
        # a loose fit: the next of the ranked starts too, and a denser grid of orientations
        wide = absolute_rotation(c, _turns(params.retry_grid_yaw_deg, params.retry_grid_pitch_deg,
                                           params.retry_grid_roll_deg))
        grid = _ranked(model, p, wide, c, replace(params, sigma_m=params.retry_sigma_m),
                       params.retry_points, params.retry_iterations)
        starts = _join(_take(ranked, slice(first, params.loose_candidates)),   # may be none
                       _take(grid, slice(0, max(1, params.retry_candidates))))
        more = _full(model, p, starts, params)
        cand = _join(cand, more)        # the first candidates keep their indices
        part = np.concatenate([part, partial(more)])       # a fit's score is its own alone
        order = in_order(cand, part)
        k = next(order)
    best = _take(cand, slice(k, k + 1))
    others = _alternatives(cand, k, order, params) if alternatives else np.zeros((0, 7))
    f = fit_from(model, _subsample(p, params.max_points), best.R, best.t, best.s,
                 best.beta.shape[1], params.trilinear_iterations, params, beta0=best.beta)
    support = vote_support(f.R, R_votes, params.vote_angle_deg)[0] if len(R_votes) else np.nan
    return RefineResult(np.concatenate([f.t[0], matrix_to_quat(f.R[0], orthonormal=True)]),
                        float(f.s[0]),
                        f.beta[0].copy(), float(f.rms[0]), int(f.inliers[0]), float(f.cost[0]),
                        float(support), others)


def _in_score_order(partial: NDArray, free_space: Callable[[NDArray], NDArray] | None,
                    weight: float) -> Iterator[int]:
    """The candidates' indices by their score ``partial + weight·free_space(i)``, best first
    (ties by index), as :func:`numpy.argsort` of all the scores would give them. The free-space
    fraction is never negative, so a candidate whose partial score is above a score already
    known cannot come before that one: ``free_space`` (of an array of indices) is asked only of
    the candidates whose partial score is not above the best score known when the order
    reaches them, in one call for all of those (a few of the 6-32, where it cost a fifth of a
    frame for every one)."""
    by_partial = np.argsort(partial, kind="stable")
    if free_space is None:
        yield from (int(i) for i in by_partial)
        return
    known: list[tuple[float, int]] = []                  # a heap of (score, index)
    j, n = 0, len(by_partial)
    while j < n or known:
        if known and (j == n or known[0] < (float(partial[by_partial[j]]), int(by_partial[j]))):
            yield heapq.heappop(known)[1]
            continue
        bound = known[0][0] if known else float(partial[by_partial[j]])
        end = j + 1
        while end < n and float(partial[by_partial[end]]) <= bound:
            end += 1
        idx = by_partial[j:end]
        for i, f in zip(idx, free_space(idx)):
            heapq.heappush(known, (float(partial[i] + weight * f), int(i)))
        j = end


def _alternatives(cand: _Fits, chosen: int, order: Iterator[int],
                  params: RefineParams) -> NDArray:
    """Poses (k, 7) of the best-scored candidates after the ``chosen`` one (``order``: the
    others, best first), each more than ``alternative_deg`` from the chosen one and from those
    before it, at most ``n_alternatives``."""
    # trace(R_jᵀ·R_i) below 1 + 2·cos(angle) means farther apart than the angle
    least = 1.0 + 2.0 * np.cos(np.radians(params.alternative_deg))
    kept = [chosen]
    for i in order:
        if len(kept) > params.n_alternatives:
            break
        if not (np.einsum("ij,bij->b", cand.R[i], cand.R[kept]) >= least).any():
            kept.append(i)
    k = np.asarray(kept[1:], np.intp)
    if not len(k):
        return np.zeros((0, 7))
    return np.concatenate([cand.t[k], matrix_to_quat(cand.R[k], orthonormal=True)], axis=1)
