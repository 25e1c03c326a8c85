"""Session mode: every frame fitted again to the person's own head surface, built from the session.

Offline, all frames of a session are at hand. The first pass (:func:`.estimate.estimate_frame`
with ``keep_points``) gives each frame a pose, its head points and a sample of its rotation
votes. Then:

1. **Confident frames**: refined, fit RMS at most ``confident_rms_m``.
2. **Segments** (:func:`split_segments`): one person at a time. A surface is registered (4) from
   the first ``probe_frames`` confident frames of a segment; the later confident frames are
   fitted to it in time order, each scored by its fit's RMS over its own first-pass fit's RMS
   (the same points, the same depth noise: about 1-1.6 for the same person, 2-3 for another);
   where the median score of ``split_run`` successive frames exceeds ``split_ratio``, a new
   segment (another person) starts at the first of them above it. Frames that overlap the
   probe's surface too little (fewer than ``min_inliers`` paired: a side it has not seen) do not
   count.
3. **The person's surface** (:func:`build_surface`): the points of a segment's confident frames,
   brought into the head frame by their poses, averaged per ``voxel_m`` voxel (voxels seen by
   fewer than ``min_voxel_frames`` frames dropped), with normals from their neighbours
   (:class:`scipy.spatial.cKDTree`).
4. **Groupwise registration** (:func:`register`, at least ``min_register_frames`` confident
   frames): the first-pass poses are each a few degrees off (more on heads the shape model does
   not fit), so a surface fused with them is blurred. Rounds, coarse to fine (the
   ``coarse_rounds``' larger voxels, Cauchy scales and farthest pairs, then one round at the
   second pass's own), each fuse the surface from the confident frames' current poses and fit
   each frame to it once (:func:`fit_surface` from its current pose, ``round_icp_points`` points,
   ``round_icp_iterations`` steps; the move kept under the checks of 5 with the round's RMS
   limit), so that the frames become consistent with each other and the surface sharpens. Each
   half of the frames (alternate frames) is fitted to the surface of the other half: a frame
   fitted to a surface holding its own points stays where it is. Fitted to a surface they built
   themselves the frames could drift together: after each round one head-frame transform for
   the whole segment (:func:`_anchor`) brings the robust mean of the changes
   ``(first-pass pose)⁻¹·(new pose)`` back to the identity (the first-pass errors average out
   over a segment; a constant error of the first pass stays).
5. **Second pass** (:func:`_refit`): each frame with a first-pass pose, confident or not, is
   fitted to its segment's registered surface (finest voxel), robust point-to-plane ICP (Cauchy
   weights of scale ``sigma_m``, each point paired with the surface point nearest its
   ``lookup_cell_m`` cell, pairs farther than ``max_pair_m`` left out), from its own first-pass
   pose and, for a confident frame, from its registered pose (its own, moved by the rounds).
   When neither fit is tight (RMS above ``retry_rms_m``) or acceptable, it is fitted again from
   the first-pass pose turned by each of ``start_turns_deg`` (yaw about the head's vertical axis,
   pitch about its lateral one: a grossly wrong first pass); such a fit counts only when it fits
   tighter and at less robust cost than the frame's own (where the surface barely covers the
   view, the crown, a fit slides onto more of the surface at a worse residual). Acceptable: moved
   less than ``max_turn_deg`` / ``max_shift_m`` from the first pass, RMS ≤ ``max_rms_m`` over at
   least ``min_inliers`` of the points, and at least ``min_vote_support`` of the frame's
   rotation votes agree (as in the first pass, this rejects a head fitted turned the other way).
   The acceptable fit of least robust cost replaces the first-pass pose; with none, the frame
   keeps its first-pass pose. No frame uses another frame's pose, only the shared surface and its
   head frame.

The settings were chosen on sessions of the training generator only: its own frames (seed
90210, 6 people x 30 frames; also with their first-pass rotations turned 10-15° at random) and
widened ones (:mod:`.widen`, seeds 5150 and 6161, 8 people x 30 frames, one widened head and
one camera per session); never on the held-out family.

With fewer than ``min_confident`` confident frames a segment keeps its first-pass poses.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.geometry import matrix_to_quat, quat_mean, quat_to_matrix, rotation_distance
from headadapt_cli.headpose.frames import rotvec_to_matrix
from headadapt_cli.headpose.refine import vote_support

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

    from headadapt_cli.headpose.estimate import HeadPoseEstimate

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Round:
    """One round of the groupwise registration: voxel size, Cauchy scale, farthest pair and the
    largest RMS of a fit that moves a frame [m]."""

    voxel_m: float
    sigma_m: float
    max_pair_m: float
    max_rms_m: float


@dataclass(frozen=True)
class SessionParams:
    """Settings of the session mode (module docstring)."""

    confident_rms_m: float = 0.0028
    min_confident: int = 8
    probe_frames: int = 12
    split_ratio: float = 2.0
    split_run: int = 5
    voxel_m: float = 0.003
    min_voxel_frames: int = 2
    normal_neighbours: int = 12
    icp_points: int = 300
    icp_iterations: int = 6
    sigma_m: float = 0.004
    max_pair_m: float = 0.015
    lookup_cell_m: float = 0.006
    max_rms_m: float = 0.004
    min_inliers: float = 0.6
    max_turn_deg: float = 40.0
    max_shift_m: float = 0.03
    vote_angle_deg: float = 50.0
    min_vote_support: float = 0.08
    start_turns_deg: tuple[tuple[float, float], ...] = ((30.0, 0.0), (-30.0, 0.0), (0.0, 30.0),
                                                        (0.0, -30.0))
    retry_rms_m: float = 0.0025
    coarse_rounds: tuple[Round, ...] = (
        Round(0.006, 0.008, 0.025, 0.008), Round(0.006, 0.008, 0.025, 0.008),
        Round(0.006, 0.008, 0.025, 0.008), Round(0.004, 0.005, 0.018, 0.006),
        Round(0.003, 0.004, 0.015, 0.004))
    min_register_frames: int = 10
    round_icp_points: int = 150
    round_icp_iterations: int = 3
    anchor_scale_deg: float = 10.0
    anchor_iterations: int = 3


@dataclass(frozen=True, eq=False)
class HeadSurface:
    """A person's head surface in the head frame: points (n, 3) [m], unit normals (n, 3), the
    number of frames that saw each point, the nearest-point index, and a lookup grid of cells
    ``cell_m`` from ``origin_m``: the surface point nearest each cell's centre (-1: none within
    ``max_pair_m`` plus a cell), cheaper than a tree query for each ICP step when many frames
    are fitted to the surface; without the grid (``nearest`` None: a surface of one round of the
    registration, fitted once by each of its frames) each point is paired with its nearest
    surface point within ``max_pair_m``."""

    points_m: NDArray[np.float64]
    normals: NDArray[np.float64]
    n_seen: NDArray[np.int64]
    tree: cKDTree
    origin_m: NDArray[np.float64]
    cell_m: float
    nearest: NDArray[np.int32] | None
    max_pair_m: float

    def lookup(self, q: NDArray) -> NDArray[np.intp]:
        """Index of a surface point near each head-frame point of ``q`` (n, 3) (-1: none)."""
        if self.nearest is None:
            _, j = self.tree.query(q, distance_upper_bound=self.max_pair_m)
            return np.where(j < len(self.points_m), j, -1)
        i = np.floor((q - self.origin_m) * (1.0 / self.cell_m)).astype(np.intp)
        s = self.nearest.shape
        inside = ((i >= 0) & (i < s)).all(1)
        out = np.full(len(q), -1, np.intp)
        ii = i[inside]
        out[inside] = self.nearest.ravel()[(ii[:, 0] * s[1] + ii[:, 1]) * s[2] + ii[:, 2]]
        return out


@dataclass(frozen=True)
class SurfaceFit:
    """A frame fitted to a surface: ``T_cam_head`` (7,), inlier RMS [m], inlier fraction and
    the robust cost over all the points fitted (mean of ``log(1 + r²/σ²)``, a point without a
    pair counted at ``max_pair_m``): what the starts of a frame are compared by."""

    T_cam_head: NDArray[np.float64]
    rms_m: float
    inliers: float
    cost: float = float("inf")


def _R_t(T: NDArray) -> tuple[NDArray, NDArray]:
    return quat_to_matrix(np.asarray(T[3:], float)), np.asarray(T[:3], float)


def head_points(est: HeadPoseEstimate) -> NDArray:
    """The frame's kept head points in its first-pass head frame (n, 3) [m]."""
    assert est.T_cam_head is not None and est.points_cam_m is not None
    R, t = _R_t(est.T_cam_head)
    return (np.asarray(est.points_cam_m, float) - t) @ R


def build_surface(estimates: list[HeadPoseEstimate], params: SessionParams, grid: bool = True
                  ) -> HeadSurface | None:
    """The surface fused from ``estimates`` (module docstring, 3), with its lookup grid unless
    ``grid`` is off, or ``None`` with too few points."""
    from scipy.ndimage import binary_dilation
    from scipy.spatial import cKDTree

    keys, pts, frame = [], [], []
    for k, e in enumerate(estimates):
        q = head_points(e)
        pts.append(q)
        keys.append(np.floor(q / params.voxel_m).astype(np.int64))
        frame.append(np.full(len(q), k))
    if not pts:
        return None
    P, key, fr = np.concatenate(pts), np.concatenate(keys), np.concatenate(frame)
    key -= key.min(0)
    span = key.max(0) + 1                       # one integer per voxel: a 1-D unique is faster
    _, inv = np.unique((key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2],
                       return_inverse=True)
    n_vox = int(inv.max()) + 1
    count = np.bincount(inv, minlength=n_vox)
    mean = np.stack([np.bincount(inv, P[:, j], n_vox) for j in range(3)], 1) / count[:, None]
    seen = np.bincount(np.unique(inv * len(estimates) + fr) // len(estimates), minlength=n_vox)
    keep = seen >= params.min_voxel_frames
    mean, seen = mean[keep], seen[keep]
    if len(mean) < 4 * params.normal_neighbours:
        return None
    tree = cKDTree(mean)
    _, nb = tree.query(mean, params.normal_neighbours)
    X = mean[nb] - mean[nb].mean(1, keepdims=True)
    _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", X, X))
    normals = vec[:, :, 0]
    cell = params.lookup_cell_m
    origin = mean.min(0) - params.max_pair_m
    if not grid:
        return HeadSurface(mean, normals, seen.astype(np.int64), tree, origin, cell, None,
                           params.max_pair_m)
    shape = tuple(np.ceil((mean.max(0) + params.max_pair_m - origin) / cell).astype(int))
    # only the cells within reach of a surface point are looked up (most of the box is not)
    occupied = np.zeros(shape, bool)
    occupied[tuple(np.floor((mean - origin) / cell).astype(np.intp).T)] = True
    reach = binary_dilation(occupied, np.ones((3, 3, 3), bool),
                            iterations=int(np.ceil(params.max_pair_m / cell)) + 1)
    cells = np.argwhere(reach)
    _, near = tree.query(origin + (cells + 0.5) * cell,
                         distance_upper_bound=params.max_pair_m + cell)
    nearest = np.full(shape, -1, np.int32)
    nearest[tuple(cells.T)] = np.where(near < len(mean), near, -1)
    return HeadSurface(mean, normals, seen.astype(np.int64), tree, origin, cell, nearest,
                       params.max_pair_m)


def fit_surface(surface: HeadSurface, points_cam_m: NDArray, T0: NDArray,
                params: SessionParams) -> SurfaceFit:
    """Robust point-to-plane ICP of ``points_cam_m`` (n, 3) to ``surface`` from ``T0`` (7,)
    (module docstring, 4)."""
    p = np.asarray(points_cam_m, float)
    if len(p) > params.icp_points:
        p = p[np.linspace(0, len(p) - 1, params.icp_points).astype(np.intp)]
    R, t = _R_t(T0)
    s2, pair2 = params.sigma_m ** 2, params.max_pair_m ** 2
    P, N = surface.points_m, surface.normals
    for it in range(params.icp_iterations + 1):
        q = (p - t) @ R
        j = surface.lookup(q)
        idx = np.flatnonzero(j >= 0)
        jj = j[idx]
        diff = q[idx] - P[jj]
        near = np.einsum("ij,ij->i", diff, diff) < pair2
        if np.count_nonzero(near) < 6:
            return SurfaceFit(np.concatenate([t, matrix_to_quat(R)]), np.inf, 0.0)
        qo, jj, diff = q[idx[near]], jj[near], diff[near]
        n = N[jj]
        r = np.einsum("ij,ij->i", diff, n)
        w = 1.0 / (1.0 + r * r / s2)
        if it == params.icp_iterations:
            rms = float(np.sqrt((w * r * r).sum() / w.sum()))
            cost = float((np.log1p(r * r / s2).sum()
                          + (len(q) - len(r)) * np.log1p(pair2 / s2)) / len(q))
            return SurfaceFit(np.concatenate([t, matrix_to_quat(R)]), rms, len(r) / len(q), cost)
        J = np.empty((len(r), 6))                  # d r / d (ω, δ) of q' = q + ω×q + δ
        J[:, 0] = qo[:, 1] * n[:, 2] - qo[:, 2] * n[:, 1]
        J[:, 1] = qo[:, 2] * n[:, 0] - qo[:, 0] * n[:, 2]
        J[:, 2] = qo[:, 0] * n[:, 1] - qo[:, 1] * n[:, 0]
        J[:, 3:] = n
        Jw = J.T * w
        x = -np.linalg.solve(Jw @ J + 1e-9 * np.eye(6), Jw @ r)
        dR = rotvec_to_matrix(x[:3])
        R, t = R @ dR.T, t - R @ dR.T @ x[3:]
    raise AssertionError("unreachable")


def _confident(e: HeadPoseEstimate, params: SessionParams) -> bool:
    return (e.found and e.refined and e.points_cam_m is not None
            and e.fit_rms_m <= params.confident_rms_m)


def split_segments(estimates: list[HeadPoseEstimate], params: SessionParams) -> list[int]:
    """Indices where segments start (the first is 0): module docstring, 2."""
    conf = [k for k, e in enumerate(estimates) if _confident(e, params)]
    starts = [0]
    i = 0
    while i < len(conf):
        probe = conf[i:i + params.probe_frames]
        surface = register([estimates[k] for k in probe], params)[1]
        ratios: list[float] = []
        scored: list[int] = []
        j = i + len(probe)
        split_at = None
        while surface is not None and j < len(conf):
            e = estimates[conf[j]]
            assert e.T_cam_head is not None and e.points_cam_m is not None
            f = fit_surface(surface, e.points_cam_m, e.T_cam_head, params)
            if f.inliers < params.min_inliers:       # a view the probe did not see: no evidence
                j += 1
                continue
            ratios.append(f.rms_m / max(e.fit_rms_m, 1e-4))
            scored.append(j)
            window = ratios[-params.split_run:]
            if len(window) == params.split_run and np.median(window) > params.split_ratio:
                first = next(k for k, r in enumerate(window) if r > params.split_ratio)
                split_at = scored[-params.split_run + first]
                break
            j += 1
        if split_at is None:
            break
        log.info("session: the head surface stops fitting at frame %d (the median of %d "
                 "frames fits more than %.2f times worse than their own first pass): a new "
                 "segment", conf[split_at], params.split_run, params.split_ratio)
        starts.append(conf[split_at])
        i = split_at
    return starts


def _pose(R: NDArray, t: NDArray) -> NDArray:
    return np.concatenate([t, matrix_to_quat(R)])


def _accept(e: HeadPoseEstimate, f: SurfaceFit, R_from: NDArray, t_from: NDArray,
            params: SessionParams) -> bool:
    """Whether fit ``f`` of frame ``e`` is close to the pose it is checked against (``R_from``,
    ``t_from``), tight, covers enough of the points and keeps enough of the frame's rotation
    votes (module docstring, 4)."""
    R1, t1 = _R_t(f.T_cam_head)
    if not ((np.trace(R_from.T @ R1) - 1.0) / 2.0 >= np.cos(np.radians(params.max_turn_deg))
            and np.linalg.norm(t1 - t_from) <= params.max_shift_m
            and f.rms_m <= params.max_rms_m and f.inliers >= params.min_inliers):
        return False
    if e.R_votes is None or not len(e.R_votes):
        return True
    return bool(vote_support(R1[None], np.asarray(e.R_votes, float), params.vote_angle_deg)[0]
                >= params.min_vote_support)


def _refit(e: HeadPoseEstimate, surface: HeadSurface, params: SessionParams,
           T_registered: NDArray | None = None) -> HeadPoseEstimate | None:
    """Frame ``e`` fitted to ``surface`` from its first-pass pose, its registered pose
    ``T_registered`` (a confident frame) and, when those fit loosely, that first-pass pose
    turned by each of ``start_turns_deg``; ``None`` when no fit is acceptable (module
    docstring, 5)."""
    assert e.T_cam_head is not None and e.points_cam_m is not None
    R0, t0 = _R_t(e.T_cam_head)
    starts = [_pose(R0 @ rotvec_to_matrix(np.array([0.0, 0.0, np.radians(yaw)]))
                    @ rotvec_to_matrix(np.array([0.0, np.radians(pitch), 0.0])), t0)
              for yaw, pitch in ((0.0, 0.0),) + params.start_turns_deg]
    own = fit_surface(surface, e.points_cam_m, starts[0], params)
    best = own if _accept(e, own, R0, t0, params) else None
    if T_registered is not None:        # a confident frame: also from its registered pose
        f = fit_surface(surface, e.points_cam_m, T_registered, params)
        if _accept(e, f, R0, t0, params) \
                and (best is None or f.cost < best.cost):
            best = own = f
    if best is None or best.rms_m > params.retry_rms_m:
        for T_start in starts[1:]:
            f = fit_surface(surface, e.points_cam_m, T_start, params)
            # a turned start must fit the frame's points tighter than its own pose did, and at
            # less cost: where the surface barely covers the view (the crown), a fit can slide
            # onto more of the surface at a worse residual
            if f.rms_m < own.rms_m and f.cost < min(own.cost, np.inf if best is None
                                                    else best.cost) \
                    and _accept(e, f, R0, t0, params):
                best = f
    return None if best is None else replace(e, T_cam_head=best.T_cam_head, fit_rms_m=best.rms_m)


def _anchor(T0: NDArray, T: NDArray, params: SessionParams) -> NDArray:
    """The one head-frame transform ``G`` (7,) of a segment such that ``T·G⁻¹`` has a robust
    mean of ``T0⁻¹·T·G⁻¹`` equal to the identity: the weighted chordal mean of the frames'
    changes ``T0⁻¹·T`` (n, 7) (their rotation and head-frame shift), reweighted by a Cauchy
    weight of scale ``anchor_scale_deg`` of each change's angle from the mean."""
    R0, R = quat_to_matrix(T0[:, 3:]), quat_to_matrix(T[:, 3:])
    dR = np.einsum("nji,njk->nik", R0, R)
    dt = np.einsum("nji,nj->ni", R0, T[:, :3] - T0[:, :3])
    q = matrix_to_quat(dR)
    w = np.ones(len(q))
    for _ in range(params.anchor_iterations):
        mean = quat_mean(q, w)
        ang = np.degrees(rotation_distance(q, mean[None]))
        w = 1.0 / (1.0 + (ang / params.anchor_scale_deg) ** 2)
    mean = quat_mean(q, w)
    return np.concatenate([(w[:, None] * dt).sum(0) / w.sum(), mean])


def register(estimates: list[HeadPoseEstimate], params: SessionParams
             ) -> tuple[list[HeadPoseEstimate], HeadSurface | None]:
    """Groupwise registration of a segment's confident frames (module docstring, 4): their
    estimates with the registered poses, and the surface fused from them at the last round's
    voxel size (``None`` with too few points). Fewer than ``min_register_frames`` frames are not
    moved (halves of so few frames cover too little of the head to fit to)."""
    if len(estimates) < params.min_register_frames:
        return list(estimates), build_surface(estimates, params)
    T0 = np.array([e.T_cam_head for e in estimates], float)
    cur = list(estimates)
    rounds = params.coarse_rounds + (Round(params.voxel_m, params.sigma_m, params.max_pair_m,
                                           params.max_rms_m),)
    for k, rnd in enumerate(rounds):
        p = replace(params, voxel_m=rnd.voxel_m, sigma_m=rnd.sigma_m, max_pair_m=rnd.max_pair_m,
                    icp_points=params.round_icp_points,
                    icp_iterations=params.round_icp_iterations)
        # each half of the frames is fitted to the surface of the other half: fitted to a
        # surface holding its own points, a frame is held where it is
        odd, even = (build_surface(cur[1::2], p, grid=False),
                     build_surface(cur[0::2], p, grid=False))
        if odd is None or even is None:
            break
        halves = (odd, even)
        moved = 0
        for i, e in enumerate(cur):
            assert e.T_cam_head is not None and e.points_cam_m is not None
            f = fit_surface(halves[i % 2], e.points_cam_m, e.T_cam_head, p)
            R0, t0 = _R_t(T0[i])
            if _accept(e, f, R0, t0, replace(p, max_rms_m=rnd.max_rms_m)):
                cur[i] = replace(e, T_cam_head=f.T_cam_head)
                moved += 1
        T = np.array([e.T_cam_head for e in cur], float)
        G = _anchor(T0, T, params)
        RG, tG = _R_t(G)
        T_new = []
        for Ti in T:
            R, t = _R_t(Ti)
            T_new.append(_pose(R @ RG.T, t - R @ RG.T @ tG))
        cur = [replace(e, T_cam_head=Ti) for e, Ti in zip(cur, T_new)]
        log.info("session: round %d (voxel %.1f mm, Cauchy scale %.1f mm): %d of %d confident "
                 "frames moved; the surface's head frame anchored by %.2f° and %.1f mm",
                 k + 1, 1000 * rnd.voxel_m, 1000 * rnd.sigma_m, moved, len(cur),
                 np.degrees(2 * np.arccos(min(1.0, abs(G[6])))), 1000 * np.linalg.norm(tG))
    return cur, build_surface(cur, params)


def session_poses(estimates: list[HeadPoseEstimate],
                  params: SessionParams = SessionParams()) -> tuple[list[HeadPoseEstimate], dict]:
    """The second pass over a session's first-pass ``estimates`` (time order): per frame the
    estimate with the session pose (``refined`` kept, ``fit_rms_m`` the surface fit's), and
    counts (segments, confident frames, frames refitted)."""
    starts = split_segments(estimates, params) + [len(estimates)]
    out = list(estimates)
    counts = {"segments": len(starts) - 1, "confident": 0, "refitted": 0, "kept_first_pass": 0}
    for a, b in zip(starts[:-1], starts[1:]):
        conf = [k for k in range(a, b) if _confident(estimates[k], params)]
        counts["confident"] += len(conf)
        surface, registered = None, {}
        if len(conf) >= params.min_confident:
            reg, surface = register([estimates[k] for k in conf], params)
            registered = {k: r.T_cam_head for k, r in zip(conf, reg)}
        if surface is None:
            log.info("session: frames %d-%d keep their first-pass poses (%d confident frames, "
                     "at least %d needed)", a, b - 1, len(conf), params.min_confident)
            continue
        log.info("session: frames %d-%d fitted to a head surface of %d points from %d frames",
                 a, b - 1, len(surface.points_m), len(conf))
        for k in range(a, b):
            e = estimates[k]
            f = None if e.T_cam_head is None or e.points_cam_m is None \
                else _refit(e, surface, params, registered.get(k))
            if f is not None:
                out[k] = f
                counts["refitted"] += 1
            elif e.found:
                counts["kept_first_pass"] += 1
    return out, counts
