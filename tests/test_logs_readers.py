"""Readers: every container gives the same message stream; damaged parts cost only themselves."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.highlevel import AnyReader, AnyReaderError
from test_logs_samples import CONTAINERS, log_path, make_recording, write_recording

from headadapt_cli.errors import InputError
from headadapt_cli.logs import READERS, detect_kind, open_log
from headadapt_cli.logs.fields import frame_name, stamp_ns
from headadapt_cli.logs.writer import open_writer

VARIANTS = [(c, None) for c in CONTAINERS] + [("ros1-bag", "bz2"), ("ros1-bag", "lz4"),
                                               ("mcap-ros2", "lz4"), ("mcap-ros1", "lz4")]


@pytest.fixture(scope="module")
def recording():
    return make_recording(duration_s=1.0)


def _digest(path):
    """Topic -> list of (log time, stamp, a few field values) of every message."""
    out: dict[str, list] = {}
    with open_log(path) as log:
        for topic, msgtype, t_log, msg in log.messages():
            if msgtype == "sensor_msgs/msg/JointState":
                key = (stamp_ns(msg.header.stamp), tuple(msg.name), tuple(msg.position))
            elif msgtype == "baxter_core_msgs/msg/EndpointState":
                p = msg.pose.position
                key = (stamp_ns(msg.header.stamp), p.x, p.y, p.z, msg.pose.orientation.w)
            elif msgtype == "baxter_core_msgs/msg/EndEffectorState":
                key = (stamp_ns(msg.timestamp), float(msg.position))
            elif msgtype == "geometry_msgs/msg/PoseStamped":
                key = (stamp_ns(msg.header.stamp), frame_name(msg.header.frame_id),
                       msg.pose.position.x, msg.pose.orientation.z)
            else:
                key = tuple((frame_name(t.header.frame_id), t.child_frame_id,
                             t.transform.translation.x) for t in msg.transforms)
            out.setdefault(topic, []).append((t_log, key))
        assert log.stats.decoded == sum(len(v) for v in out.values())
        assert not log.stats.undecodable and not log.stats.no_definition
    return out


def test_every_container_gives_the_same_messages(tmp_path, recording):
    digests = {}
    for container, compression in VARIANTS:
        path = log_path(tmp_path, container, f"r_{container}_{compression}")
        write_recording(path, container, recording, compression=compression)
        _, kind = detect_kind(path)
        assert kind == container
        digests[(container, compression)] = _digest(path)
    first = digests[VARIANTS[0]]
    assert len(first["/robot/joint_states"]) == 101 + 2 * 21  # 17 names + finger messages
    for variant, d in digests.items():
        assert d == first, variant


def test_topics_report_counts_and_time_range(tmp_path, recording):
    path = write_recording(tmp_path / "a.bag", "ros1-bag", recording)
    with open_log(path) as log:
        topics = log.topics()
    info = topics["/robot/limb/left/endpoint_state"]
    assert info.count == 101 and info.msgtype == "baxter_core_msgs/msg/EndpointState"
    assert info.start_ns == recording.t_ns[0] + 2_000_000
    assert info.rate_hz == pytest.approx(100.0)


def test_rosbag2_without_definitions_uses_shipped_types(tmp_path):
    path = tmp_path / "old_bag"
    with open_writer(path, "rosbag2-sqlite3") as w:
        w.add_topic("/robot/limb/left/endpoint_state", "baxter_core_msgs/msg/EndpointState",
                    definition="")
        w.write("/robot/limb/left/endpoint_state", 5, {"header": {"stamp": 5},
                                                       "pose": {"position": {"x": 0.5}}})
    with pytest.raises(AnyReaderError):  # the container carries no definition
        with AnyReader([path]) as reader:
            list(reader.messages())
    with open_log(path) as log:
        (conn,) = log.connections
        assert conn.decoder is not None and conn.decoder.source == "shipped"
        ((_, _, t, msg),) = list(log.messages())
    assert t == 5 and msg.pose.position.x == 0.5


def test_one_bad_connection_costs_only_its_messages(tmp_path):
    path = tmp_path / "mixed.bag"
    with open_writer(path, "ros1-bag") as w:
        w.add_topic("/ok", "std_msgs/msg/String")
        w.add_topic("/mystery", "acme_msgs/msg/Thing", definition="")
        w.add_topic("/broken", "std_msgs/msg/Float64MultiArray")
        for i in range(4):
            w.write("/ok", 10 + i, {"data": f"m{i}"})
            w.write("/mystery", 10 + i, b"\x01\x02\x03")
            w.write("/broken", 10 + i, b"\xff\xff")  # truncated payload
    with pytest.raises(AnyReaderError):  # the pitfall: the high-level reader refuses the bag
        with AnyReader([path]) as reader:
            list(reader.messages())
    with open_log(path) as log:
        msgs = [m.msg.data for m in log.messages()]
        stats = log.stats
        why = {c.topic: c.why for c in log.connections if c.decoder is None}
    assert msgs == ["m0", "m1", "m2", "m3"]
    assert stats.no_definition == {"/mystery": 4} and stats.undecodable == {"/broken": 4}
    assert "acme_msgs/msg/Thing is not a shipped type" in why["/mystery"]
    assert any("did not decode" in w for w in stats.warnings())


def test_mcap_channel_with_bad_schema_is_skipped(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "bad_schema.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        good = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
        bad = w.register_schema("acme_msgs/msg/Odd", "ros2msg", b"this is not msg syntax {")
        ca = w.register_channel("/ok", "cdr", good)
        cb = w.register_channel("/odd", "cdr", bad)
        from headadapt_cli.logs.types import shipped_typestore

        store = shipped_typestore("cdr")
        msg = store.types["std_msgs/msg/String"](data="hi")
        data = bytes(store.serialize_cdr(msg, "std_msgs/msg/String"))
        for i in range(3):
            w.add_message(ca, log_time=i, data=data, publish_time=i)
            w.add_message(cb, log_time=i, data=b"\0\1\0\0abc", publish_time=i)
        w.finish()
    with open_log(path) as log:
        assert [m.msg.data for m in log.messages()] == ["hi"] * 3
        assert log.stats.no_definition == {"/odd": 3}


def test_kinds_are_detected(tmp_path, recording):
    assert set(READERS) == set(CONTAINERS) | {"mcap"}  # any other MCAP profile: read only
    for container in CONTAINERS:
        path = write_recording(log_path(tmp_path, container, f"k_{container}"), container,
                               recording)
        assert detect_kind(path)[1] == container
    assert detect_kind(tmp_path / "k_rosbag2-sqlite3" / "metadata.yaml")[1] == "rosbag2-sqlite3"


@pytest.mark.parametrize("make,message", [
    (lambda p: p.write_bytes(b""), "empty file"),
    (lambda p: p.write_bytes(b"hello world, not a log"), "not a recognised log"),
    (lambda p: p.write_bytes(b"#ROSBAG V1.2\n" + b"\0" * 64), "version '1.2'"),
    (lambda p: p.mkdir(), "not a rosbag2 recording"),
    (lambda p: None, "no such file or directory"),
])
def test_bad_paths_are_one_line_errors(tmp_path, make, message):
    path = tmp_path / "input.bag"
    make(path)
    with pytest.raises(InputError, match=message) as err:
        open_log(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_directory_with_storage_but_no_metadata(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "d_0.db3").write_bytes(b"SQLite format 3\0")
    with pytest.raises(InputError, match="holds .db3/.mcap files"):
        detect_kind(tmp_path / "d")


@pytest.mark.parametrize("container", CONTAINERS)
def test_container_without_messages(tmp_path, container):
    path = log_path(tmp_path, container, "empty")
    with open_writer(path, container) as w:
        w.add_topic("/robot/joint_states", "sensor_msgs/msg/JointState")
    with open_log(path) as log:
        assert list(log.messages()) == []
        assert log.start_ns is None
        assert log.topics()["/robot/joint_states"].count == 0


def test_big_endian_flags_and_steps_of_images(tmp_path):
    from headadapt_cli.logs.fields import depth_m, rgb_u8

    h, w = 4, 6
    mm = np.arange(h * w, dtype=np.uint16).reshape(h, w) * 100
    metres = mm.astype(np.float32) / 1000
    rgb = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
    frames = [
        ("/camera/depth_registered/image_raw", "16UC1", 0, w * 2 + 4,
         np.pad(mm, ((0, 0), (0, 2))).astype("<u2").tobytes()),
        ("/camera/depth/image_be", "16UC1", 1, w * 2, mm.astype(">u2").tobytes()),
        ("/camera/depth_registered/image", "32FC1", 0, w * 4, metres.astype("<f4").tobytes()),
        ("/camera/rgb/image_color", "rgb8", 0, w * 3, rgb.tobytes()),
        ("/camera/rgb/image_bgr", "bgr8", 0, w * 3, rgb[..., ::-1].tobytes()),
        ("/camera/depth/odd", "yuv422", 0, w * 2, bytes(h * w * 2)),
    ]
    path = tmp_path / "img.bag"
    with open_writer(path, "ros1-bag") as wr:
        for topic, enc, be, step, data in frames:
            wr.add_topic(topic, "sensor_msgs/msg/Image")
            wr.write(topic, 1, {"header": {"stamp": 1, "frame_id": "camera_rgb_optical_frame"},
                                "height": h, "width": w, "encoding": enc, "is_bigendian": be,
                                "step": step, "data": np.frombuffer(data, np.uint8)})
    with open_log(path) as log:
        images = {m.topic: m.msg for m in log.messages()}
    expected = np.where(mm > 0, metres, np.nan)
    for topic in ("/camera/depth_registered/image_raw", "/camera/depth/image_be",
                  "/camera/depth_registered/image"):
        np.testing.assert_allclose(depth_m(images[topic]), expected, rtol=1e-6)
    np.testing.assert_array_equal(rgb_u8(images["/camera/rgb/image_color"]), rgb)
    np.testing.assert_array_equal(rgb_u8(images["/camera/rgb/image_bgr"]), rgb)
    with pytest.raises(InputError, match="depth encoding 'yuv422'"):
        depth_m(images["/camera/depth/odd"], path=path, topic="/camera/depth/odd")


def test_decoders_read_both_cdr_byte_orders_and_refuse_truncated_data():
    from rosbags.serde import SerdeError

    from headadapt_cli.logs.types import CDR, ROS1, make_decoder, shipped_typestore

    store = shipped_typestore(CDR)
    Pose = store.types["geometry_msgs/msg/Pose"]
    Point = store.types["geometry_msgs/msg/Point"]
    Quat = store.types["geometry_msgs/msg/Quaternion"]
    pose = Pose(position=Point(x=1.0, y=2.0, z=3.0), orientation=Quat(x=0.0, y=0.0, z=0.6, w=0.8))
    decoder, why = make_decoder("geometry_msgs/msg/Pose", CDR)
    assert decoder is not None and decoder.source == "shipped", why
    for little in (True, False):
        data = bytes(store.serialize_cdr(pose, "geometry_msgs/msg/Pose", little_endian=little))
        got = decoder(data)
        assert (got.position.z, got.orientation.w) == (3.0, 0.8)
        with pytest.raises(SerdeError, match="Could not deserialize"):
            decoder(data[:20])
    ros1 = shipped_typestore(ROS1)
    data = bytes(ros1.serialize_ros1(pose, "geometry_msgs/msg/Pose"))
    decoder, _ = make_decoder("geometry_msgs/Pose", ROS1)
    assert decoder is not None and decoder(data).position.y == 2.0
    with pytest.raises(SerdeError, match="size mismatch"):
        decoder(data + b"\0")
