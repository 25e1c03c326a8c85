"""Training and validation frames rendered by the simulator, and the patches cut from them.

Frame ``i`` of a set is rendered from ``default_rng([seed, i])`` with subject ``i mod n_subjects``
of ``subject_shapes(n_subjects, seed)``, so a set is reproducible from its seed and any frame can
be regenerated alone. A fraction ``empty_fraction`` of the frames has no person in view. With a
``widening`` (:mod:`.widen`), a fraction of the frames (drawn from ``default_rng([seed, i, 7])``,
so that the others stay the frames of the plain set) get wider head shapes, other depth cameras,
cups and head-sized objects.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.headpose.features import (
    PatchGeometry,
    RangeImage,
    foreground,
    prepare,
    rect_feature_grid,
)
from headadapt_cli.headpose.frames import los_rotate, matrix_to_rotvec, relative_rotation
from headadapt_cli.headpose.scenes import PoseRanges, empty_scene, sample_head_pose, scene_for_head
from headadapt_cli.headpose.train import TrainingPatches, random_rects
from headadapt_cli.headpose.widen import Widening


@dataclass(frozen=True)
class FrameSpec:
    """How a set of rendered frames is drawn (everything a set's seed does not fix)."""

    n_frames: int
    seed: int
    n_subjects: int = 200
    width: int = 640
    height: int = 480
    ranges: PoseRanges = PoseRanges()
    occlusion_prob: float = 0.0
    empty_fraction: float = 0.0
    widening: Widening | None = None


@dataclass(frozen=True, eq=False)
class LabelledFrame:
    """One rendered frame: depth [m] (NaN = no return), per-pixel label, intrinsics and the true
    ``T_cam_head`` (7,) (``None`` when no person is in view)."""

    index: int
    depth_m: NDArray[np.float32]
    label: NDArray[np.uint8]
    intrinsics: PinholeCamera
    T_cam_head: NDArray[np.float64] | None
    occluded: bool


def render_frames(spec: FrameSpec, indices: range | None = None) -> Iterator[LabelledFrame]:
    """The frames of ``spec`` (or those in ``indices``), rendered one at a time."""
    from headadapt_cli.sim.kinect import kinect_depth_camera
    from headadapt_cli.sim.person import subject_shapes
    from headadapt_cli.sim.render import render_depth

    camera = kinect_depth_camera(spec.width, spec.height)
    subjects = subject_shapes(spec.n_subjects, spec.seed)
    n_empty = int(round(spec.empty_fraction * spec.n_frames))
    for i in indices if indices is not None else range(spec.n_frames):
        rng = np.random.default_rng([int(spec.seed), i])
        subject = subjects[i % spec.n_subjects]
        # the empty frames are spread evenly through the set
        empty = n_empty > 0 and ((i * n_empty) // spec.n_frames
                                 != ((i + 1) * n_empty) // spec.n_frames)
        w = spec.widening
        if w is not None and np.random.default_rng([int(spec.seed), i, 7]).random() < w.fraction:
            yield _widened_frame(i, rng, subject, camera, spec.ranges, w, empty)
            continue
        if empty:
            scene, T = empty_scene(rng, subject, camera)
        else:
            T = sample_head_pose(rng, camera, spec.ranges)
            scene = scene_for_head(rng, subject, T, occlusion_prob=spec.occlusion_prob)
        fr = render_depth(camera, scene, T, rng=rng)
        yield LabelledFrame(i, fr.depth_m, fr.label, camera, None if empty else T,
                            bool(scene.occluders) and not empty)


def _widened_frame(i: int, rng: np.random.Generator, subject, camera: PinholeCamera,
                   ranges: PoseRanges, w: Widening, empty: bool) -> LabelledFrame:
    """Frame ``i`` widened (:mod:`.widen`): a frame without a person gets head-sized objects."""
    from headadapt_cli.headpose.widen import (
        random_blobs,
        random_cup,
        random_extras,
        render_widened,
        widen_subject,
    )

    if empty:
        scene, T = empty_scene(rng, subject, camera)
        blobs = random_blobs(rng, int(rng.integers(1, w.max_blobs + 1)))
        depth, label = render_widened(camera, scene, T, rng, w, None, blobs)
        return LabelledFrame(i, depth, label, camera, None, False)
    s = widen_subject(rng, subject, w)
    extras = random_extras(rng, s, w)
    T = sample_head_pose(rng, camera, ranges)
    scene = scene_for_head(rng, s, T, occlusion_prob=w.occlusion_prob)
    more = []
    if scene.occluders and rng.random() < 0.25:
        scene, more = scene.with_occluders(()), [random_cup(rng, s, T)]
    depth, label = render_widened(camera, scene, T, rng, w, extras, more)
    return LabelledFrame(i, depth, label, camera, T, bool(scene.occluders or more))


@dataclass(frozen=True)
class PatchSampling:
    """Patches cut from each training frame: ``n_head`` centred on the head (within
    ``head_max_m`` of its centre: cells that mix the head with the background behind are left
    out), ``n_near`` off the
    head within ``near_m`` of its centre, ``n_far`` anywhere else on the foreground (frames
    without a person give ``n_near + n_far``); features over a pool of ``n_pool`` random
    rectangle pairs of at most ``rect_max_units`` a side (``centre_fraction`` of them compare
    with the centre cell)."""

    n_head: int = 12
    n_near: int = 5
    n_far: int = 5
    near_m: float = 0.35
    head_max_m: float = 0.16
    n_pool: int = 2000
    rect_max_units: int = 12
    centre_fraction: float = 0.2

    @property
    def per_frame(self) -> int:
        """Patches per frame with a person."""
        return self.n_head + self.n_near + self.n_far

    def scaled(self, per_frame: int) -> PatchSampling:
        """The same proportions of head, near and far patches, ``per_frame`` in all."""
        k = per_frame / self.per_frame
        head = max(1, round(self.n_head * k))
        near = max(1, round(self.n_near * k))
        return replace(self, n_head=head, n_near=near, n_far=max(1, per_frame - head - near))


def frame_patches(ri: RangeImage, label: NDArray[np.uint8], T_cam_head: NDArray | None,
                  geom: PatchGeometry, sampling: PatchSampling,
                  rng: np.random.Generator) -> dict[str, NDArray]:
    """Patch centres ``v, u`` [cells] of one frame, whether on the head, and their targets."""
    lab = label[0:2 * ri.height:2, 0:2 * ri.width:2]
    fg = foreground(ri, geom)
    v, u = np.nonzero(fg)
    is_head = lab[v, u] == 1
    pts = ri.points(v, u)
    picks = []
    if T_cam_head is not None:
        c = T_cam_head[:3]
        dist = np.linalg.norm(pts - c, axis=1)
        near = dist < sampling.near_m
        for mask, k in ((is_head & (dist < sampling.head_max_m), sampling.n_head),
                        (~is_head & near, sampling.n_near),
                        (~is_head & ~near, sampling.n_far)):
            ix = np.flatnonzero(mask)
            if ix.size:
                picks.append(rng.choice(ix, min(k, ix.size), replace=False))
    elif v.size:
        n = sampling.n_near + sampling.n_far
        picks.append(rng.choice(v.size, min(n, v.size), replace=False))
    sel = np.concatenate(picks) if picks else np.zeros(0, np.int64)
    v, u, is_head, pts = v[sel], u[sel], is_head[sel], pts[sel]
    offset = np.zeros((sel.size, 3), np.float32)
    rotvec = np.zeros((sel.size, 3), np.float32)
    if T_cam_head is not None and is_head.any():
        from headadapt_cli.geometry import quat_to_matrix

        c = T_cam_head[:3]
        offset[is_head] = los_rotate(pts[is_head], c - pts[is_head], inverse=True)
        rotvec[is_head] = matrix_to_rotvec(relative_rotation(c, quat_to_matrix(T_cam_head[3:])))
    return {"v": v, "u": u, "is_head": is_head, "offset_m": offset, "rotvec": rotvec}


def patch_features(ri: RangeImage, v: NDArray, u: NDArray, geom: PatchGeometry,
                   pool: NDArray[np.int8]) -> NDArray[np.int16]:
    """(n, F) features [mm, rounded to int16] of the pool on the patches at cells ``(v, u)``."""
    n = v.size
    W, H = ri.width, ri.height
    unit = geom.unit_px(ri.fx, ri.z_m[v, u])
    per = (np.zeros(n, np.int64), np.full(n, W + 1, np.int64), np.full(n, W, np.float32),
           np.full(n, H, np.float32), u.astype(np.float32) + 0.5, v.astype(np.float32) + 0.5,
           unit)
    f = rect_feature_grid(ri.ii, *per, pool.astype(np.float32))
    return np.ascontiguousarray(np.clip(np.rint(f), -32767, 32767).astype(np.int16).T)


def feature_pool(seed: int, sampling: PatchSampling) -> NDArray[np.int8]:
    """The (n_pool, 8) rectangle pairs of a training set drawn from ``seed``."""
    return random_rects(np.random.default_rng([int(seed), 2 ** 31 - 1]), sampling.n_pool,
                        sampling.rect_max_units, sampling.centre_fraction)


def cut_frame(fr: LabelledFrame, k: int, seed: int, geom: PatchGeometry,
              sampling: PatchSampling, pool: NDArray[np.int8]) -> dict[str, NDArray]:
    """Patches, targets and pool features (``X``) of training frame number ``k``."""
    rng = np.random.default_rng([int(seed), k, 1])
    ri = prepare(fr.depth_m, fr.intrinsics)
    d = frame_patches(ri, fr.label, fr.T_cam_head, geom, sampling, rng)
    d["X"] = patch_features(ri, d["v"], d["u"], geom, pool)
    d["frame"] = np.full(d["v"].size, k, np.int32)
    return d


def assemble(parts: list[dict], pool: NDArray[np.int8], seed: int) -> TrainingPatches:
    """One :class:`TrainingPatches` of the frames' parts (:func:`cut_frame`)."""
    def cat(key: str, dtype, shape=()) -> NDArray:
        if not parts:
            return np.zeros((0,) + shape, dtype)
        return np.concatenate([np.asarray(p[key], dtype) for p in parts])

    return TrainingPatches(
        pool=pool, X=cat("X", np.int16, (len(pool),)),
        is_head=cat("is_head", bool), offset_m=cat("offset_m", np.float32, (3,)),
        rotvec=cat("rotvec", np.float32, (3,)), frame=cat("frame", np.int32),
        info={"n_frames": len(parts), "seed": seed})


def build_training_patches(frames: Iterable[LabelledFrame], seed: int, geom: PatchGeometry,
                           sampling: PatchSampling, n_frames: int | None = None,
                           progress: Callable[[int, int], None] | None = None) -> TrainingPatches:
    """Cut the patches of ``frames`` and compute their pool features (pool drawn from
    ``seed``); ``n_frames`` is only for ``progress(done, total)``."""
    pool = feature_pool(seed, sampling)
    parts = []
    for k, fr in enumerate(frames):
        parts.append(cut_frame(fr, k, seed, geom, sampling, pool))
        if progress is not None:
            progress(k + 1, n_frames or 0)
    return assemble(parts, pool, seed)


def _render_and_cut(args) -> list[dict]:
    spec, lo, hi, geom, sampling, pool = args
    return [cut_frame(fr, fr.index, spec.seed, geom, sampling, pool)
            for fr in render_frames(spec, range(lo, hi))]


def rendered_parts(spec: FrameSpec, geom: PatchGeometry, sampling: PatchSampling,
                   jobs: int = 1, progress: Callable[[int, int], None] | None = None,
                   chunk: int = 100) -> list[dict]:
    """:func:`cut_frame` of every frame of ``spec`` (frame number = index), rendered in
    ``jobs`` processes; the result does not depend on ``jobs``."""
    pool = feature_pool(spec.seed, sampling)
    tasks = [(spec, lo, min(lo + chunk, spec.n_frames), geom, sampling, pool)
             for lo in range(0, spec.n_frames, chunk)]
    parts: list[dict] = []
    if jobs <= 1:
        results = map(_render_and_cut, tasks)
        for r in results:
            parts.extend(r)
            if progress is not None:
                progress(len(parts), spec.n_frames)
        return parts
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(jobs) as workers:
        for r in workers.imap(_render_and_cut, tasks):
            parts.extend(r)
            if progress is not None:
                progress(len(parts), spec.n_frames)
    return parts


def biwi_frames(root, step: int = 10, head_radius_m: float = 0.11) -> Iterator[LabelledFrame]:
    """Frames of a Biwi database folder with a pose, labelled ``head`` within ``head_radius_m``
    of the annotated head centre (the database has no per-pixel head labels here)."""
    from headadapt_cli.headpose.biwi import iter_biwi

    for k, fr in enumerate(f for f in iter_biwi(root, step=step) if f.T_cam_head is not None):
        d = fr.depth_mm.astype(np.float32) * np.float32(0.001)
        d[fr.depth_mm == 0] = np.nan
        K = fr.intrinsics
        H, W = d.shape
        x = (np.arange(W) - K.cx) / K.fx
        y = (np.arange(H) - K.cy) / K.fy
        assert fr.T_cam_head is not None  # frames without a pose are skipped above
        c = fr.T_cam_head[:3]
        with np.errstate(invalid="ignore"):
            r2 = ((x[None, :] * d - c[0]) ** 2 + (y[:, None] * d - c[1]) ** 2 + (d - c[2]) ** 2)
            label = (r2 < head_radius_m ** 2).astype(np.uint8)
        yield LabelledFrame(-1 - k, d, label, K, fr.T_cam_head, False)
