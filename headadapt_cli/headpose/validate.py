"""Accuracy figures of a head-pose model on rendered frames with known head poses.

Per-angle errors are those of ``yaw, pitch, roll`` (:func:`frames.ypr_from_matrix`), wrapped to
±180°; the geodesic error is the angle of ``R_trueᵀ·R_est``; the centre error the distance of
the head centres. Detection is over frames with a person; ``false_poses`` counts poses on frames
without one.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.geometry import quat_to_matrix, rotation_distance
from headadapt_cli.headpose.estimate import estimate_frame
from headadapt_cli.headpose.frames import ypr_from_matrix
from headadapt_cli.headpose.trainset import LabelledFrame


@dataclass(frozen=True)
class PoseErrors:
    """Per found frame: ``ypr_deg`` (n, 3) absolute angle errors, ``geodesic_deg`` (n,),
    ``centre_mm`` (n,)."""

    ypr_deg: NDArray[np.float64]
    geodesic_deg: NDArray[np.float64]
    centre_mm: NDArray[np.float64]


def pose_errors(T_est: NDArray, T_true: NDArray) -> PoseErrors:
    """Errors of estimated poses (n, 7) against the truth (n, 7)."""
    T_est, T_true = np.atleast_2d(T_est), np.atleast_2d(T_true)
    a = ypr_from_matrix(quat_to_matrix(T_est[:, 3:]))
    b = ypr_from_matrix(quat_to_matrix(T_true[:, 3:]))
    d = np.degrees(np.abs((a - b + np.pi) % (2 * np.pi) - np.pi))
    g = np.degrees(rotation_distance(T_est[:, 3:], T_true[:, 3:]))
    c = 1000.0 * np.linalg.norm(T_est[:, :3] - T_true[:, :3], axis=1)
    return PoseErrors(d, np.atleast_1d(g), c)


@dataclass(frozen=True)
class Figures:
    """Summary figures: MAE per angle [deg], geodesic median/mean/p90 [deg], centre median/mean
    [mm], detection rate, false poses, frame counts and time per frame [ms]."""

    mae_yaw_deg: float
    mae_pitch_deg: float
    mae_roll_deg: float
    median_geodesic_deg: float
    mean_geodesic_deg: float
    p90_geodesic_deg: float
    median_centre_mm: float
    mean_centre_mm: float
    detection_rate: float
    false_poses: int
    n_person_frames: int
    n_empty_frames: int
    ms_per_frame: float

    def to_dict(self) -> dict:
        """Plain JSON values (``None`` for a figure without frames)."""
        return {k: ((None if v != v else round(v, 4)) if isinstance(v, float) else v)
                for k, v in asdict(self).items()}


def evaluate(model, frames: Iterable[LabelledFrame], use_forest_only: bool = False,
             progress: Callable[[int], None] | None = None) -> tuple[Figures, PoseErrors]:
    """Run ``model`` on ``frames`` and summarise (``use_forest_only``: the voted poses, before
    refinement). The time per frame covers the estimator only, not the rendering."""
    est_T, true_T, n_person, n_empty, false_poses, found = [], [], 0, 0, 0, 0
    elapsed = 0.0
    for k, fr in enumerate(frames):
        t0 = time.perf_counter()
        est = estimate_frame(model, fr.depth_m, fr.intrinsics)
        elapsed += time.perf_counter() - t0
        if fr.T_cam_head is None:
            n_empty += 1
            false_poses += int(est.found)
        else:
            n_person += 1
            if est.found:
                found += 1
                est_T.append(est.T_cam_head_forest if use_forest_only else est.T_cam_head)
                true_T.append(fr.T_cam_head)
        if progress is not None:
            progress(k + 1)
    n = n_person + n_empty
    if est_T:
        e = pose_errors(np.array(est_T), np.array(true_T))
    else:
        e = PoseErrors(np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    nan = float("nan")

    def stat(fn, a):
        return float(fn(a)) if a.size else nan

    fig = Figures(
        mae_yaw_deg=stat(np.mean, e.ypr_deg[:, 0]), mae_pitch_deg=stat(np.mean, e.ypr_deg[:, 1]),
        mae_roll_deg=stat(np.mean, e.ypr_deg[:, 2]),
        median_geodesic_deg=stat(np.median, e.geodesic_deg),
        mean_geodesic_deg=stat(np.mean, e.geodesic_deg),
        p90_geodesic_deg=stat(lambda a: np.percentile(a, 90), e.geodesic_deg),
        median_centre_mm=stat(np.median, e.centre_mm), mean_centre_mm=stat(np.mean, e.centre_mm),
        detection_rate=found / n_person if n_person else nan, false_poses=false_poses,
        n_person_frames=n_person, n_empty_frames=n_empty,
        ms_per_frame=1000.0 * elapsed / n if n else nan)
    return fig, e
