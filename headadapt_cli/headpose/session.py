"""Session mode: every frame fitted again to the person's own head surface, built from the session.

Offline, all frames of a session are at hand. The first pass (:func:`.estimate.estimate_frame`
with ``keep_points``) gives each frame a pose, its head points and a sample of its rotation
votes. Then:

1. **Confident frames**: refined, fit RMS at most ``confident_rms_m``.
2. **Segments** (:func:`split_segments`): one person at a time. A surface is built from the
   first ``probe_frames`` confident frames of a segment; the later confident frames are fitted to
   it in time order, each scored by its fit's RMS over its own first-pass fit's RMS (the same
   points, the same depth noise: about 1-1.6 for the same person, 2-3 for another); where the
   median score of ``split_run`` successive frames exceeds ``split_ratio``, a new segment
   (another person) starts at the first of them above it. Frames that overlap the probe's
   surface too little (fewer than ``min_inliers`` paired: a side it has not seen) do not count.
3. **The person's surface** (:func:`build_surface`): the points of a segment's confident frames,
   brought into the head frame by their first-pass poses, averaged per ``voxel_m`` voxel (voxels
   seen by fewer than ``min_voxel_frames`` frames dropped), with normals from their
   neighbours (:class:`scipy.spatial.cKDTree`).
4. **Second pass** (:func:`fit_surface`): each frame with a first-pass pose is fitted to its
   segment's surface, robust point-to-plane ICP (Cauchy weights of scale ``sigma_m``, each point
   paired with the surface point nearest its ``lookup_cell_m`` cell, pairs farther than
   ``max_pair_m`` left out) from its own first-pass pose; no frame uses another
   frame's pose, only the shared surface. The fit replaces the first-pass pose when it moved less
   than ``max_turn_deg`` / ``max_shift_m``, fits with RMS ≤ ``max_rms_m`` over at least
   ``min_inliers`` of the points, and at least the estimator's ``min_vote_support`` of the frame's
   rotation votes agree with it (as in the first pass, this rejects a head fitted turned the other
   way); otherwise the frame keeps its first-pass pose.

With fewer than ``min_confident`` confident frames a segment keeps its first-pass poses.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.geometry import matrix_to_quat, quat_to_matrix
from headadapt_cli.headpose.frames import rotvec_to_matrix
from headadapt_cli.headpose.refine import vote_support

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

    from headadapt_cli.headpose.estimate import HeadPoseEstimate

log = logging.getLogger(__name__)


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
    max_turn_deg: float = 25.0
    max_shift_m: float = 0.03
    vote_angle_deg: float = 50.0
    min_vote_support: float = 0.08
    start_turns_deg: tuple[tuple[float, float], ...] = ()
    rounds: int = 1


@dataclass(frozen=True, eq=False)
class HeadSurface:
    """A person's head surface in the head frame: points (n, 3) [m], unit normals (n, 3), the
    number of frames that saw each point, the nearest-point index, and a lookup grid of cells
    ``cell_m`` from ``origin_m``: the surface point nearest each cell's centre (-1: none within
    ``max_pair_m`` plus a cell), cheaper than a tree query for each ICP step."""

    points_m: NDArray[np.float64]
    normals: NDArray[np.float64]
    n_seen: NDArray[np.int64]
    tree: cKDTree
    origin_m: NDArray[np.float64]
    cell_m: float
    nearest: NDArray[np.int32]

    def lookup(self, q: NDArray) -> NDArray[np.intp]:
        """Index of a surface point near each head-frame point of ``q`` (n, 3) (-1: none)."""
        i = np.floor((q - self.origin_m) * (1.0 / self.cell_m)).astype(np.intp)
        shape = np.array(self.nearest.shape)
        inside = np.all((i >= 0) & (i < shape), axis=1)
        out = np.full(len(q), -1, np.intp)
        ii = i[inside]
        out[inside] = self.nearest[ii[:, 0], ii[:, 1], ii[:, 2]]
        return out


@dataclass(frozen=True)
class SurfaceFit:
    """A frame fitted to a surface: ``T_cam_head`` (7,), inlier RMS [m], inlier fraction."""

    T_cam_head: NDArray[np.float64]
    rms_m: float
    inliers: float


def _R_t(T: NDArray) -> tuple[NDArray, NDArray]:
    return quat_to_matrix(np.asarray(T[3:], float)), np.asarray(T[:3], float)


def head_points(est: HeadPoseEstimate) -> NDArray:
    """The frame's kept head points in its first-pass head frame (n, 3) [m]."""
    assert est.T_cam_head is not None and est.points_cam_m is not None
    R, t = _R_t(est.T_cam_head)
    return (np.asarray(est.points_cam_m, float) - t) @ R


def build_surface(estimates: list[HeadPoseEstimate], params: SessionParams) -> HeadSurface | None:
    """The surface fused from ``estimates`` (module docstring, 3), or ``None`` with too few
    points."""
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
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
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
    shape = np.ceil((mean.max(0) + params.max_pair_m - origin) / cell).astype(int)
    centres = origin + (np.stack(np.meshgrid(*(np.arange(n) for n in shape), indexing="ij"),
                                 -1).reshape(-1, 3) + 0.5) * cell
    _, near = tree.query(centres, distance_upper_bound=params.max_pair_m + cell)
    nearest = np.where(near < len(mean), near, -1).astype(np.int32).reshape(tuple(shape))
    return HeadSurface(mean, normals, seen.astype(np.int64), tree, origin, cell, nearest)


def fit_surface(surface: HeadSurface, points_cam_m: NDArray, T0: NDArray,
                params: SessionParams) -> SurfaceFit:
    """Robust point-to-plane ICP of ``points_cam_m`` (n, 3) to ``surface`` from ``T0`` (7,)
    (module docstring, 4)."""
    p = np.asarray(points_cam_m, float)
    if len(p) > params.icp_points:
        p = p[np.linspace(0, len(p) - 1, params.icp_points).astype(np.intp)]
    R, t = _R_t(T0)
    s2 = params.sigma_m ** 2
    rms, inl = np.inf, 0.0
    for it in range(params.icp_iterations + 1):
        q = (p - t) @ R
        j = surface.lookup(q)
        ok = j >= 0
        d2 = ((q[ok] - surface.points_m[j[ok]]) ** 2).sum(1)
        ok[ok] = d2 < params.max_pair_m ** 2
        if ok.sum() < 6:
            return SurfaceFit(np.concatenate([t, matrix_to_quat(R)]), np.inf, 0.0)
        qo, m, n = q[ok], surface.points_m[j[ok]], surface.normals[j[ok]]
        r = ((qo - m) * n).sum(1)
        w = 1.0 / (1.0 + r * r / s2)
        rms = float(np.sqrt((w * r * r).sum() / w.sum()))
        inl = float(np.mean(ok))
        if it == params.icp_iterations:
            break
        J = np.concatenate([np.cross(qo, n), n], 1)           # d r / d (ω, δ) of q' = q + ω×q + δ
        A = (J * w[:, None]).T @ J + 1e-9 * np.eye(6)
        x = -np.linalg.solve(A, (J * w[:, None]).T @ r)
        dR = rotvec_to_matrix(x[:3])
        R, t = R @ dR.T, t - R @ dR.T @ x[3:]
    return SurfaceFit(np.concatenate([t, matrix_to_quat(R)]), rms, inl)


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
        surface = build_surface([estimates[k] for k in probe], params)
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


def _refit(e: HeadPoseEstimate, surface: HeadSurface, params: SessionParams
           ) -> HeadPoseEstimate | None:
    """Frame ``e`` fitted to ``surface`` from its first-pass pose (and that pose turned by each
    of ``start_turns_deg`` about the head's vertical and lateral axes; the fit with the least
    RMS among the acceptable ones), or ``None`` when no fit is acceptable (module docstring, 4)."""
    assert e.T_cam_head is not None and e.points_cam_m is not None
    R0, t0 = _R_t(e.T_cam_head)
    cos_turn = np.cos(np.radians(params.max_turn_deg))
    votes = None if e.R_votes is None or not len(e.R_votes) else np.asarray(e.R_votes, float)
    best: SurfaceFit | None = None
    for turn in ((0.0, 0.0),) + params.start_turns_deg:
        yaw, pitch = np.radians(turn)
        R_start = R0 @ rotvec_to_matrix(np.array([0.0, 0.0, yaw])) @ rotvec_to_matrix(
            np.array([0.0, pitch, 0.0]))
        f = fit_surface(surface, e.points_cam_m, np.concatenate([t0, matrix_to_quat(R_start)]),
                        params)
        R1, _ = _R_t(f.T_cam_head)
        if not ((np.trace(R0.T @ R1) - 1.0) / 2.0 >= cos_turn
                and np.linalg.norm(f.T_cam_head[:3] - t0) <= params.max_shift_m
                and f.rms_m <= params.max_rms_m and f.inliers >= params.min_inliers):
            continue
        if votes is not None and vote_support(R1[None], votes, params.vote_angle_deg)[0] \
                < params.min_vote_support:
            continue
        if best is None or f.rms_m < best.rms_m:
            best = f
    return None if best is None else replace(e, T_cam_head=best.T_cam_head, fit_rms_m=best.rms_m)


def session_poses(estimates: list[HeadPoseEstimate],
                  params: SessionParams = SessionParams()) -> tuple[list[HeadPoseEstimate], dict]:
    """The second pass over a session's first-pass ``estimates`` (time order): per frame the
    estimate with the session pose (``refined`` kept, ``fit_rms_m`` the surface fit's), and
    counts (segments, confident frames, frames refitted). With ``rounds`` > 1 the surface is
    fused again from the confident frames' session poses and every frame fitted again (still
    from its own first-pass pose)."""
    starts = split_segments(estimates, params) + [len(estimates)]
    out = list(estimates)
    counts = {"segments": len(starts) - 1, "confident": 0, "refitted": 0, "kept_first_pass": 0}
    for a, b in zip(starts[:-1], starts[1:]):
        seg = estimates[a:b]
        conf = [k for k in range(a, b) if _confident(estimates[k], params)]
        counts["confident"] += len(conf)
        surface = (build_surface([estimates[k] for k in conf], params)
                   if len(conf) >= params.min_confident else None)
        if surface is None:
            log.info("session: frames %d-%d keep their first-pass poses (%d confident frames, "
                     "at least %d needed)", a, b - 1, len(conf), params.min_confident)
            continue
        for round_ in range(params.rounds):
            log.info("session: frames %d-%d fitted to a head surface of %d points from %d "
                     "frames (round %d)", a, b - 1, len(surface.points_m), len(conf), round_ + 1)
            fits = [None if e.T_cam_head is None or e.points_cam_m is None
                    else _refit(e, surface, params) for e in seg]
            if round_ + 1 < params.rounds:
                again = [fits[k - a] or estimates[k] for k in conf]
                surface = build_surface(again, params) or surface
                continue
            for k, f in zip(range(a, b), fits):
                if f is not None:
                    out[k] = f
                    counts["refitted"] += 1
                elif estimates[k].found:
                    counts["kept_first_pass"] += 1
    return out, counts
