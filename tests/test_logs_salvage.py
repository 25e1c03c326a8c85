"""Truncated and interrupted recordings: refused with a hint, or read up to the last chunk."""

from __future__ import annotations

import struct

import pytest
from test_logs_samples import make_recording, write_recording

from headadapt_cli.errors import InputError
from headadapt_cli.ingest import demos_from_log, load_options
from headadapt_cli.logs import open_log


@pytest.fixture(scope="module")
def rec():
    return make_recording(duration_s=4.0)


def _cut(path, fraction):
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])


def _count(path, **kw):
    with open_log(path, **kw) as log:
        n = sum(1 for _ in log.messages())
        return n, log.stats


@pytest.mark.parametrize("name,container,compression", [
    ("a.bag", "ros1-bag", None), ("b.bag", "ros1-bag", "lz4"), ("c.bag", "ros1-bag", "bz2"),
    ("d.mcap", "mcap-ros2", "zstd"), ("e.mcap", "mcap-ros1", "lz4")])
def test_truncated_file_is_salvaged_up_to_its_last_chunk(tmp_path, rec, name, container,
                                                         compression):
    path = write_recording(tmp_path / name, container, rec, compression=compression,
                           chunk_bytes=16 * 1024)
    total, _ = _count(path)
    _cut(path, 0.6)
    with pytest.raises(InputError, match="--salvage reads its complete chunks"):
        _count(path)
    n, stats = _count(path, salvage=True)
    assert 0.3 * total < n < 0.7 * total
    s = stats.salvage
    assert s.messages_recovered == n and s.chunks_recovered >= 1
    assert 0.2 < s.fraction <= 1.0
    assert any(w.startswith(f"salvaged {n} message(s)") for w in stats.warnings())
    demos, report = demos_from_log(path, load_options(salvage=True))
    assert 1.0 < demos[0].duration_s < 3.0
    assert report.salvage["messages_recovered"] == n
    assert any("salvaged" in w for w in report.warnings)


def test_interrupted_recording_without_index(tmp_path, rec):
    """``rosbag record`` leaves ``index_pos`` 0 and no index in a ``.bag.active``."""
    path = write_recording(tmp_path / "rec.bag", "ros1-bag", rec, chunk_bytes=16 * 1024)
    data = bytearray(path.read_bytes())
    pos = data.index(b"index_pos=") + len(b"index_pos=")
    index_pos = struct.unpack_from("<Q", data, pos)[0]
    struct.pack_into("<Q", data, pos, 0)
    active = tmp_path / "book_04.bag.active"
    active.write_bytes(bytes(data[:index_pos]))
    with pytest.raises(InputError, match="not indexed"):
        _count(active)
    n, stats = _count(active, salvage=True)
    assert n == _count(path)[0] and stats.salvage.fraction == 1.0
    demos, _ = demos_from_log(active, load_options(salvage=True))
    assert demos[0].name == "book_04" and demos[0].task == "book"


def test_rosbag2_mcap_storage_is_salvaged(tmp_path, rec):
    images = [(int(t), {"header": {"stamp": int(t), "frame_id": "camera_depth_optical_frame"},
                        "height": 240, "width": 250, "encoding": "16UC1", "step": 500,
                        "data": bytes(120_000)}) for t in rec.head_t_ns[::3]]
    path = write_recording(tmp_path / "r2", "rosbag2-mcap", rec, extra=(
        ("/camera/depth/image_raw", "sensor_msgs/msg/Image", images),))
    (storage,) = path.glob("*.mcap")
    _cut(storage, 0.5)
    with pytest.raises(InputError, match="--salvage"):
        _count(path)
    n, stats = _count(path, salvage=True)
    assert n > 0 and stats.salvage is not None


def test_truncated_sqlite3_cannot_be_salvaged(tmp_path, rec):
    path = write_recording(tmp_path / "r3", "rosbag2-sqlite3", rec)
    (db,) = path.glob("*.db3")
    _cut(db, 0.5)
    for salvage in (False, True):
        with pytest.raises(InputError, match="sqlite3") as err:
            _count(path, salvage=salvage)
        assert str(path) in str(err.value)


def test_nothing_to_salvage(tmp_path, rec):
    path = write_recording(tmp_path / "tiny.bag", "ros1-bag", rec)
    _cut(path, 0.001)
    with pytest.raises(InputError, match="nothing to salvage|no complete chunk"):
        _count(path, salvage=True)
