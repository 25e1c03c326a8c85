"""Head poses over a stream of depth frames, one frame at a time.

Each frame is ``(t_ns, frame_id, depth, intrinsics)``: stamp [ns], the optical frame named by the
image header, depth (H, W) float32 metres with NaN (or 0) for no return or uint16 millimetres
with 0, and the intrinsics (:class:`~headadapt_cli.camera.PinholeCamera` or the 3x3 / 9-value
camera matrix). Frames are independent: smoothing over time is the EMA of METHOD.md, applied
downstream.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.errors import InputError
from headadapt_cli.headpose.estimate import HeadPoseEstimate, estimate_frame

DepthFrame = tuple[int, str, NDArray, "PinholeCamera | ArrayLike"]


@dataclass(frozen=True)
class HeadPoseSample:
    """The head pose of one frame: ``T_cam_head`` (7,) in ``frame_id`` or ``None`` with
    ``reason``; ``confidence`` in [0, 1], ``n_votes``, ``refined`` (the fit to the head shape
    model was accepted)."""

    t_ns: int
    frame_id: str
    T_cam_head: NDArray[np.float64] | None
    confidence: float
    n_votes: int
    reason: str | None = None
    refined: bool = False

    @property
    def found(self) -> bool:
        return self.T_cam_head is not None


def as_intrinsics(intrinsics: PinholeCamera | ArrayLike) -> PinholeCamera:
    """:class:`~headadapt_cli.camera.PinholeCamera` of a camera or of a camera matrix (3x3 or
    9 values)."""
    if isinstance(intrinsics, PinholeCamera):
        return intrinsics
    return PinholeCamera.from_K(intrinsics)


def estimate_stream(frames: Iterable[DepthFrame], model=None) -> Iterator[HeadPoseSample]:
    """One :class:`HeadPoseSample` per frame of ``frames`` (lazy; ``model`` default: shipped).

    A frame of the wrong shape or type raises :class:`InputError` naming its time.
    """
    for t_ns, frame_id, est in estimate_frames(frames, model):
        yield sample_of(t_ns, frame_id, est)


def estimate_frames(frames: Iterable[DepthFrame], model=None, keep_points: bool = False
                    ) -> Iterator[tuple[int, str, HeadPoseEstimate]]:
    """``(t_ns, frame_id, estimate)`` per frame (:func:`estimate_stream`; ``keep_points`` as in
    :func:`~headadapt_cli.headpose.estimate.estimate_frame`)."""
    from headadapt_cli.headpose.modelio import load_model

    model = load_model() if model is None else model
    for t_ns, frame_id, depth, intrinsics in frames:
        try:
            est = estimate_frame(model, depth, as_intrinsics(intrinsics), keep_points=keep_points)
        except InputError as err:
            raise InputError(f"frame {frame_id or '(no frame id)'}: {err}",
                             time_s=int(t_ns) * 1e-9) from err
        yield int(t_ns), frame_id, est


def sample_of(t_ns: int, frame_id: str, est: HeadPoseEstimate) -> HeadPoseSample:
    """The :class:`HeadPoseSample` of one frame's estimate."""
    return HeadPoseSample(t_ns, frame_id, est.T_cam_head, est.confidence, est.n_votes,
                          est.reason, est.refined)
