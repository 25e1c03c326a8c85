"""Head tracks from the depth frames of a recorded log (bag, rosbag2, MCAP).

The depth topic (sensor_msgs/Image, 16UC1 millimetres or 32FC1 metres) is streamed with its
``camera_info`` and ``/tf_static`` / ``/tf``, one frame at a time: memory stays bounded whatever
the log's length (in session mode, the default, each frame keeps its head's points for the
second pass: about 10 kB a frame, and one the first pass refused also every other depth
cell, 38 kB more at 640x480). Each frame's head pose is in the optical frame its header
names; the track in the robot base frame uses ``T_base_head = T_base_cam · T_cam_head`` with
``T_base_cam`` from the log's transforms at the frame's stamp, or from an extrinsics file
(:func:`headadapt_cli.logs.head.read_extrinsics`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.errors import InputError, UsageError
from headadapt_cli.headpose.stream import HeadPoseSample, estimate_frames, sample_of

if TYPE_CHECKING:
    from headadapt_cli.logs.head import HeadSamples


@dataclass(frozen=True)
class DepthHeadTrack:
    """Per depth frame: stamps ``t_ns`` (N,), ``T_cam_head`` (N, 7) (NaN rows: no pose),
    ``confidence`` (N,); ``T_base_head`` (N, 7) or ``None`` when ``T_base_cam`` is unknown
    (``base_error`` says why). ``reasons`` counts the frames without a pose by reason."""

    t_ns: NDArray[np.int64]
    T_cam_head: NDArray[np.float64]
    confidence: NDArray[np.float64]
    camera_frame: str
    depth_topic: str
    info_topic: str | None
    base_frame: str
    T_base_head: NDArray[np.float64] | None = None
    base_error: str | None = None
    reasons: dict[str, int] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.t_ns.size)

    @property
    def n_found(self) -> int:
        return int(np.isfinite(self.T_cam_head).all(axis=1).sum())


def _info_topic(depth_topic: str, found: dict, planned: str | None) -> str | None:
    """The camera_info beside the depth topic (same namespace), else the planned one."""
    ns = depth_topic.rsplit("/", 1)[0]
    same = f"{ns}/camera_info"
    if same in found and found[same].msgtype == "sensor_msgs/msg/CameraInfo":
        return same
    return planned


def choose_topics(found: dict, depth_topic: str | None, info_topic: str | None,
                  path: object) -> tuple[str, str | None]:
    """The depth topic and its camera_info topic (given, or found by the log's roles)."""
    from headadapt_cli.logs.topics import describe, plan_topics

    plan = plan_topics(found, {"depth": depth_topic, "camera_info": info_topic}, path)
    depth = plan["depth"]
    if depth is None:
        raise InputError(f"log has no depth image topic ({describe(found)}); choose one with "
                         "--depth-topic", path=path)
    info = info_topic or _info_topic(depth, found, plan["camera_info"])
    return depth, info


def depth_frames(log, depth_topic: str, info_topic: str | None,
                 intrinsics: PinholeCamera | None, tf=None, counts: Counter | None = None,
                 step: int = 1) -> Iterator[tuple[int, str, NDArray, PinholeCamera]]:
    """``(t_ns, frame_id, depth_m, intrinsics)`` of the depth topic of an open ``log``.

    PinholeCamera: ``intrinsics`` if given, else the latest camera_info (frames before the first
    one wait for it, up to 60 frames). ``tf`` (a :class:`TfTree`) receives the log's
    transforms on the way. Every ``step``-th frame is kept.
    """
    from headadapt_cli.logs.fields import camera_matrix, depth_m, frame_name, stamp_ns, transform7
    from headadapt_cli.logs.topics import TF_TYPES

    counts = counts if counts is not None else Counter()
    topics = [depth_topic] + ([info_topic] if info_topic else [])
    if tf is not None:
        topics += [t for t in ("/tf", "/tf_static") if t not in topics]
    K: PinholeCamera | None = intrinsics
    waiting: list[tuple[int, str, NDArray]] = []
    k = -1
    for topic, msgtype, log_ns, msg in log.messages(topics):
        if topic == depth_topic:
            k += 1
            if k % step:
                continue
            counts["frames"] += 1
            t_ns = stamp_ns(msg.header.stamp) or int(log_ns)
            frame = frame_name(msg.header.frame_id)
            where = {"path": log.path, "topic": topic, "time_s": t_ns * 1e-9}
            depth = depth_m(msg, **where)
            if K is None:
                waiting.append((t_ns, frame, depth))
                if len(waiting) > 60:
                    raise InputError(f"no camera_info on {info_topic or '(none)'} before 60 "
                                     "depth frames; give --intrinsics FX,FY,CX,CY or "
                                     "--info-topic", **where)
                continue
            yield t_ns, frame, depth, K
        elif topic == info_topic:
            if intrinsics is None:
                try:
                    K = PinholeCamera.from_K(camera_matrix(msg))
                except InputError as err:
                    raise InputError(str(err), path=log.path, topic=topic) from None
                for item in waiting:
                    yield (*item, K)
                waiting.clear()
        elif tf is not None and msgtype in TF_TYPES:
            static = topic == "/tf_static"
            for tr in msg.transforms:
                tf.add(frame_name(tr.header.frame_id), frame_name(tr.child_frame_id),
                       stamp_ns(tr.header.stamp), transform7(tr.transform), static)
    if waiting:
        raise InputError(f"no camera_info for the depth frames (looked on "
                         f"{info_topic or 'no topic'}); give --intrinsics FX,FY,CX,CY or "
                         "--info-topic", path=log.path, topic=depth_topic)


def estimate_log(path: str | Path, *, depth_topic: str | None = None,
                 info_topic: str | None = None, intrinsics: PinholeCamera | None = None,
                 base_frame: str = "base", extrinsics: str | Path | None = None, model=None,
                 step: int = 1, salvage: bool = False,
                 progress: Callable[[float], None] | None = None,
                 max_message_mb: float | None = None, session: bool = True) -> DepthHeadTrack:
    """Head pose of every depth frame of the log at ``path`` (see the module docstring);
    ``max_message_mb``: the reader's message size limit (its default when ``None``)."""
    from headadapt_cli.logs import open_log

    limit = {} if max_message_mb is None else {"max_message_mb": max_message_mb}
    with open_log(path, salvage=salvage, **limit) as log:
        return estimate_open_log(log, depth_topic=depth_topic, info_topic=info_topic,
                                 intrinsics=intrinsics, base_frame=base_frame,
                                 extrinsics=extrinsics, model=model, step=step,
                                 progress=progress, session=session)


def estimate_open_log(log, *, depth_topic: str | None = None, info_topic: str | None = None,
                      intrinsics: PinholeCamera | None = None, base_frame: str = "base",
                      extrinsics: str | Path | None = None, model=None, step: int = 1,
                      progress: Callable[[float], None] | None = None,
                      session: bool = True) -> DepthHeadTrack:
    """:func:`estimate_log` on an open :class:`~headadapt_cli.logs.LogReader` (the hook for
    ``ingest --head-source depth``: ``depth_topic``/``info_topic`` as its topic plan chose);
    ``session``: the second pass of :mod:`.session` (else every frame alone)."""
    from headadapt_cli.headpose.modelio import load_model
    from headadapt_cli.logs.head import apply_extrinsics, read_extrinsics
    from headadapt_cli.logs.tf import TfTree

    if step < 1:
        raise UsageError(f"--step must be at least 1, not {step}")
    path = log.path
    tf = TfTree()
    ext = read_extrinsics(extrinsics, base_frame) if extrinsics else []
    anyframe = apply_extrinsics(tf, ext)
    counts: Counter = Counter()
    samples: list[HeadPoseSample] = []
    found = log.topics()
    depth, info = choose_topics(found, depth_topic, info_topic, path)
    n_total = max(found[depth].count // step, 1)
    frames = depth_frames(log, depth, info, intrinsics, tf, counts, step)
    model = load_model() if model is None else model      # the first pass's and the session's
    stamped: list[tuple[int, str]] = []
    ests = []
    for stamp, frame_id, est in estimate_frames(_required(frames, tf), model, keep_points=session):
        stamped.append((stamp, frame_id))
        if session:
            ests.append(est)
        else:
            samples.append(sample_of(stamp, frame_id, est))
        if progress is not None and len(stamped) % 16 == 0:
            progress(len(stamped) / n_total)
    if not stamped:
        raise InputError("depth topic has no frame", path=path, topic=depth)
    extra: dict[str, int] = {}
    if session:
        from headadapt_cli.headpose.session import session_poses

        ests, sc = session_poses(ests, model=model)
        samples = [sample_of(t, f, e) for (t, f), e in zip(stamped, ests)]
        extra = {"session_segments": sc["segments"], "session_refitted": sc["refitted"],
                 "session_recovered": sc["recovered"]}
    t_ns = np.array([s.t_ns for s in samples], np.int64)
    T = np.full((len(samples), 7), np.nan)
    for i, s in enumerate(samples):
        if s.T_cam_head is not None:
            T[i] = s.T_cam_head
    reasons = Counter(s.reason.split(" (")[0] for s in samples if s.reason is not None)
    frames_ids = sorted({s.frame_id for s in samples})
    if len(frames_ids) > 1:
        raise InputError(f"depth frames name several optical frames ({', '.join(frames_ids)})",
                         path=path, topic=depth)
    cam = frames_ids[0]
    T_base, base_error = _to_base(tf, base_frame, cam, t_ns, T, anyframe)
    return DepthHeadTrack(t_ns, T, np.array([s.confidence for s in samples]), cam, depth, info,
                          base_frame, T_base, base_error, dict(reasons),
                          {"frames": len(samples), "found": int(np.isfinite(T).all(1).sum()),
                           "refined": sum(s.refined for s in samples), **extra})


def estimate_head_from_depth(log, depth_topic: str | None, *, base_frame: str,
                             extrinsics: str | Path | None, session: bool = True) -> HeadSamples:
    """Head poses in ``base_frame`` from the depth frames of an open ``log`` (the hook for
    ``ingest --head-source depth``), in session mode unless ``session`` is off; frames without
    a pose are NaN rows, counted by reason. Poses that cannot be put in ``base_frame`` are an
    error."""
    from headadapt_cli.logs.head import make_head_samples

    track = estimate_open_log(log, depth_topic=depth_topic, info_topic=None,
                              base_frame=base_frame, extrinsics=extrinsics, session=session)
    if track.T_base_head is None:
        raise InputError(f"depth head poses cannot be put in {base_frame!r}: "
                         f"{track.base_error}", path=getattr(log, "path", None),
                         topic=track.depth_topic)
    counts = {f"no_pose: {reason}": n for reason, n in track.reasons.items()}
    return make_head_samples(track.t_ns, track.T_base_head, 0, "depth", track.depth_topic,
                             (track.camera_frame,), counts)


def _required(frames, tf):
    """Pass frames on, asking ``tf`` to keep the history of each new optical frame's chain."""
    seen: set[str] = set()
    for fr in frames:
        if fr[1] not in seen:
            seen.add(fr[1])
            tf.require(fr[1])
        yield fr


def _to_base(tf, base: str, cam: str, t_ns: NDArray, T_cam_head: NDArray,
             anyframe: dict) -> tuple[NDArray | None, str | None]:
    from headadapt_cli.geometry import pose_mul
    from headadapt_cli.logs.head import ANY_FRAME

    try:
        if ANY_FRAME in anyframe:
            e = anyframe[ANY_FRAME]
            T_parent_cam = np.broadcast_to(np.asarray(e.T_parent_child), (len(t_ns), 7))
            T_base_cam = (T_parent_cam if e.parent == base
                          else pose_mul(tf.lookup(base, e.parent, t_ns), T_parent_cam))
        elif cam == base:
            return T_cam_head.copy(), None
        else:
            if not cam:
                return None, "the depth images have an empty frame_id"
            T_base_cam = tf.lookup(base, cam, t_ns)
    except InputError as err:
        return None, str(err)
    return pose_mul(T_base_cam, T_cam_head), None


def write_tracks(out: str | Path, track: DepthHeadTrack, frame: str = "both") -> list[Path]:
    """Write the head track(s): ``frame`` ``base`` (``out``), ``camera`` (``out``) or ``both``
    (base at ``out``, camera at ``<stem>_cam<suffix>``; camera only at ``out`` when the base
    frame is unknown). Columns ``time,x,y,z,qx,qy,qz,qw``, time [s] in the log's clock (the
    frames' stamps, as recorded)."""
    from headadapt_cli.headtrack import write_head_track
    from headadapt_cli.model import HeadTrack

    out = Path(out)
    if out.suffix.lower() not in (".csv", ".parquet"):
        raise UsageError(f"head track output must end in .csv or .parquet, not {out.name!r}")
    t_s = (track.t_ns - track.t_ns[0]) * 1e-9
    counts = dict(track.counts)
    written: list[tuple[Path, NDArray, str]] = []
    cam_out = out.with_name(f"{out.stem}_cam{out.suffix}")
    if frame in ("base", "both") and track.T_base_head is not None:
        written.append((out, track.T_base_head, f"depth head pose in {track.base_frame}"))
        if frame == "both":
            written.append((cam_out, track.T_cam_head, f"depth head pose in {track.camera_frame}"))
    elif frame == "base":
        raise InputError(f"no base-frame head track: {track.base_error}; give --extrinsics FILE "
                         "or --frame camera")
    else:
        written.append((out, track.T_cam_head, f"depth head pose in {track.camera_frame}"))
    for p, T, source in written:
        write_head_track(p, HeadTrack(t_s=t_s, T_base_head=T, source=source, counts=counts,
                                      t_origin_ns=int(track.t_ns[0])))
    return [p for p, _, _ in written]
