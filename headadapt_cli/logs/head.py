"""Head poses of a log in the robot base frame: ``T_base_head = T_base_cam · T_cam_head``.

Sources: a PoseStamped/TransformStamped topic in the camera frame named by
each message's header (``topic``), a tf frame (``tf``), or depth frames through the head-pose
estimator (``depth``; :func:`headadapt_cli.headpose.logtrack.estimate_head_from_depth` makes
its :class:`HeadSamples`). ``T_base_cam`` comes from ``/tf_static`` and ``/tf`` or from an
extrinsics file, which wins over the log.

Extrinsics file (YAML or JSON): one transform, or ``transforms:`` a list of them::

    parent: base                      # default: the base frame
    child: camera_rgb_optical_frame   # default: the frame of the head messages, whatever it is
    translation: [x, y, z]            # [m]
    rotation: [qx, qy, qz, qw]        # or matrix: 4x4 homogeneous instead of both
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.errors import InputError
from headadapt_cli.geometry import matrix_to_pose, normalize_poses, pose_mul
from headadapt_cli.logs.series import Series
from headadapt_cli.logs.tf import TfTree

ANY_FRAME = "*"


@dataclass(frozen=True)
class Extrinsic:
    """``T_parent_child`` [m, quaternion xyzw]; ``child`` ``*``: the head messages' frame."""

    parent: str
    child: str
    T_parent_child: tuple[float, ...]


@dataclass(frozen=True)
class HeadSamples:
    """Raw head poses: stamps ``t_ns`` (N,) increasing, ``T_base_head`` (N, 7) with NaN rows
    for invalid samples (NaN, zero quaternion); ``counts`` of cleaning."""

    t_ns: NDArray[np.int64]
    T_base_head: NDArray[np.float64]
    source: str
    topic: str | None
    frames: tuple[str, ...] = ()
    counts: dict[str, int] = field(default_factory=dict)


#: a rotation matrix of an extrinsics file is orthonormal (RᵀR = I, det R = 1) to within this
ROTATION_TOL = 1e-6


def read_extrinsics(path: str | Path, base_frame: str) -> list[Extrinsic]:
    """Parse an extrinsics file (see the module docstring). Every problem is one line naming
    the file and the transform: bad syntax (with its line), a shape that is not a transform or
    a list of them, a non-orthonormal rotation matrix (tolerance ``ROTATION_TOL``), a zero or
    non-finite quaternion, a translation beyond ``WORKSPACE_M``."""
    from headadapt_cli.ranges import WORKSPACE_M

    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        why = err.strerror if isinstance(err, OSError) else "not UTF-8 text"
        raise InputError(f"cannot read extrinsics file ({why})", path=path) from err
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            from ruamel.yaml import YAML

            data = YAML(typ="safe").load(text)
    except Exception as err:  # json and ruamel raise several types for bad syntax
        raise InputError(f"extrinsics file does not parse ({_parse_error(err)})",
                         path=path) from err
    items = data.get("transforms", [data]) if isinstance(data, dict) else None
    if not isinstance(items, list) or not items:
        got = type(items).__name__ if isinstance(data, dict) else type(data).__name__
        raise InputError("extrinsics file must hold a transform (parent, child, translation, "
                         f"rotation or matrix) or 'transforms: [...]' a list of them, not {got}",
                         path=path)
    out = []
    for i, item in enumerate(items):
        where = f"transform {i + 1}"
        if not isinstance(item, dict):
            raise InputError(f"{where}: expected a mapping with translation and rotation (or "
                             f"matrix), not {type(item).__name__}", path=path)
        try:
            if "matrix" in item:
                M = np.asarray(item["matrix"], dtype=float).reshape(4, 4)
                problem = _rigid_matrix_problem(M)
                if problem is not None:
                    raise InputError(f"{where}: matrix {problem}", path=path)
                pose = matrix_to_pose(M)
            else:
                pose = np.concatenate([np.asarray(item["translation"], dtype=float).reshape(3),
                                       np.asarray(item["rotation"], dtype=float).reshape(4)])
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"{where}: needs translation [x,y,z] and rotation "
                             f"[qx,qy,qz,qw], or a 4x4 matrix ({type(err).__name__}: {err})",
                             path=path) from err
        if not np.isfinite(pose).all():
            raise InputError(f"{where}: values must be finite numbers", path=path)
        if np.linalg.norm(pose[3:]) < 1e-6:
            raise InputError(f"{where}: rotation is a zero quaternion", path=path)
        if np.linalg.norm(pose[:3]) > WORKSPACE_M:
            raise InputError(f"{where}: translation {pose[:3].tolist()} is beyond "
                             f"{WORKSPACE_M:g} m (metres expected)", path=path)
        pose, _ = normalize_poses(pose)
        out.append(Extrinsic(str(item.get("parent", base_frame)).lstrip("/"),
                             str(item.get("child", ANY_FRAME)).lstrip("/"),
                             tuple(float(v) for v in pose)))
    return out


def _rigid_matrix_problem(M: NDArray[np.float64]) -> str | None:
    """Why the 4x4 ``M`` is not a rigid transform, or None."""
    if not np.isfinite(M).all():
        return "has values that are not finite"
    if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0, atol=ROTATION_TOL):
        return f"last row is {M[3].tolist()}, expected [0, 0, 0, 1]"
    R = M[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > ROTATION_TOL:
        return (f"rotation is not orthonormal (|RᵀR − I| up to {err:.2g}, tolerance "
                f"{ROTATION_TOL:g}: sheared or scaled)")
    if np.linalg.det(R) < 0:
        return "rotation is a reflection (det R = −1)"
    return None


def _parse_error(err: Exception) -> str:
    """A syntax error of json or ruamel as one line: where, and what."""
    if isinstance(err, json.JSONDecodeError):
        return f"line {err.lineno}, column {err.colno}: {err.msg}"
    mark = getattr(err, "problem_mark", None)
    problem = getattr(err, "problem", None) or getattr(err, "context", None)
    if mark is not None and problem:
        return f"line {mark.line + 1}, column {mark.column + 1}: {problem}"
    return " ".join(str(err).split())


def apply_extrinsics(tf: TfTree, extrinsics: list[Extrinsic]) -> dict[str, Extrinsic]:
    """Fix the named edges in ``tf``; return the one for ``*`` (any head frame), if given."""
    anyframe = {}
    for e in extrinsics:
        if e.child == ANY_FRAME:
            anyframe[ANY_FRAME] = e
        else:
            tf.fix(e.parent, e.child, list(e.T_parent_child))
    return anyframe


def _base_from_frame(tf: TfTree, base: str, frame: str, t_ns: NDArray[np.int64],
                     anyframe: dict[str, Extrinsic], where: dict) -> NDArray[np.float64]:
    """``T_base_frame`` at ``t_ns``."""
    if ANY_FRAME in anyframe:
        e = anyframe[ANY_FRAME]
        T = np.broadcast_to(np.asarray(e.T_parent_child), (len(t_ns), 7))
        if e.parent == base:
            return T
        return pose_mul(tf.lookup(base, e.parent, t_ns), T)
    if frame == base:
        return np.broadcast_to(np.array([0, 0, 0, 0, 0, 0, 1.0]), (len(t_ns), 7))
    if not frame:
        raise InputError("head poses have an empty header frame: give --extrinsics FILE with "
                         "T_base_cam", **where)
    try:
        return tf.lookup(base, frame, t_ns)
    except InputError as err:
        raise InputError(str(err), **where) from None


def head_from_topic(head: Series | None, frames: tuple[str, ...], tf: TfTree, base: str,
                    extrinsics: list[Extrinsic], where: dict) -> HeadSamples:
    """Head poses of a stamped-pose topic, each in the frame its header names."""
    if head is None or len(head) == 0:
        raise InputError("head topic has no message", **where)
    anyframe = apply_extrinsics(tf, extrinsics)
    T_frame_head, non_unit = normalize_poses(head.values[:, :7])
    T = np.full((len(head), 7), np.nan)
    frame_idx = head.values[:, 7].astype(int)
    for k, frame in enumerate(frames):
        sel = frame_idx == k
        if sel.any():
            T_base_frame = _base_from_frame(tf, base, frame, head.t_ns[sel], anyframe, where)
            T[sel] = pose_mul(T_base_frame, T_frame_head[sel])
    return make_head_samples(head.t_ns, T, non_unit, "topic", where.get("topic"), frames,
                             head.counts)


def head_from_tf(tf: TfTree, base: str, frame: str, extrinsics: list[Extrinsic],
                 where: dict) -> HeadSamples:
    """Head poses of a tf frame, at the stamps of the transforms that move it."""
    apply_extrinsics(tf, extrinsics)
    rows = tf.dynamic.get(frame)
    if rows is None or not len(rows):
        known = ", ".join(tf.frames()) or "none"
        kind = "static" if frame in tf.static else "absent"
        raise InputError(f"tf frame {frame!r} is {kind}, not a moving head (frames: {known}); "
                         "choose one with --head-frame", **where)
    t_ns, _ = rows.arrays()
    t_ns = np.unique(t_ns)
    return make_head_samples(t_ns, tf.lookup(base, frame, t_ns), 0, "tf", None, (frame,), {})


def make_head_samples(t_ns: NDArray[np.int64], T: NDArray[np.float64], non_unit: int,
                      source: str, topic: str | None, frames: tuple[str, ...],
                      counts: dict[str, int]) -> HeadSamples:
    """:class:`HeadSamples` of ``T`` (N, 7) at ``t_ns``, normalised, with the counts of
    samples, missing ones and ``non_unit`` quaternions normalised before."""
    T, _ = normalize_poses(T)
    counts = dict(counts)
    counts["samples"] = len(t_ns)
    counts["missing"] = int(np.count_nonzero(~np.isfinite(T).all(axis=1)))
    counts["normalised"] = non_unit
    return HeadSamples(np.asarray(t_ns, dtype=np.int64), T, source, topic, frames, counts)

