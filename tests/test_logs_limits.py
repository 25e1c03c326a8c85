"""Hostile logs: every message size-checked before it is read, memory bounded, one-line refusals.

The bombs are real, indexed ROS 1 bags of a few kB whose first chunk inflates to a 0.5 GB (and
1 GB) image beside the joint states; peak memory is measured over a subprocess.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from bombs import write_bomb_bag
from entry import run_main
from test_logs_samples import make_recording, write_recording

from headadapt_cli.logs import open_log
from headadapt_cli.logs.writer import open_writer

ROOT = Path(__file__).resolve().parents[1]
PEAK_MB = 300
#: runs the command in a child and prints the child's peak resident memory [kB] on stderr
_MEASURE = ("import resource, subprocess, sys\n"
            "r = subprocess.run(sys.argv[1:])\n"
            "print('peak_kb', resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,"
            " file=sys.stderr)\n"
            "sys.exit(r.returncode)\n")


def _run_measured(*args) -> tuple[subprocess.CompletedProcess, float]:
    """(the finished command, its peak memory [MB])."""
    p = subprocess.run([sys.executable, "-c", _MEASURE, sys.executable, "-m", "headadapt_cli",
                        *map(str, args)], cwd=ROOT, capture_output=True, text=True)
    line = [x for x in p.stderr.splitlines() if x.startswith("peak_kb")][-1]
    return p, int(line.split()[1]) / 1024


def _run(*args) -> subprocess.CompletedProcess:
    """The command in this process (its memory is measured by :func:`_run_measured` only)."""
    return run_main(*args)


@pytest.fixture(scope="module")
def bombs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bombs")
    return {
        "bz2": write_bomb_bag(tmp / "bomb_bz2.bag", "bz2", 500_000_000),
        "lz4": write_bomb_bag(tmp / "bomb_lz4.bag", "lz4", 500_000_000),
        "lz4-1g": write_bomb_bag(tmp / "bomb_lz4_1g.bag", "lz4", 1_000_000_000),
    }


@pytest.mark.parametrize("which", ["bz2", "lz4", "lz4-1g"])
def test_bomb_is_ingested_in_bounded_memory(bombs, which, tmp_path):
    bag = bombs[which]
    assert bag.stat().st_size < 5_000_000
    out = tmp_path / "demos.parquet"
    p, peak_mb = _run_measured("ingest", bag, "-o", out)
    assert p.returncode == 0, p.stderr
    assert out.is_file()
    assert peak_mb <= PEAK_MB, f"peak {peak_mb:.0f} MB"


@pytest.mark.parametrize("which", ["bz2", "lz4-1g"])
def test_bomb_is_inspected_in_bounded_memory_counts_from_the_index(bombs, which):
    p, peak_mb = _run_measured("inspect", "--json", bombs[which])
    assert p.returncode == 0, p.stderr
    assert peak_mb <= PEAK_MB, f"peak {peak_mb:.0f} MB"
    (s,) = json.loads(p.stdout)
    counts = {t["topic"]: t["count"] for t in s["topics"]}
    assert counts == {"/robot/joint_states": 301, "/head_pose": 91, "/camera/depth/image_raw": 1}
    image = next(t for t in s["topics"] if t["topic"] == "/camera/depth/image_raw")
    assert image["detail"] == ""  # its first (only) message is not read
    size = "1000 MB" if which == "lz4-1g" else "500 MB"
    assert (f"/camera/depth/image_raw: 1 message(s) over the 64 MB limit were skipped (largest "
            f"declares {size}; --max-message-mb raises the limit)") in s["warnings"]


def test_oversized_message_on_a_needed_topic_is_refused(bombs, tmp_path):
    out = tmp_path / "demos.parquet"
    p = _run("ingest", bombs["lz4"], "-o", out, "--max-message-mb", "0.0001")
    assert p.returncode == 1
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert str(bombs["lz4"]) in lines[0] and "topic /robot/joint_states" in lines[0]
    assert "over the 0.0001 MB limit" in lines[0] and "--max-message-mb" in lines[0]
    assert not out.exists()


def test_a_larger_limit_reads_the_image(bombs, tmp_path):
    with open_log(bombs["lz4"], max_message_mb=600) as log:
        sizes = [len(r.data) for r in log.raw_messages(["/camera/depth/image_raw"])]
    assert len(sizes) == 1 and sizes[0] > 500_000_000


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_bad_limit_is_a_usage_error(bombs, tmp_path, value):
    for cmd in (["inspect", bombs["lz4"]], ["ingest", bombs["lz4"], "-o", tmp_path / "x.parquet"]):
        p = _run(*cmd, "--max-message-mb", value)
        assert p.returncode == 2, p.stderr
        assert "--max-message-mb must be a positive number of MB" in p.stderr
        assert len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("length", [2**31, 2**32 - 1])
def test_absurd_record_header_length_is_one_line(tmp_path, length):
    rec = make_recording(duration_s=0.2)
    bag = write_recording(tmp_path / "a.bag", "ros1-bag", rec)
    data = bytearray(bag.read_bytes())
    data[13:17] = struct.pack("<I", length)  # the bag header record's header length
    bag.write_bytes(bytes(data))
    for cmd in (["inspect", bag], ["ingest", bag, "-o", tmp_path / "o.parquet"]):
        p, peak_mb = _run_measured(*cmd)
        assert p.returncode == 1
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 2 and lines[1].startswith("peak_kb"), p.stderr  # one message line
        assert str(bag) in lines[0]
        assert f"a length of {length} bytes at byte 13 reaches past the end of the file" \
            in lines[0]
        assert peak_mb <= PEAK_MB
    p = _run("inspect", "--salvage", bag)
    assert p.returncode == 1 and "ROS 1 bag header is cut off" in p.stderr


@pytest.mark.parametrize("container", ["rosbag2-sqlite3", "mcap-ros2", "mcap-ros1"])
def test_oversized_messages_in_other_containers_are_skipped_and_counted(tmp_path, container):
    path = tmp_path / ("log.mcap" if container.startswith("mcap") else "log")
    image = {"header": {"stamp": 5, "frame_id": "cam"}, "height": 100, "width": 100,
             "encoding": "16UC1", "step": 200, "data": bytes(20_000)}
    with open_writer(path, container) as w:
        w.add_topic("/img", "sensor_msgs/msg/Image")
        w.add_topic("/s", "std_msgs/msg/String")
        for i in range(3):
            w.write("/img", 10 + i, image)
            w.write("/s", 10 + i, {"data": f"m{i}"})
    p = _run("inspect", "--json", "--max-message-mb", "0.01", path)
    assert p.returncode == 0, p.stderr
    (s,) = json.loads(p.stdout)
    assert {t["topic"]: t["count"] for t in s["topics"]} == {"/img": 3, "/s": 3}
    assert any(w.startswith("/img: 3 message(s) over the 0.01 MB limit were skipped")
               for w in s["warnings"]), s["warnings"]
    with open_log(path, max_message_mb=0.01) as log:
        assert [m.msg.data for m in log.messages(["/s"])] == ["m0", "m1", "m2"]
        with pytest.raises(Exception, match="topic /img: a message declares 200"):
            list(log.messages(["/img"]))


def _json_mcap(path: Path) -> Path:
    from mcap.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        schema = w.register_schema("Pose", "jsonschema",
                                   json.dumps({"type": "object"}).encode())
        ch = w.register_channel("/pose", "json", schema)
        ch2 = w.register_channel("/status", "json", schema)
        for i in range(4):
            w.add_message(ch, log_time=10 + i, publish_time=10 + i,
                          data=json.dumps({"x": i}).encode())
            w.add_message(ch2, log_time=10 + i, publish_time=10 + i, data=b'{"ok": true}')
        w.finish()
    return path


def test_json_mcap_reports_its_own_profile_and_encoding(tmp_path):
    path = _json_mcap(tmp_path / "tool.mcap")
    p = _run("inspect", path)
    assert p.returncode == 0, p.stderr
    out = p.stdout
    assert "container:  mcap (no profile stated)" in out
    assert "mcap-ros2" not in out
    assert "encoding:   json; 0 of 2 topic(s) can be decoded" in out
    assert out.count("NOT DECODABLE") == 2 and "4 msgs" in out
    assert "warning: topic /pose: Pose message encoding 'json' is not ros1 or cdr; skipped" in out
    p = _run("inspect", "--json", path)
    (s,) = json.loads(p.stdout)
    assert s["container"] == "mcap" and s["profile"] == "" and s["encodings"] == ["json"]
    assert s["decodable_topics"] == 0
    assert [(t["topic"], t["encoding"], t["decodable"]) for t in s["topics"]] == [
        ("/pose", "json", False), ("/status", "json", False)]


def test_definition_that_does_not_parse_is_a_one_line_warning(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "srv.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        bad = w.register_schema("acme_msgs/srv/Do_Event", "ros2msg",
                                b"service_msgs/ServiceEventInfo info\n{ not msg syntax\n" * 10)
        ch = w.register_channel("/do/_service_event", "cdr", bad)
        w.add_message(ch, log_time=1, publish_time=1, data=b"\0\1\0\0")
        w.finish()
    for args in (["inspect", path], ["inspect", "--json", path]):
        p = _run(*args)
        assert p.returncode == 0, p.stderr
        text = p.stdout if args[1] != "--json" else "\n".join(json.loads(p.stdout)[0]["warnings"])
        warn = [x for x in text.splitlines() if "/do/_service_event" in x and "skipped" in x]
        assert warn == [("warning: " if args[1] != "--json" else "")
                        + "topic /do/_service_event: acme_msgs/srv/Do_Event definition does "
                        "not parse, and acme_msgs/srv/Do_Event is not a shipped type; skipped"]
    p = _run("-vv", "inspect", path)
    assert "definition in the log does not parse" in p.stderr  # the parser's text, with -vv
