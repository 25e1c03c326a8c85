"""Uncompressed ROS 1 chunks read where the index points: the same messages as rosbags' own
reader (small ones and ones larger than a record read), a damaged record one line naming it."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from rosbags.rosbag1 import Reader

from headadapt_cli.errors import InputError
from headadapt_cli.logs import open_log
from headadapt_cli.logs.ros1 import _chunk_head
from headadapt_cli.logs.writer import open_writer

T0 = 1_700_000_000_000_000_000


@pytest.fixture(scope="module")
def plain_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("plain") / "plain.bag"
    rng = np.random.default_rng(0)
    with open_writer(path, "ros1-bag") as w:
        w.add_topic("/j", "sensor_msgs/msg/JointState")
        w.add_topic("/img", "sensor_msgs/msg/Image")
        for i in range(40):
            t = T0 + i * 10_000_000
            w.write("/j", t, {"header": {"stamp": t}, "name": ["a", "b"],
                              "position": [0.1 * i, -0.1 * i]})
            if i % 4 == 0:  # images of 4 .. 40 kB: larger than one record read
                side = 40 + 10 * i
                w.write("/img", t, {"header": {"stamp": t, "frame_id": "cam"}, "height": side,
                                    "width": side // 2, "encoding": "mono8", "step": side // 2,
                                    "data": rng.integers(0, 255, side * (side // 2),
                                                         dtype=np.uint8).tobytes()})
    return path


def test_plain_chunks_give_the_messages_rosbags_reads(plain_bag):
    with Reader(plain_bag) as reader:
        want = [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]
    with open_log(plain_bag) as log:
        assert {c.topic: c.encoding for c in log.connections} == {"/j": "ros1", "/img": "ros1"}
        got = [(r.topic, r.log_time_ns, bytes(r.data)) for r in log.raw_messages()]
        only_j = [r.log_time_ns for r in log.raw_messages(["/j"], ordered=False)]
    assert got == want
    assert len(want) == 50 and max(len(d) for _, _, d in want) > 4096
    assert only_j == [t for topic, t, _ in want if topic == "/j"]


def test_damaged_record_in_a_plain_chunk_is_one_line(plain_bag, tmp_path):
    with Reader(plain_bag) as reader:
        (conn,) = [c for c in reader.connections if c.topic == "/j"]
        entry = reader.indexes[conn.id][5]
    with plain_bag.open("rb") as f:
        compression, _, datapos, _ = _chunk_head(f.fileno(), entry.chunk_pos, plain_bag)
    assert compression == "none"
    bad = bytearray(plain_bag.read_bytes())
    at = datapos + entry.offset
    bad[at:at + 4] = struct.pack("<I", 0xFFFFFF00)  # the record's header length
    damaged = tmp_path / "damaged.bag"
    damaged.write_bytes(bytes(bad))
    with open_log(damaged) as log, pytest.raises(InputError) as err:
        list(log.raw_messages(["/j"]))
    text = str(err.value)
    assert "\n" not in text and str(damaged) in text
    assert f"chunk at byte {entry.chunk_pos} is damaged (record header length" in text
