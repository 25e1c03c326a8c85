"""Hostile ROS 1 bags for the memory tests: a few kB on disk, a chunk that inflates to a huge image.

Not tests themselves. :func:`write_bomb_bag` frames a valid, indexed ROS 1 bag v2.0 around a
compressed chunk holding joint states, a head pose and one ``sensor_msgs/Image`` of
``image_bytes`` zero bytes; the zeros are compressed as a stream, never held in memory. Also
runnable: ``python tests/bombs.py out.bag bz2 500`` (MB) for measuring by hand.
"""

from __future__ import annotations

import bz2
import struct
import sys
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

T0_S = 1_700_000_000
JOINTS = ("left_s0", "left_s1", "left_e0", "left_e1", "left_w0", "left_w1", "left_w2")
Q = (0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0)
TOPICS = (("/robot/joint_states", "sensor_msgs/msg/JointState"),
          ("/camera/depth/image_raw", "sensor_msgs/msg/Image"),
          ("/head_pose", "geometry_msgs/msg/PoseStamped"))
ZEROS_STREAM_MB = 32
_U32 = struct.Struct("<I")


def _field(name: str, value: bytes) -> bytes:
    item = name.encode() + b"=" + value
    return _U32.pack(len(item)) + item


def _record(fields: list[tuple[str, bytes]], data_len: int) -> bytes:
    """A record's header and data length (the data follows)."""
    header = b"".join(_field(k, v) for k, v in fields)
    return _U32.pack(len(header)) + header + _U32.pack(data_len)


def _time(t_ns: int) -> bytes:
    return struct.pack("<II", t_ns // 1_000_000_000, t_ns % 1_000_000_000)


class Zeros:
    """``n`` zero bytes, produced only while compressing."""

    def __init__(self, n: int) -> None:
        self.n = n


def _messages(ts, duration_s: float, image_bytes: int, image_at_s: float):
    """(t_ns, conn, pieces) in time order; pieces: bytes and Zeros."""
    JointState = ts.types["sensor_msgs/msg/JointState"]
    Image = ts.types["sensor_msgs/msg/Image"]
    PoseStamped = ts.types["geometry_msgs/msg/PoseStamped"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Pose = ts.types["geometry_msgs/msg/Pose"]
    Point = ts.types["geometry_msgs/msg/Point"]
    Quaternion = ts.types["geometry_msgs/msg/Quaternion"]

    def header(t_ns: int, frame: str = "") -> object:
        return Header(seq=0, stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id=frame)

    out = []
    base = T0_S * 10**9
    for k in range(int(duration_s * 100) + 1):
        t = base + k * 10_000_000
        q = np.array(Q) + 0.2 * np.sin(2 * np.pi * k / (duration_s * 100))
        msg = JointState(header=header(t), name=list(JOINTS), position=q,
                         velocity=np.zeros(7), effort=np.zeros(7))
        out.append((t, 0, [bytes(ts.serialize_ros1(msg, "sensor_msgs/msg/JointState"))]))
    for k in range(int(duration_s * 30) + 1):
        t = base + k * 33_333_333 + 1
        msg = PoseStamped(header=header(t, "base"), pose=Pose(
            position=Point(x=1.1, y=0.2 + 0.01 * np.sin(k / 10), z=0.45),
            orientation=Quaternion(x=0.0, y=0.0, z=1.0, w=0.0)))
        out.append((t, 2, [bytes(ts.serialize_ros1(msg, "geometry_msgs/msg/PoseStamped"))]))
    t = base + int(image_at_s * 1e9) + 3
    width = 640
    height = max(1, image_bytes // (2 * width))
    img = Image(header=header(t, "camera_depth_optical_frame"), height=height, width=width,
                encoding="16UC1", is_bigendian=0, step=2 * width,
                data=np.zeros(0, dtype=np.uint8))
    prefix = bytes(ts.serialize_ros1(img, "sensor_msgs/msg/Image"))[:-4]
    out.append((t, 1, [prefix + _U32.pack(image_bytes), Zeros(image_bytes)]))
    out.sort(key=lambda m: m[0])
    return out


class _Compressor:
    def __init__(self, compression: str) -> None:
        self.compression = compression
        self.parts: list[bytes] = []
        if compression == "lz4":
            import lz4.frame

            self._c = lz4.frame.LZ4FrameCompressor()
            self.parts.append(self._c.begin())
        elif compression == "bz2":
            self._c = bz2.BZ2Compressor(9)
        else:
            self._c = None

    def add(self, piece) -> None:
        if isinstance(piece, Zeros):
            self._zeros(piece.n)
        elif self._c is None:
            self.parts.append(piece)
        else:
            self.parts.append(self._c.compress(piece))

    def _zeros(self, n: int) -> None:
        step = 1 << 20
        if self.compression == "bz2":
            # whole streams of zeros, compressed once and repeated: bz2 reads concatenated
            # streams as one, and compressing 0.5 GB of zeros would take seconds
            block = ZEROS_STREAM_MB << 20
            if n >= 2 * block:
                self.parts.append(self._c.flush())
                stream = bz2.compress(bytes(block), 9)
                while n >= block:
                    self.parts.append(stream)
                    n -= block
                self._c = bz2.BZ2Compressor(9)
        zeros = bytes(step)
        while n > 0:
            k = min(n, step)
            self.add(zeros[:k])
            n -= k

    def finish(self) -> list[bytes]:
        if self._c is not None:
            self.parts.append(self._c.flush())
        return self.parts


def write_bomb_bag(path: Path, compression: str = "bz2", image_bytes: int = 500_000_000, *,
                   duration_s: float = 3.0, image_at_s: float = 1.0,
                   chunk_split_s: float = 1.5) -> Path:
    """An indexed ROS 1 bag: chunk 1 (``compression``) holds the messages before
    ``chunk_split_s`` with the image among them, chunk 2 the rest."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    msgs = _messages(ts, duration_s, image_bytes, image_at_s)
    split = T0_S * 10**9 + int(chunk_split_s * 1e9)
    conns = []
    for i, (topic, msgtype) in enumerate(TOPICS):
        msgdef, md5 = ts.generate_msgdef(msgtype)
        ros1type = msgtype.replace("/msg/", "/")
        conns.append((i, topic, _field("topic", topic.encode()) + _field("type", ros1type.encode())
                      + _field("md5sum", md5.encode())
                      + _field("message_definition", msgdef.encode())))

    def conn_record(i: int, topic: str, data: bytes) -> bytes:
        return _record([("op", b"\x07"), ("conn", _U32.pack(i)), ("topic", topic.encode())],
                       len(data)) + data

    with open(path, "wb") as f:
        f.write(b"#ROSBAG V2.0\n")
        bag_header_at = f.tell()
        f.write(b"\0" * 4096)  # the bag header record, written at the end
        chunk_infos = []
        for part in ([m for m in msgs if m[0] < split], [m for m in msgs if m[0] >= split]):
            comp = _Compressor(compression)
            offset = 0
            index: dict[int, list[tuple[int, int]]] = {}
            seen = set()
            for t, conn, pieces in part:
                if conn not in seen:
                    seen.add(conn)
                    rec = conn_record(conn, conns[conn][1], conns[conn][2])
                    comp.add(rec)
                    offset += len(rec)
                size = sum(p.n if isinstance(p, Zeros) else len(p) for p in pieces)
                rec = _record([("op", b"\x02"), ("conn", _U32.pack(conn)), ("time", _time(t))],
                              size)
                index.setdefault(conn, []).append((t, offset))
                comp.add(rec)
                for p in pieces:
                    comp.add(p)
                offset += len(rec) + size
            data = comp.finish()
            chunk_pos = f.tell()
            stored = sum(len(p) for p in data)
            f.write(_record([("op", b"\x05"), ("compression", compression.encode()),
                             ("size", _U32.pack(offset))], stored))
            for p in data:
                f.write(p)
            for conn, entries in sorted(index.items()):
                body = b"".join(_time(t) + _U32.pack(o) for t, o in entries)
                f.write(_record([("op", b"\x04"), ("ver", _U32.pack(1)), ("conn", _U32.pack(conn)),
                                 ("count", _U32.pack(len(entries)))], len(body)) + body)
            chunk_infos.append((chunk_pos, part[0][0], part[-1][0],
                                {c: len(e) for c, e in index.items()}))
        index_pos = f.tell()
        for i, topic, data in conns:
            f.write(conn_record(i, topic, data))
        for chunk_pos, start, end, counts in chunk_infos:
            body = b"".join(_U32.pack(c) + _U32.pack(n) for c, n in sorted(counts.items()))
            fields = [("op", b"\x06"), ("ver", _U32.pack(1)),
                      ("chunk_pos", struct.pack("<Q", chunk_pos)), ("start_time", _time(start)),
                      ("end_time", _time(end)), ("count", _U32.pack(len(counts)))]
            f.write(_record(fields, len(body)) + body)
        head = _record([("op", b"\x03"), ("index_pos", struct.pack("<Q", index_pos)),
                        ("conn_count", _U32.pack(len(conns))),
                        ("chunk_count", _U32.pack(len(chunk_infos)))], 0)
        pad = 4096 - len(head)
        head = head[:-4] + _U32.pack(pad) + b" " * pad
        f.seek(bag_header_at)
        f.write(head)
    return path


if __name__ == "__main__":
    out, comp, mb = sys.argv[1], sys.argv[2], float(sys.argv[3])
    write_bomb_bag(Path(out), comp, int(mb * 1e6))
