"""Reading fields of decoded messages the same way whatever the ROS version or container.

Stamps are ``builtin_interfaces/Time`` (``sec``, ``nanosec``) in both ROS 1 and ROS 2 objects
from rosbags; frame names lose a leading ``/`` (tf1 style). Images: depth to metres from
``16UC1``/``mono16`` millimetres or ``32FC1`` metres, colour to RGB from ``rgb8``/``bgr8``/...
after checking ``step`` and ``is_bigendian``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.errors import InputError

DEPTH_ENCODINGS = {"16UC1": "u2", "mono16": "u2", "32FC1": "f4"}
COLOR_ENCODINGS = {"rgb8": (3, (0, 1, 2)), "bgr8": (3, (2, 1, 0)), "rgba8": (4, (0, 1, 2)),
                   "bgra8": (4, (2, 1, 0)), "mono8": (1, (0, 0, 0))}


def stamp_ns(t: Any) -> int:
    """Nanoseconds of a ``Time``."""
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def frame_name(frame_id: str) -> str:
    """A tf frame name without the leading ``/`` of tf1."""
    return frame_id.lstrip("/")


def pose7(pose: Any) -> list[float]:
    """``geometry_msgs/Pose`` -> ``[x, y, z, qx, qy, qz, qw]``."""
    p, q = pose.position, pose.orientation
    return [p.x, p.y, p.z, q.x, q.y, q.z, q.w]


def transform7(tr: Any) -> list[float]:
    """``geometry_msgs/Transform`` -> ``[x, y, z, qx, qy, qz, qw]``."""
    p, q = tr.translation, tr.rotation
    return [p.x, p.y, p.z, q.x, q.y, q.z, q.w]


#: stamped pose type -> pose of the tracked thing in ``header.frame_id``
STAMPED_POSES = {
    "geometry_msgs/msg/PoseStamped": lambda m: pose7(m.pose),
    "geometry_msgs/msg/PoseWithCovarianceStamped": lambda m: pose7(m.pose.pose),
    "geometry_msgs/msg/TransformStamped": lambda m: transform7(m.transform),
}


def stamped_pose(msgtype: str, msg: Any) -> tuple[str, list[float]]:
    """(frame, pose of the tracked thing in that frame) of a message of ``STAMPED_POSES``."""
    return frame_name(msg.header.frame_id), STAMPED_POSES[msgtype](msg)


def has_field(msg: Any, name: str) -> bool:
    """Whether a decoded message type has the field ``name``."""
    return any(f.name == name for f in dataclasses.fields(msg))


def camera_matrix(info: Any) -> NDArray[np.float64]:
    """The 3x3 intrinsic matrix of a CameraInfo (ROS 1 field ``K``, ROS 2 ``k``)."""
    return np.asarray(info.k if has_field(info, "k") else info.K, dtype=float).reshape(3, 3)


def _pixels(img: Any, channels: int, itemsize: int, where: dict) -> NDArray[np.uint8]:
    h, w, step = int(img.height), int(img.width), int(img.step)
    data = np.asarray(img.data, dtype=np.uint8)
    if step < w * channels * itemsize or data.size < step * h:
        raise InputError(f"image {w}x{h} {img.encoding}: step {step} and {data.size} bytes do "
                         "not fit", **where)
    return data[:step * h].reshape(h, step)[:, :w * channels * itemsize]


def depth_m(img: Any, **where: Any) -> NDArray[np.float32]:
    """Depth image (H, W) [m], NaN where there is no return (0 mm, 0 m or NaN)."""
    kind = DEPTH_ENCODINGS.get(img.encoding)
    if kind is None:
        raise InputError(f"depth encoding {img.encoding!r} is not supported (16UC1 "
                         "millimetres or 32FC1 metres)", **where)
    rows = _pixels(img, 1, int(kind[1]), where)
    dtype = np.dtype(kind).newbyteorder(">" if img.is_bigendian else "<")
    raw = np.ascontiguousarray(rows).view(dtype)
    out = raw.astype(np.float32) * (np.float32(0.001) if kind == "u2" else np.float32(1.0))
    out[~(out > 0)] = np.nan
    return out


def rgb_u8(img: Any, **where: Any) -> NDArray[np.uint8]:
    """Colour image (H, W, 3) RGB, from rgb8, bgr8, rgba8, bgra8 or mono8."""
    spec = COLOR_ENCODINGS.get(img.encoding)
    if spec is None:
        raise InputError(f"colour encoding {img.encoding!r} is not supported "
                         f"({', '.join(COLOR_ENCODINGS)})", **where)
    channels, order = spec
    rows = _pixels(img, channels, 1, where)
    px = rows.reshape(int(img.height), int(img.width), channels)
    return np.ascontiguousarray(px[..., list(order)])
