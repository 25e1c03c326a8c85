"""Partial decoders read the same leading fields as the full ones, from real wire bytes."""

from __future__ import annotations

import numpy as np
import pytest

from headadapt_cli.logs import open_log
from headadapt_cli.logs.partial import partial_decoder
from headadapt_cli.logs.writer import open_writer


def _random_messages(rng, n):
    seen: list[list[str]] = []  # name lists come again, as in a log (decoded ones are kept)
    for _ in range(n):
        if seen and rng.random() < 0.5:
            names = seen[int(rng.integers(0, len(seen)))]
        else:
            names = ["".join(rng.choice(list("abcxyz_0123"), int(rng.integers(1, 12))))
                     for _ in range(int(rng.integers(0, 20)))]
            seen.append(names)
        k = len(names)
        frame = "f" * int(rng.integers(0, 9))  # every alignment of what follows
        t = int(rng.integers(0, 2**31)) * 10**9 + int(rng.integers(0, 10**9))
        yield t, {"header": {"stamp": t, "frame_id": frame}, "name": names,
                  "position": rng.normal(size=k), "velocity": rng.normal(size=k),
                  "effort": []}, {
            "header": {"stamp": t, "frame_id": frame},
            "pose": {"position": dict(zip("xyz", rng.normal(size=3))),
                     "orientation": dict(zip("xyzw", rng.normal(size=4)))}}


@pytest.mark.parametrize("container,name", [("ros1-bag", "p.bag"), ("mcap-ros2", "p.mcap"),
                                            ("rosbag2-sqlite3", "p2")])
def test_partial_equals_full_decoding(tmp_path, container, name):
    rng = np.random.default_rng(0)
    path = tmp_path / name
    with open_writer(path, container) as w:
        w.add_topic("/j", "sensor_msgs/msg/JointState")
        w.add_topic("/e", "baxter_core_msgs/msg/EndpointState")
        for t, joint, ep in _random_messages(rng, 200):
            w.write("/j", t, joint)
            w.write("/e", t, ep)
    with open_log(path) as log:
        fast = {c.topic: partial_decoder(c.decoder) for c in log.connections}
        full = {c.topic: c.decoder for c in log.connections}
        raws = list(log.raw_messages())
    assert all(f is not None for f in fast.values())
    for raw in raws:
        a, b = fast[raw.topic](raw.data), full[raw.topic](raw.data)
        assert (a.header.stamp.sec, a.header.stamp.nanosec, a.header.frame_id) == (
            b.header.stamp.sec, b.header.stamp.nanosec, b.header.frame_id)
        if raw.topic == "/j":
            assert list(a.name) == list(b.name)
            np.testing.assert_array_equal(a.position, b.position)
        else:
            assert tuple(a.pose.position) == (b.pose.position.x, b.pose.position.y,
                                              b.pose.position.z)
            o = b.pose.orientation
            assert tuple(a.pose.orientation) == (o.x, o.y, o.z, o.w)


def test_other_definitions_take_the_full_decoder(tmp_path):
    import struct

    from rosbags.rosbag1 import Writer

    path = tmp_path / "odd.bag"
    with Writer(path) as w:  # a sensor_msgs/JointState of another shape than the standard
        conn = w.add_connection("/j", "sensor_msgs/msg/JointState", msgdef="float64 x\n",
                                md5sum="0123456789abcdef0123456789abcdef")
        w.write(conn, 1, struct.pack("<d", 2.5))
    with open_log(path) as log:
        (conn,) = log.connections
        assert conn.decoder.source == "log" and partial_decoder(conn.decoder) is None
        (msg,) = list(log.messages(partial=True))
    assert msg.msg.x == 2.5
