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
   each frame to it once (:func:`fit_surfaces` from its current pose, ``round_icp_points`` points,
   ``round_icp_iterations`` steps; the move kept under the checks of 5 with the round's RMS
   limit), so that the frames become consistent with each other and the surface sharpens. Each
   half of the frames (alternate frames) is fitted to the surface of the other half: a frame
   fitted to a surface holding its own points stays where it is. Fitted to a surface they built
   themselves the frames could drift together: after each round one head-frame transform for
   the whole segment (:func:`_anchor`) brings the robust mean of the changes
   ``(first-pass pose)⁻¹·(new pose)`` back to the identity (the first-pass errors average out
   over a segment; a constant error of the first pass stays). Then, with the head-pose model's
   shape model at hand, the shape model is fitted (pose, scale and shape) to the registered
   surface, which covers far more of the head than one view (:func:`shape_model_frame`); the
   segment's head frame is moved ``shape_anchor_weight`` of the way to the fitted model's (the
   rest: the first pass's mean). On a head the shape model does not fit, the frames' first-pass
   errors share a large part (5-15°, mostly pitch) that the mean keeps; the fit to the whole
   surface keeps less of it, but not all: its shape modes take up part of a turn in pitch (on
   the strongly widened sessions, seeds 4242 and 4343, the surface placed at the true poses and
   turned 10° in pitch, the fit ends a mean 3.1 and 3.4° in pitch from where it ends unturned;
   with fewer modes or a stronger shape prior it lies farther from the true frame).
5. **Second pass** (:func:`_refit`): each frame with a first-pass pose, confident or not, is
   fitted to its segment's registered surface (finest voxel), robust point-to-plane ICP (Cauchy
   weights of scale ``sigma_m``, each point paired with the surface point nearest its
   ``lookup_cell_m`` cell, pairs farther than ``max_pair_m`` left out), from its own first-pass
   pose and, for a confident frame, from its registered pose (its own, moved by the rounds).
   When neither fit is tight (RMS above ``retry_rms_m``) or acceptable, it is fitted again from
   the first-pass pose turned by each of ``start_turns_deg`` (yaw about the head's vertical axis,
   pitch about its lateral one: a grossly wrong first pass, up to 120° off in yaw); such a fit
   counts only when it fits tighter and at less robust cost than the frame's own (where the
   surface barely covers the view, the crown, a fit slides onto more of the surface at a worse
   residual) and is acceptable (below) from its turned start. With the turns of 50-120° beside
   those of 30° (checked against the turned start; against the first-pass pose, as before, no
   fit turned farther than ``max_turn_deg`` could count), the frames more than 20° off went 5.8
   → 5.3 % (seed 4242), 12.5 → 12.1 % (4343), 2.2 → 1.7 % (time of flight, 5150), 4.7 → 4.3 %
   (4444, after the choice), mean error 11.0 → 10.8°, 12.8 → 12.5°, 5.9 → 5.4°, 8.1 → 7.6°;
   stereo (6161) and own (6060) sessions unchanged. Every frame is
   also fitted from each of the first pass's other candidates
   (:attr:`.HeadPoseEstimate.T_alternatives`: local fits to the shape model that it scored
   worse), which count in the same way, checked against the candidate's own pose: where the
   shape model scored a wrong pose best, the person's own surface often tells the right one.
   On the strongly widened sessions this took the frames more than 20° off from 11.1 to 6.2 %
   (seed 4242) and 16.2 to 12.6 % (4343), and found 3.7-3.8 points more heads (frames the first
   pass refused); on a check set looked at only afterwards (seed 4444) 4.7 to 3.4 %, mean error
   9.3 to 7.7°; on widened sessions through the time-of-flight and the stereo camera (seeds
   5150, 6161) the mean error went 6.5 to 5.7° and 6.1 to 5.8°; the generator's own frames (seed
   6060) did not change, nor did the person-free frames put into sessions (below). Fitting from
   them only where the turned starts are tried was a little worse (7.1 and 13.9 %). Acceptable:
   moved less than ``max_turn_deg`` / ``max_shift_m`` from the first pass, RMS ≤ ``max_rms_m``
   over at least ``min_inliers`` of the points, and at least ``min_vote_support`` of the frame's
   rotation votes agree (as in the first pass, this rejects a head fitted turned the other way).
   The acceptable fit of least robust cost replaces the first-pass pose; with none, the frame
   keeps its first-pass pose. No frame uses another frame's pose, only the shared surface and its
   head frame.
6. **Frames the first pass refused at their fitted pose** (the head fits the shape
   model too loosely, or has fewer than ``min_votes`` but at least ``session_min_votes`` votes,
   or fails a check there, below: :attr:`.HeadPoseEstimate.T_cam_head_refused`)
   are fitted to the surface in the same way from that fitted pose; one whose acceptable fit is
   as tight as a confident frame's (``confident_rms_m``) gets that pose. The person's own
   surface fits the heads a shape model of other heads does not: on the strongly widened
   sessions (seed 4242) 18 of the 55 heads the first pass missed are found (77.1 → 84.6 %),
   median 9.8° off against 7.3° for the rest (a limit of 3.5 mm found 25, median 10.8°, p90
   34°); seed 4343, checked only, 14 of 42 (82.5 → 88.3 %), median 3.5°. Frames without a person
   that the first pass kept so (3 of 150 widened and own ones) were not found in any of 8 such
   sessions. Heads with too few votes (``session_min_votes`` 300, chosen on seed 4242; 150 finds
   the same): 9 more found on seed 4242 (86.7 → 90.4 %, median 7.9° off), 12 on seed 4343
   (87.5 → 92.5 %, median 4.8°), none lost, nothing changed on the generator's own frames (seed
   6060); 200 frames without a person (widened seed 1212, own 9393), 25 at a time put into
   those 16 sessions, gave the same 6 poses in 400 as with 600. A noisier camera fits its
   frames looser: a refused frame is also found when its fit is within
   ``recover_noise_ratio`` times its own depth noise (:func:`depth_noise_m`: 0.7-1.5 mm on the
   Kinect v1 frames, 0.7-3 mm on the stereo ones). Refused stereo frames fit the surface at
   their right poses at 2.8-3.7 mm, as loosely as refused Kinect frames at wrong poses (turned
   60-150°) do, but at 0.9-1.3 times their own noise against 2.2-4.2 times for those wrong
   poses (Kinect and time-of-flight sessions). On the stereo sessions (seed 6161) 89.6 →
   97.9 % found, median 4.84 → 5.05°, frames more than 20° off 0.9 → 1.3 %; the Kinect and
   time-of-flight sessions (seeds 4242, 4343, 5150, 6060, and 4444 looked at after the choice)
   unchanged; person-free frames put into 24 sessions (seeds 4242, 4343, 6161) got 8 poses in
   600 either way; 1.6 and 2.0 found the same. A frame the first pass refused at its fitted
   pose for another check (its orientation votes, or its surroundings: a head there would hide
   surfaces seen behind it, has no neck or no body below it; often a fit turned or shifted the
   wrong way) is kept in the same way, with every other depth cell
   (:attr:`.HeadPoseEstimate.cells_m`); and every frame found on the surface must pass the
   surroundings checks again at its new pose on those cells (:func:`_surroundings`; the votes
   are checked by every fit). Training generator: seed 4242 keeps 4 more frames, finds 1
   (4.2° off; the two found 11 and 17° off without the check again are refused now), 93.8 →
   94.2 %; seed 5150 keeps 2 and finds both (1.9 and 12.7° off), 96.2 → 97.1 %; seeds 4343,
   4444, 6060 and 6161 keep none. Person-free frames put into 24 sessions: 8 poses in 600, as
   before; kept without the check again at the new pose, 16.

Cost: the fits of a round, of the split test and of each start of the second pass run side by
side (:func:`fit_surfaces`: one pairing and one compiled step per ICP iteration for all the
frames, each still from its own start to its own result); a frame whose step is below
``converged_deg`` / ``converged_m`` is scored without the remaining steps. The rounds are not cut
short: on the training generator's own sessions two coarse rounds instead of three, or 100 points
instead of 150, split a person into two segments, and a segment registered with one coarse
round left 12 frames turned 10-15° at a median error of 6.3° (under 5° with three).

The settings were chosen on sessions of the training generator only: its own frames (seed
90210, 6 people x 30 frames; also with their first-pass rotations turned 10-15° at random),
widened ones (:mod:`.widen`, seeds 5150 and 6161, 8 people x 30 frames, one widened head and
one camera per session) and strongly widened ones (seed 4242, 8 people x 30 frames, Kinect v1:
proportions ±25 %, 20 bumps of up to 12 mm, hair, beards and glasses at 0.6, 0.5 and 0.5; seed
4343 checked, not tuned on); never on the held-out family. The shape model's head frame
(``shape_anchor_weight``) takes the median error of the strongly widened sessions from 7.9° to
7.3° (seed 4343: 8.8° to 8.0°), of the own ones from 1.21° to 1.13°, widened 3.50° to 3.49°
and 3.58° to 3.41°; applied in full (weight 1) 7.1° and 7.9° on the strongly widened, but
3.76° on widened seed 5150. The 10 steps (``shape_anchor_iterations``) leave the fit near its
start (fits from ±10° in pitch end a median 2.3° apart on 46 training persons, 0.2° with 150),
but fitting to convergence (40 steps), in full or ¾ of the way, or fitting again after the
second pass to the surface of every frame then found tight, moved the mean of ten training
sets' session medians from 5.66° to 5.49-5.71°, each set by up to 0.9° either way: on those
heads the shape model's converged frame itself lies up to 12° in pitch from the person's.

7. **A segment with too few confident frames** (fewer than ``min_confident``, at least
   ``min_confident_frames_to_bootstrap``) builds and registers its surface from every frame with
   a fitted pose: the confident ones, the others the first pass found and those it refused at
   their fitted pose (6). A head the shape model fits loosely everywhere (a cap over the
   forehead) gives few confident frames, while most of its refused fits lie within 10-15° of the
   truth; then 5 and 6 run on that surface as on any other. On the training generator's strongly
   widened sessions with caps (seed 7272, 8 people) one person had 6 confident frames of 30: 6
   found, median 8° off, before; 26 found, median 4°, with this (the set 77.1 → 85.4 % found,
   median 4.67 → 4.56°, mean 8.85 → 8.50°). No other person of the nine other training sets
   (seeds 4242, 4343, 4444, 5150, 6161, 6060, 7171, and the sets with caps 7373 and 7474) has so
   few, and their figures do not change. Taken further, to every segment with fewer than 12 or
   20 confident frames, seed 7272 found 93-95 %, but the frames more than 20° off rose from 6.5
   to 10-11 % and the strongly widened seed 4242's mean error from 10.8 to 11.5°: the limit
   stays at ``min_confident``. The person-free frames of the training generator have at most one
   confident frame among 200, so a log without a person bootstraps nothing: sessions of 25, 50
   and 200 of them, and 25 of them put into each of seed 7272's sessions, got the same poses as
   without (1 and 4).

With fewer than ``min_confident_frames_to_bootstrap`` confident frames a segment keeps its
first-pass poses.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.geometry import (
    matrix_to_quat,
    quat_angle,
    quat_mean,
    quat_to_matrix,
    rotation_distance,
)
from headadapt_cli.headpose.estimate import surroundings_failure
from headadapt_cli.headpose.frames import matrix_to_rotvec, rotvec_to_matrix
from headadapt_cli.headpose.refine import vote_support

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

    from headadapt_cli.headpose.estimate import HeadPoseEstimate
    from headadapt_cli.headpose.modelio import HeadPoseModel

log = logging.getLogger(__name__)

_UNSET = -2         # a cell of a surface's lookup grid not looked up yet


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
    recover_noise_ratio: float = 1.6
    min_confident: int = 8
    min_confident_frames_to_bootstrap: int = 3
    probe_frames: int = 12
    split_ratio: float = 2.0
    split_run: int = 5
    voxel_m: float = 0.003
    min_voxel_frames: int = 2
    normal_neighbours: int = 12
    icp_points: int = 300
    icp_iterations: int = 6
    converged_deg: float = 0.02
    converged_m: float = 0.00002
    sigma_m: float = 0.004
    max_pair_m: float = 0.015
    lookup_cell_m: float = 0.006
    max_rms_m: float = 0.004
    min_inliers: float = 0.6
    max_turn_deg: float = 40.0
    max_shift_m: float = 0.03
    vote_angle_deg: float = 50.0
    min_vote_support: float = 0.08
    start_turns_deg: tuple[tuple[float, float], ...] = (
        (30.0, 0.0), (-30.0, 0.0), (0.0, 30.0), (0.0, -30.0), (60.0, 0.0), (-60.0, 0.0),
        (90.0, 0.0), (-90.0, 0.0), (0.0, 50.0), (0.0, -50.0), (120.0, 0.0), (-120.0, 0.0))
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
    shape_anchor_points: int = 600
    shape_anchor_iterations: int = 10
    shape_anchor_max_deg: float = 20.0
    shape_anchor_max_m: float = 0.03
    shape_anchor_weight: float = 0.75


@dataclass(frozen=True, eq=False)
class HeadSurface:
    """A person's head surface in the head frame: points (n, 3) [m], unit normals (n, 3), the
    number of frames that saw each point, the nearest-point index, and a lookup grid of cells
    ``cell_m`` from ``origin_m``: the surface point nearest each cell's centre (-1: none within
    ``max_pair_m`` plus a cell; each cell found when first looked up, ``_UNSET`` before),
    cheaper than a tree query for each ICP step when many frames are fitted to the surface;
    without the grid (``nearest`` None: a surface of one round of the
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

    def pairs(self, q: NDArray, counts: NDArray) -> NDArray[np.intp]:
        """Index of a surface point near each head-frame point of ``q`` (A, N, 3), the first
        ``counts[a]`` of each row (A, N) (-1: none, or past a row's points)."""
        if self.nearest is None:
            valid = np.arange(q.shape[1]) < counts[:, None]
            j = np.full(q.shape[:2], -1, np.intp)
            _, near = self.tree.query(q[valid], distance_upper_bound=self.max_pair_m)
            j[valid] = np.where(near < len(self.points_m), near, -1)
            return j
        from headadapt_cli.headpose.surface_kernels import grid_pairs

        j = np.empty(q.shape[:2], np.intp)
        todo_at, todo_cell = np.empty(j.size, np.intp), np.empty(j.size, np.intp)
        n = grid_pairs(q, counts, self.origin_m, 1.0 / self.cell_m, self.nearest, _UNSET, j,
                       todo_at, todo_cell)
        if n:                               # cells looked up for the first time
            grid = self.nearest.reshape(-1)
            new = np.unique(todo_cell[:n])
            centre = self.origin_m + (np.stack(np.unravel_index(new, self.nearest.shape), 1)
                                      + 0.5) * self.cell_m
            _, near = self.tree.query(centre, distance_upper_bound=self.max_pair_m + self.cell_m)
            grid[new] = np.where(near < len(self.points_m), near, -1)
            j.reshape(-1)[todo_at[:n]] = grid[todo_cell[:n]]
        return j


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


def _points(est: HeadPoseEstimate) -> NDArray:
    """The frame's kept head points in the camera frame (n, 3) [m]."""
    assert est.points_cam_m is not None
    return est.points_cam_m


def _head_points_of(estimates: list[HeadPoseEstimate]) -> tuple[NDArray, NDArray[np.intp]]:
    """The kept head points of all ``estimates``, each frame's in its first-pass head frame
    (n, 3) [m], and the index of the estimate each comes from (n,)."""
    T = np.array([e.T_cam_head for e in estimates], float)
    pts = [np.asarray(_points(e), float) for e in estimates]
    R = quat_to_matrix(T[:, 3:])
    return (np.concatenate([(p - Ti[:3]) @ Ri for p, Ti, Ri in zip(pts, T, R)]),
            np.repeat(np.arange(len(pts)), [len(p) for p in pts]))


def _least_eigenvectors(C: NDArray) -> NDArray:
    """The unit eigenvector (n, 3) of the least eigenvalue of each symmetric positive
    semi-definite ``C`` (n, 3, 3), in closed form (the trigonometric solution of the
    characteristic cubic; the vector as the largest cross product of two rows of
    ``C - λ I``): the batched ``numpy.linalg.eigh`` costs several times more on 3 x 3."""
    c = C.reshape(-1, 9)
    a, b, d, e, f, g = c[:, 0], c[:, 4], c[:, 8], c[:, 1], c[:, 2], c[:, 5]
    m = (a + b + d) / 3.0
    off = e * e + f * f + g * g
    s = np.sqrt(((a - m) ** 2 + (b - m) ** 2 + (d - m) ** 2 + 2.0 * off) / 6.0)
    s = np.where(s > 0, s, 1.0)
    A, B, D = (a - m) / s, (b - m) / s, (d - m) / s
    E, F, G = e / s, f / s, g / s
    det = A * (B * D - G * G) - E * (E * D - G * F) + F * (E * G - B * F)
    phi = np.arccos(np.clip(det / 2.0, -1.0, 1.0)) / 3.0
    lam = m + 2.0 * s * np.cos(phi + 2.0 * np.pi / 3.0)
    M = C - lam[:, None, None] * np.eye(3)
    cand = np.stack([np.cross(M[:, 0], M[:, 1]), np.cross(M[:, 0], M[:, 2]),
                     np.cross(M[:, 1], M[:, 2])], 1)
    norm = np.linalg.norm(cand, axis=2)
    k = np.argmax(norm, axis=1)
    i = np.arange(len(C))
    return cand[i, k] / np.maximum(norm[i, k], 1e-300)[:, None]


def _neighbour_scatter(points_m: NDArray, tree: cKDTree, k: int) -> NDArray:
    """(n, 3, 3) the scatter matrix of each point's ``k`` nearest points (``tree`` over
    ``points_m``) about their mean: its least eigenvector is the local surface normal, its
    least eigenvalue over ``k`` the squared spread along it."""
    from headadapt_cli.headpose.surface_kernels import neighbour_scatter

    _, nb = tree.query(points_m, k)
    return neighbour_scatter(np.ascontiguousarray(points_m, float), nb)


def build_surface(estimates: list[HeadPoseEstimate], params: SessionParams, grid: bool = True
                  ) -> HeadSurface | None:
    """The surface fused from ``estimates`` (module docstring, 3), with its lookup grid unless
    ``grid`` is off, or ``None`` with too few points."""
    from scipy.spatial import cKDTree

    from headadapt_cli.headpose.surface_kernels import voxel_means

    if not estimates:
        return None
    P, fr = _head_points_of(estimates)
    mean, seen = voxel_means(P, fr, params.voxel_m)
    keep = seen >= params.min_voxel_frames
    mean, seen = mean[keep], seen[keep]
    if len(mean) < 4 * params.normal_neighbours:
        return None
    tree = cKDTree(mean)
    normals = _least_eigenvectors(_neighbour_scatter(mean, tree, params.normal_neighbours))
    cell = params.lookup_cell_m
    origin = mean.min(0) - params.max_pair_m
    if not grid:
        return HeadSurface(mean, normals, seen.astype(np.int64), tree, origin, cell, None,
                           params.max_pair_m)
    shape = tuple(np.ceil((mean.max(0) + params.max_pair_m - origin) / cell).astype(int))
    nearest = np.full(shape, _UNSET, np.int32)      # each cell filled when first looked up
    return HeadSurface(mean, normals, seen.astype(np.int64), tree, origin, cell, nearest,
                       params.max_pair_m)


def _poses(R: NDArray, t: NDArray) -> NDArray:
    """Poses (n, 7) of rotations ``R`` (n, 3, 3) and translations ``t`` (n, 3)."""
    return np.concatenate([t, matrix_to_quat(R, orthonormal=True)], axis=1)


def _composed(T: NDArray, R: NDArray, t: NDArray) -> NDArray:
    """Poses (n, 7) ``T · (R, t)``: each of ``T`` (n, 7) with the head-frame transform of
    rotation ``R`` (3, 3) and translation ``t`` (3,) after it."""
    R_T = quat_to_matrix(T[:, 3:])
    return _poses(R_T @ R, T[:, :3] + R_T @ t)


def fit_surfaces(surface: HeadSurface, points_cam_m: Sequence[NDArray], T0: NDArray,
                 params: SessionParams) -> list[SurfaceFit]:
    """Robust point-to-plane ICP of each frame's points ``points_cam_m[f]`` (n_f, 3) to
    ``surface`` from its start ``T0[f]`` (F, 7) (module docstring, 5), the frames side by side:
    each step pairs all their points at once. A frame whose step turns it less than
    ``converged_deg`` and moves it less than ``converged_m`` is scored at its new pose without
    the remaining steps (the steps compiled: :func:`.surface_kernels.icp_step`)."""
    from headadapt_cli.headpose.surface_kernels import head_points, icp_step

    n_frames = len(points_cam_m)
    if n_frames == 0:
        return []
    sub = []
    for p in points_cam_m:
        p = np.asarray(p, float)
        if len(p) > params.icp_points:
            p = p[np.linspace(0, len(p) - 1, params.icp_points).astype(np.intp)]
        sub.append(p)
    P = np.zeros((n_frames, max(len(p) for p in sub), 3))
    counts = np.array([len(p) for p in sub], np.intp)
    for f, p in enumerate(sub):
        P[f, :len(p)] = p
    T0 = np.asarray(T0, float).reshape(n_frames, 7)
    R, t = quat_to_matrix(T0[:, 3:]), T0[:, :3].copy()
    far_cost = np.log1p(params.max_pair_m ** 2 / params.sigma_m ** 2)
    rms, inliers, cost = np.full(n_frames, np.inf), np.zeros(n_frames), np.full(n_frames, np.inf)
    act = np.arange(n_frames)                 # frames still stepping
    last = np.zeros(n_frames, bool)           # converged: scored at the next evaluation
    q_all = np.empty(P.shape)                 # the stepping frames' head-frame points
    for it in range(params.icp_iterations + 1):
        q = q_all[:len(act)]
        head_points(P, counts, R, t, act, q)
        j = surface.pairs(q, counts[act])
        stepped = icp_step(q, j, counts, act, surface.points_m, surface.normals,
                           params.sigma_m ** 2, params.max_pair_m ** 2, far_cost,
                           it == params.icp_iterations, last, R, t,
                           np.radians(params.converged_deg), params.converged_m, rms, inliers,
                           cost)
        act = act[stepped]
        if not len(act):
            break
    T = _poses(R, t)
    return [SurfaceFit(T[f], float(rms[f]), float(inliers[f]), float(cost[f]))
            for f in range(n_frames)]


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
        if surface is None:
            break
        later = [estimates[k] for k in conf[i + len(probe):]]
        fits = fit_surfaces(surface, [_points(e) for e in later],
                            np.array([e.T_cam_head for e in later]), params)
        ratios: list[float] = []
        scored: list[int] = []
        split_at = None
        for j, (e, f) in enumerate(zip(later, fits), start=i + len(probe)):
            if f.inliers < params.min_inliers:       # a view the probe did not see: no evidence
                continue
            ratios.append(f.rms_m / max(e.fit_rms_m, 1e-4))
            scored.append(j)
            window = ratios[-params.split_run:]
            if len(window) == params.split_run and np.median(window) > params.split_ratio:
                first = next(k for k, r in enumerate(window) if r > params.split_ratio)
                split_at = scored[-params.split_run + first]
                break
        if split_at is None:
            break
        log.info("session: the head surface stops fitting at frame %d (the median of %d "
                 "frames fits more than %.2f times worse than their own first pass): a new "
                 "segment", conf[split_at], params.split_run, params.split_ratio)
        starts.append(conf[split_at])
        i = split_at
    return starts


def _accept(e: HeadPoseEstimate, f: SurfaceFit, R_from: NDArray, t_from: NDArray,
            params: SessionParams) -> bool:
    """Whether fit ``f`` of frame ``e`` is close to the pose it is checked against (``R_from``,
    ``t_from``), tight, covers enough of the points and keeps enough of the frame's rotation
    votes (module docstring, 4)."""
    if not (f.rms_m <= params.max_rms_m and f.inliers >= params.min_inliers):
        return False
    R1, t1 = _R_t(f.T_cam_head)
    if not ((np.trace(R_from.T @ R1) - 1.0) / 2.0 >= np.cos(np.radians(params.max_turn_deg))
            and np.linalg.norm(t1 - t_from) <= params.max_shift_m):
        return False
    if e.R_votes is None or not len(e.R_votes):
        return True
    return bool(vote_support(R1[None], np.asarray(e.R_votes, float), params.vote_angle_deg)[0]
                >= params.min_vote_support)


def _start(e: HeadPoseEstimate) -> NDArray | None:
    """The pose a frame's second pass starts from: its first-pass pose, or for a frame refused
    only for its loose fit to the shape model, that fit's pose."""
    return e.T_cam_head if e.T_cam_head is not None else e.T_cam_head_refused


def _better(e: HeadPoseEstimate, f: SurfaceFit, own: SurfaceFit, best: SurfaceFit | None,
            R_from: NDArray, t_from: NDArray, params: SessionParams) -> bool:
    """Whether fit ``f`` of frame ``e`` from another start than its own pose replaces ``best``:
    it must fit the frame's points tighter than the fit from its own pose (``own``) did, at less
    cost than that and than ``best``, and be acceptable from ``R_from``, ``t_from``
    (:func:`_accept`): where the surface barely covers the view (the crown), a fit can slide
    onto more of the surface at a worse residual."""
    return bool(f.rms_m < own.rms_m and f.cost < min(own.cost, np.inf if best is None
                                                     else best.cost)
                and _accept(e, f, R_from, t_from, params))


def _refit(estimates: list[HeadPoseEstimate], surface: HeadSurface, params: SessionParams,
           T_registered: list[NDArray | None]) -> list[HeadPoseEstimate | None]:
    """Each frame of ``estimates`` (each with points and a first-pass pose, or the pose of a
    fit refused as loose: :func:`_start`) fitted to ``surface`` from that pose, its registered
    pose ``T_registered`` (a confident frame; else None) and, when those fit loosely, that
    pose turned by each of ``start_turns_deg``, and from its first pass's other candidates;
    ``None`` for a frame without an acceptable fit (module docstring, 5). The frames are fitted
    side by side (:func:`fit_surfaces`), each from its own starts."""
    pts = [_points(e) for e in estimates]
    T0 = np.array([_start(e) for e in estimates], float)
    R0, t0 = quat_to_matrix(T0[:, 3:]), T0[:, :3]
    own = fit_surfaces(surface, pts, T0, params)
    best: list[SurfaceFit | None] = [f if _accept(e, f, R0[i], t0[i], params) else None
                                     for i, (e, f) in enumerate(zip(estimates, own))]
    reg = [i for i, T in enumerate(T_registered) if T is not None]
    for i, f in zip(reg, fit_surfaces(surface, [pts[i] for i in reg],
                                      np.array([T_registered[i] for i in reg]), params)):
        b = best[i]
        if _accept(estimates[i], f, R0[i], t0[i], params) and (b is None or f.cost < b.cost):
            best[i] = own[i] = f
    retry = [i for i, b in enumerate(best) if b is None or b.rms_m > params.retry_rms_m]
    for yaw, pitch in params.start_turns_deg:
        if not retry:
            break
        turn = rotvec_to_matrix(np.array([0.0, 0.0, np.radians(yaw)])) \
            @ rotvec_to_matrix(np.array([0.0, np.radians(pitch), 0.0]))
        starts = _poses(R0[retry] @ turn, t0[retry])
        for i, f in zip(retry, fit_surfaces(surface, [pts[i] for i in retry], starts, params)):
            if _better(estimates[i], f, own[i], best[i], R0[i] @ turn, t0[i], params):
                best[i] = f
    # the first pass's other candidates (module docstring, 5), each checked against its own pose
    alt = [(i, a) for i, e in enumerate(estimates) if e.T_alternatives is not None
           for a in e.T_alternatives]
    if alt:
        A = np.array([a for _, a in alt])
        RA, tA = quat_to_matrix(A[:, 3:]), A[:, :3]
        taken = set()
        for (i, _), f, Ra, ta in zip(alt, fit_surfaces(surface, [pts[i] for i, _ in alt], A,
                                                       params), RA, tA):
            if _better(estimates[i], f, own[i], best[i], Ra, ta, params):
                best[i] = f
                taken.add(i)
        log.info("session: %d of %d frames fit the head surface better from another of their "
                 "first pass's candidates (%d candidates tried)", len(taken), len(estimates),
                 len(alt))
    return [None if b is None else replace(e, T_cam_head=b.T_cam_head, fit_rms_m=b.rms_m)
            for e, b in zip(estimates, best)]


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


def shape_model_frame(estimates: list[HeadPoseEstimate], model: HeadPoseModel,
                      params: SessionParams) -> NDArray | None:
    """The head frame of the shape model fitted to the surface fused from ``estimates``
    (module docstring, 4): the transform ``G`` (7,) of the surface's head frame to the model's
    (pose, scale and shape modes fitted to ``shape_anchor_points`` of the surface's points from
    the identity and the frames' median scale, ``shape_anchor_iterations`` steps), or ``None``
    without a shape model, with too few points, or when the fit turns more than
    ``shape_anchor_max_deg`` or moves more than ``shape_anchor_max_m``. Given estimates at
    their true poses (``bench/bench_headpose.py``), ``G`` is where the shape model puts that
    person's head frame: an error no estimator whose head frame is the shape model's removes."""
    from headadapt_cli.headpose.refine import fit_from

    if model.shape is None or model.refine is None:
        return None
    surface = build_surface(estimates, params, grid=False)
    if surface is None:
        return None
    P = surface.points_m
    if len(P) > params.shape_anchor_points:
        P = P[np.linspace(0, len(P) - 1, params.shape_anchor_points).astype(np.intp)]
    scales = np.array([e.scale for e in estimates], float)
    s0 = float(np.median(scales[np.isfinite(scales)])) if np.isfinite(scales).any() else 1.0
    f = fit_from(model.shape, P, np.eye(3)[None], np.zeros((1, 3)), np.array([s0]),
                 min(model.refine.n_modes, model.shape.n_modes), params.shape_anchor_iterations,
                 model.refine)
    G = _poses(f.R, f.t)[0]
    turn, shift = float(np.degrees(quat_angle(G[3:]))), float(np.linalg.norm(G[:3]))
    if not (np.isfinite(f.rms[0]) and turn <= params.shape_anchor_max_deg
            and shift <= params.shape_anchor_max_m):
        log.info("session: the shape model fitted to the head surface turns it by %.1f° and "
                 "moves it by %.1f mm (at most %.0f° and %.0f mm): the head frame stays the "
                 "frames' own", turn, 1000 * shift, params.shape_anchor_max_deg,
                 1000 * params.shape_anchor_max_m)
        return None
    log.info("session: the shape model fitted to the head surface (RMS %.2f mm, scale %.3f) "
             "lies %.2f° and %.1f mm from its head frame: the head frame moved %.0f %% of the "
             "way", 1000 * f.rms[0], f.s[0], turn, 1000 * shift,
             100 * params.shape_anchor_weight)
    return G


def register(estimates: list[HeadPoseEstimate], params: SessionParams,
             model: HeadPoseModel | None = None
             ) -> tuple[list[HeadPoseEstimate], HeadSurface | None]:
    """Groupwise registration of a segment's confident frames (module docstring, 4): their
    estimates with the registered poses (in the head frame of ``model``'s shape model fitted
    to their surface, when given), and the surface fused from them at the last round's
    voxel size (``None`` with too few points). Fewer than ``min_register_frames`` frames are not
    moved (halves of so few frames cover too little of the head to fit to)."""
    if len(estimates) < params.min_register_frames:
        return list(estimates), build_surface(estimates, params)
    T0 = np.array([e.T_cam_head for e in estimates], float)
    R0, t0 = quat_to_matrix(T0[:, 3:]), T0[:, :3]
    pts = [_points(e) for e in estimates]
    T = T0.copy()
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
        moved, T_before = 0, T.copy()
        check = replace(p, max_rms_m=rnd.max_rms_m)
        for half, surface in ((0, odd), (1, even)):
            idx = range(half, len(cur), 2)
            fits = fit_surfaces(surface, [pts[i] for i in idx], T[half::2], p)
            for i, f in zip(idx, fits):
                if _accept(cur[i], f, R0[i], t0[i], check):
                    T[i] = f.T_cam_head
                    moved += 1
        G = _anchor(T0, T, params)
        RG, tG = _R_t(G)
        T = _composed(T, RG.T, -RG.T @ tG)
        turn = np.degrees(rotation_distance(T_before[:, 3:], T[:, 3:]))
        cur = [replace(e, T_cam_head=Ti) for e, Ti in zip(estimates, T)]
        log.info("session: round %d (voxel %.1f mm, Cauchy scale %.1f mm): %d of %d confident "
                 "frames moved (median %.2f°, largest %.2f°); the surface's head frame anchored "
                 "by %.2f° and %.1f mm", k + 1, 1000 * rnd.voxel_m, 1000 * rnd.sigma_m, moved,
                 len(cur), np.median(turn), turn.max(),
                 np.degrees(quat_angle(G[3:])), 1000 * np.linalg.norm(tG))
    H = None if model is None else shape_model_frame(cur, model, params)
    if H is not None:
        RH, tH = _R_t(H)
        w = params.shape_anchor_weight
        T = _composed(T, rotvec_to_matrix(w * matrix_to_rotvec(RH)), w * tH)
        cur = [replace(e, T_cam_head=Ti) for e, Ti in zip(estimates, T)]
    return cur, build_surface(cur, params)


def depth_noise_m(points_m: NDArray, neighbours: int = 10) -> float:
    """The depth noise of a frame's head points (n, 3) [m]: the median over the points of how
    far their ``neighbours`` nearest lie from the plane through them (the RMS along its normal;
    on a head's curvature alone about 0.7 mm at the kept points' spacing)."""
    from scipy.spatial import cKDTree

    p = np.asarray(points_m, float)
    if len(p) <= neighbours:
        return 0.0
    least = np.linalg.eigvalsh(_neighbour_scatter(p, cKDTree(p), neighbours) / neighbours)[:, 0]
    return float(np.median(np.sqrt(np.maximum(least, 0.0))))


def _recover_rms_m(e: HeadPoseEstimate, params: SessionParams) -> float:
    """How tight a frame the first pass refused must fit the person's surface to be found on
    it (module docstring, 6): as a confident frame, or within ``recover_noise_ratio`` times its
    own depth noise (:func:`depth_noise_m`) on a noisier camera."""
    if params.recover_noise_ratio <= 0 or e.points_cam_m is None:
        return params.confident_rms_m
    return max(params.confident_rms_m, params.recover_noise_ratio * depth_noise_m(e.points_cam_m))


def _surroundings(e: HeadPoseEstimate, model: HeadPoseModel | None) -> str | None:
    """Why frame ``e`` cannot be at its pose (:func:`.estimate.surroundings_failure` on the
    depth cells it kept), or ``None`` (also when it kept none or there is no shape model)."""
    if (e.cells_m is None or e.T_cam_head is None or model is None
            or model.shape is None):
        return None
    return surroundings_failure(model.shape, e.T_cam_head, e.scale, e.cells_m,
                                e.T_cam_head[:3], model.estimator)


def _surface_frames(conf: list[int], fitted: list[int], params: SessionParams) -> list[int]:
    """The frames a segment's surface is built from: its ``conf`` confident frames; with fewer
    than ``min_confident`` of them but at least ``min_confident_frames_to_bootstrap``, every
    frame with a fitted pose (``fitted``, module docstring, 7); none with fewer."""
    if len(conf) >= params.min_confident:
        return conf
    if len(conf) < params.min_confident_frames_to_bootstrap or len(fitted) < params.min_confident:
        return []
    return fitted


def session_poses(estimates: list[HeadPoseEstimate], params: SessionParams = SessionParams(),
                  model: HeadPoseModel | None = None) -> tuple[list[HeadPoseEstimate], dict]:
    """The second pass over a session's first-pass ``estimates`` (time order): per frame the
    estimate with the session pose (``refined`` kept, ``fit_rms_m`` the surface fit's), and
    counts (segments, confident frames, segments whose surface was bootstrapped (module
    docstring, 7), frames refitted, frames the first pass refused that
    the surface recovered, frames it would have recovered but whose surroundings refuse them at
    the pose found there). With ``model`` (the head-pose model
    that made the estimates) each segment's head frame is the one its shape model fits to the
    person's surface (module docstring, 4)."""
    starts = split_segments(estimates, params) + [len(estimates)]
    out = list(estimates)
    counts = {"segments": len(starts) - 1, "confident": 0, "bootstrapped": 0, "refitted": 0,
              "kept_first_pass": 0, "recovered": 0, "refused_surroundings": 0}
    for a, b in zip(starts[:-1], starts[1:]):
        conf = [k for k in range(a, b) if _confident(estimates[k], params)]
        counts["confident"] += len(conf)
        todo = [k for k in range(a, b) if _start(estimates[k]) is not None
                and estimates[k].points_cam_m is not None]
        pool = _surface_frames(conf, todo, params)
        surface, registered = None, {}
        if pool:
            reg, surface = register([replace(estimates[k], T_cam_head=_start(estimates[k]))
                                     for k in pool], params, model)
            registered = {k: r.T_cam_head for k, r in zip(pool, reg)}
        if surface is None:
            log.info("session: frames %d-%d keep their first-pass poses (%d confident frames "
                     "and %d with a fitted pose: a surface needs %d confident, or %d confident "
                     "and %d fitted)", a, b - 1, len(conf), len(todo), params.min_confident,
                     params.min_confident_frames_to_bootstrap, params.min_confident)
            continue
        if len(pool) > len(conf):
            counts["bootstrapped"] += 1
            log.info("session: frames %d-%d have %d confident frames (fewer than %d): their "
                     "surface is built from all %d frames with a fitted pose", a, b - 1,
                     len(conf), params.min_confident, len(pool))
        log.info("session: frames %d-%d fitted to a head surface of %d points from %d frames",
                 a, b - 1, len(surface.points_m), len(pool))
        refits = dict(zip(todo, _refit([estimates[k] for k in todo], surface, params,
                                       [registered.get(k) for k in todo])))
        for k in range(a, b):
            f = refits.get(k)
            if f is None:
                counts["kept_first_pass"] += int(estimates[k].found)
            elif estimates[k].found:
                out[k] = f
                counts["refitted"] += 1
            elif f.fit_rms_m <= _recover_rms_m(estimates[k], params):
                failed = _surroundings(f, model)
                if failed is not None:
                    log.info("session: frame %d fits the head surface, but at the pose found "
                             "there %s: no pose", k, failed)
                    counts["refused_surroundings"] += 1
                    continue
                out[k] = replace(f, reason=None, T_cam_head_refused=None, cells_m=None)
                counts["recovered"] += 1
    return out, counts
