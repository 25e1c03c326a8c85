"""Reader and writer of the Biwi Kinect Head Pose Database layout (Fanelli et al., IJCV 2013).

A sequence folder holds, per frame ``XXXXX``:

- ``frame_XXXXX_depth.bin``: little-endian int32 width, int32 height, then runs until
  width·height pixels are filled: int32 number of empty pixels (depth 0), int32 number of full
  pixels, that many int16 depths [mm]; row-major.
- ``frame_XXXXX_pose.txt``: the 3x3 rotation (three rows), a blank line, the head centre [mm],
  in the depth camera frame.
- ``depth.cal`` (and ``rgb.cal``): blocks separated by blank lines: the 3x3 intrinsics, the
  distortion coefficients, the 3x3 extrinsic rotation, the translation [mm], and optionally the
  image width and height.

Conventions read here: the depth camera frame is the optical frame (x right, y down, z forward),
and the rotation ``R`` has the head's axes as columns with ``R = I`` for a frontal head whose axes
are the camera's; in METHOD.md's head frame that is ``R_cam_head = R·R_FRONTAL`` (pass
``transpose=True`` to read the block as ``Rᵀ``). The database root may hold sequence folders
``01`` … ``24``; both a root and a single sequence can be read.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.errors import InputError
from headadapt_cli.geometry import matrix_to_quat, quat_to_matrix
from headadapt_cli.headpose.frames import R_FRONTAL

_FRAME_RE = re.compile(r"^frame_(\d+)_depth\.bin$")


@dataclass(frozen=True)
class BiwiCalibration:
    """A ``.cal`` file: ``K`` (3, 3), ``distortion`` (n,), extrinsic ``R`` (3, 3) and ``t_mm``
    (3,), image ``size`` (width, height) or None."""

    K: NDArray[np.float64]
    distortion: NDArray[np.float64]
    R: NDArray[np.float64]
    t_mm: NDArray[np.float64]
    size: tuple[int, int] | None = None

    @property
    def intrinsics(self) -> PinholeCamera:
        return PinholeCamera.from_K(self.K)


@dataclass(frozen=True, eq=False)
class BiwiFrame:
    """One frame: ``depth_mm`` (H, W) uint16 (0 = no return), ``T_cam_head`` (7,) [m] or None
    when the frame has no pose file, the sequence's depth intrinsics."""

    sequence: str
    index: int
    depth_mm: NDArray[np.uint16]
    T_cam_head: NDArray[np.float64] | None
    intrinsics: PinholeCamera


# --- depth.bin ---------------------------------------------------------------------------------

def read_depth_bin(path: str | Path) -> NDArray[np.uint16]:
    """(H, W) uint16 depth [mm] of a run-length compressed ``frame_XXXXX_depth.bin``."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise InputError(f"cannot read Biwi depth file ({err.strerror})", path=path) from err
    if len(data) < 8:
        raise InputError("Biwi depth file is shorter than its 8-byte header", path=path)
    w, h = struct.unpack_from("<ii", data, 0)
    if not (0 < w <= 8192 and 0 < h <= 8192):
        raise InputError(f"Biwi depth file has an implausible size {w}x{h}", path=path)
    n = w * h
    out = np.zeros(n, np.int16)
    p, pos = 0, 8
    while p < n:
        if pos + 8 > len(data):
            raise InputError(f"Biwi depth file is truncated after {p} of {n} pixels", path=path)
        empty, full = struct.unpack_from("<ii", data, pos)
        pos += 8
        if empty < 0 or full < 0 or p + empty + full > n or pos + 2 * full > len(data):
            raise InputError(f"Biwi depth file has a corrupt run at pixel {p} (empty {empty}, "
                             f"full {full})", path=path)
        p += empty
        out[p:p + full] = np.frombuffer(data, "<i2", full, pos)
        pos += 2 * full
        p += full
    return np.maximum(out, 0).astype(np.uint16).reshape(h, w)


def write_depth_bin(path: str | Path, depth_mm: NDArray) -> None:
    """Write (H, W) depth [mm] (0 = no return, values ≤ 32767) in the Biwi run-length layout."""
    d = np.asarray(depth_mm)
    if d.ndim != 2 or d.dtype.kind not in "ui":
        raise InputError(f"depth must be a 2-D integer array [mm], not {d.dtype} {d.shape}")
    if d.size and int(d.max()) > 32767:
        raise InputError("depth above 32767 mm does not fit the Biwi int16 layout")
    flat = d.reshape(-1).astype(np.int16)
    full = flat != 0
    # boundaries where fullness changes: runs alternate empty, full, empty, ...
    edges = np.flatnonzero(np.diff(full.astype(np.int8))) + 1
    bounds = np.concatenate([[0], edges, [flat.size]])
    parts = [struct.pack("<ii", d.shape[1], d.shape[0])]
    i = 0
    starts_full = bool(full[0]) if flat.size else False
    segs = list(zip(bounds[:-1], bounds[1:], strict=True))
    if starts_full:
        segs.insert(0, (0, 0))
    while i < len(segs):
        e0, e1 = segs[i]
        f0, f1 = segs[i + 1] if i + 1 < len(segs) else (e1, e1)
        parts.append(struct.pack("<ii", int(e1 - e0), int(f1 - f0)))
        parts.append(flat[f0:f1].astype("<i2").tobytes())
        i += 2
    Path(path).write_bytes(b"".join(parts))


# --- pose.txt and .cal ---------------------------------------------------------------------------

def _blocks(path: Path) -> list[list[float]]:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read Biwi text file ({err})", path=path) from err
    blocks: list[list[float]] = []
    cur: list[float] = []
    for line in text.splitlines():
        if not line.strip():
            if cur:
                blocks.append(cur)
                cur = []
            continue
        try:
            cur.extend(float(x) for x in line.split())
        except ValueError as err:
            raise InputError(f"non-numeric value in Biwi text file: {line.strip()!r}",
                             path=path) from err
    if cur:
        blocks.append(cur)
    return blocks


def read_pose_txt(path: str | Path, transpose: bool = False) -> NDArray[np.float64]:
    """``T_cam_head`` (7,) [m] of a ``frame_XXXXX_pose.txt`` (module docstring)."""
    path = Path(path)
    vals = [v for b in _blocks(path) for v in b]
    if len(vals) != 12:
        raise InputError(f"Biwi pose file must hold 12 numbers (3x3 rotation, centre), "
                         f"not {len(vals)}", path=path)
    R = np.array(vals[:9]).reshape(3, 3)
    if transpose:
        R = R.T
    if abs(np.linalg.det(R) - 1.0) > 0.05 or np.abs(R @ R.T - np.eye(3)).max() > 0.05:
        raise InputError("Biwi pose file holds no rotation matrix", path=path)
    return np.concatenate([np.array(vals[9:]) / 1000.0, matrix_to_quat(R @ R_FRONTAL)])


def write_pose_txt(path: str | Path, T_cam_head: NDArray) -> None:
    """Write ``T_cam_head`` (7,) [m] as a Biwi pose file."""
    T = np.asarray(T_cam_head, dtype=float)
    R = quat_to_matrix(T[3:]) @ R_FRONTAL.T
    rows = "\n".join(" ".join(f"{v:.9g}" for v in r) for r in R)
    Path(path).write_text(f"{rows}\n\n{' '.join(f'{v:.9g}' for v in T[:3] * 1000.0)}\n")


def read_cal(path: str | Path) -> BiwiCalibration:
    """A Biwi ``depth.cal`` / ``rgb.cal`` (module docstring)."""
    path = Path(path)
    b = _blocks(path)
    if len(b) < 4 or len(b[0]) != 9 or len(b[2]) != 9 or len(b[3]) != 3:
        raise InputError("Biwi calibration must hold blocks of 9 (intrinsics), n (distortion), "
                         "9 (rotation) and 3 (translation) numbers", path=path)
    size = None
    if len(b) > 4 and len(b[4]) == 2:
        size = (int(b[4][0]), int(b[4][1]))
    K = np.array(b[0]).reshape(3, 3)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError("Biwi calibration has no positive focal lengths", path=path)
    return BiwiCalibration(K, np.array(b[1]), np.array(b[2]).reshape(3, 3), np.array(b[3]), size)


def write_cal(path: str | Path, cal: BiwiCalibration) -> None:
    """Write a Biwi calibration file."""
    def rows(M: NDArray) -> str:
        return "\n".join(" ".join(f"{v:.9g}" for v in r) for r in np.atleast_2d(M))

    parts = [rows(cal.K), rows(cal.distortion), rows(cal.R), rows(cal.t_mm)]
    if cal.size is not None:
        parts.append(f"{cal.size[0]} {cal.size[1]}")
    Path(path).write_text("\n\n".join(parts) + "\n")


# --- folders -----------------------------------------------------------------------------------

def sequence_folders(root: str | Path) -> list[Path]:
    """The sequence folders under ``root`` (``root`` itself when it holds ``depth.cal``)."""
    root = Path(root)
    if not root.is_dir():
        raise InputError("no such Biwi folder", path=root)
    if (root / "depth.cal").is_file():
        return [root]
    seqs = sorted(p for p in root.iterdir() if p.is_dir() and (p / "depth.cal").is_file())
    if not seqs:
        raise InputError("not a Biwi folder: no depth.cal in it or in its sub-folders", path=root)
    return seqs


def iter_biwi(root: str | Path, *, transpose: bool = False,
              step: int = 1) -> Iterator[BiwiFrame]:
    """Frames of every sequence under ``root`` (every ``step``-th frame), in order."""
    for seq in sequence_folders(root):
        intr = read_cal(seq / "depth.cal").intrinsics
        frames = sorted((int(m.group(1)), p) for p in seq.iterdir()
                        if (m := _FRAME_RE.match(p.name)))
        for k, (i, p) in enumerate(frames):
            if k % step:
                continue
            pose = p.with_name(p.name.replace("_depth.bin", "_pose.txt"))
            T = read_pose_txt(pose, transpose) if pose.is_file() else None
            yield BiwiFrame(seq.name, i, read_depth_bin(p), T, intr)
