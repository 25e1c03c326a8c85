"""The log writer: the same messages in every container, read back by independent readers."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from headadapt_cli.errors import UsageError
from headadapt_cli.logs.convert import to_store
from headadapt_cli.logs.types import shipped_typestore
from headadapt_cli.logs.writer import WRITERS, open_writer

T = 1_700_000_000_123_456_789


def _camera_info(t_ns: int) -> dict:
    return {"header": {"stamp": t_ns, "frame_id": "camera_rgb_optical_frame"}, "height": 480,
            "width": 640, "distortion_model": "plumb_bob", "D": [0.1, -0.2, 0, 0, 0.01],
            "K": [525.0, 0, 319.5, 0, 525.0, 239.5, 0, 0, 1], "R": np.eye(3).ravel(),
            "P": [525.0, 0, 319.5, 0, 0, 525.0, 239.5, 0, 0, 0, 1, 0]}


def _write_sample(path, container, **kw):
    with open_writer(path, container, **kw) as w:
        w.add_topic("/camera/rgb/camera_info", "sensor_msgs/CameraInfo")
        w.add_topic("/robot/limb/left/endpoint_state", "baxter_core_msgs/msg/EndpointState")
        w.add_topic("/tf_static", "tf2_msgs/msg/TFMessage", latched=True)
        for i in range(5):
            t = T + i * 10_000_000
            w.write("/camera/rgb/camera_info", t, _camera_info(t))
            w.write("/robot/limb/left/endpoint_state", t, {
                "header": {"stamp": t, "frame_id": "base"},
                "pose": {"position": {"x": 0.1 * i, "y": 0.2, "z": 0.3},
                         "orientation": {"w": 1.0}}})
        w.write("/tf_static", T, {"transforms": [{
            "header": {"stamp": T, "frame_id": "base"}, "child_frame_id": "camera_link",
            "transform": {"translation": {"x": 0.1}, "rotation": {"w": 1.0}}}]})
    return path


@pytest.mark.parametrize("container,name,kw", [
    ("ros1-bag", "a.bag", {}), ("ros1-bag", "b.bag", {"compression": "bz2"}),
    ("ros1-bag", "c.bag", {"compression": "lz4"}), ("rosbag2-sqlite3", "d", {}),
    ("rosbag2-mcap", "e", {})])
def test_rosbags_reads_what_we_write(tmp_path, container, name, kw):
    path = _write_sample(tmp_path / name, container, **kw)
    with AnyReader([path]) as reader:
        msgs = [(c.topic, t, reader.deserialize(d, c.msgtype)) for c, t, d in reader.messages()]
    infos = [m for topic, _, m in msgs if topic == "/camera/rgb/camera_info"]
    assert len(msgs) == 11 and len(infos) == 5
    k = infos[0].K if container == "ros1-bag" else infos[0].k
    np.testing.assert_array_equal(k, _camera_info(T)["K"])
    assert infos[3].header.stamp.sec == (T + 30_000_000) // 10**9
    assert infos[3].header.stamp.nanosec == (T + 30_000_000) % 10**9
    ep = [m for topic, _, m in msgs if topic.endswith("endpoint_state")]
    assert [e.pose.position.x for e in ep] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])


@pytest.mark.parametrize("container", ["mcap-ros1", "mcap-ros2"])
def test_mcap_decoders_read_what_we_write(tmp_path, container):
    from mcap.reader import make_reader
    from mcap_ros1.decoder import DecoderFactory as Ros1Factory
    from mcap_ros2.decoder import DecoderFactory as Ros2Factory

    path = _write_sample(tmp_path / "s.mcap", container)
    factory = Ros1Factory() if container == "mcap-ros1" else Ros2Factory()
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[factory])
        assert reader.get_header().profile == container.split("-")[1]
        decoded = [(ch.topic, m) for _, ch, _, m in reader.iter_decoded_messages()]
    infos = [m for topic, m in decoded if topic.endswith("camera_info")]
    k = infos[0].K if container == "mcap-ros1" else infos[0].k
    assert list(k) == _camera_info(T)["K"]
    tf = [m for topic, m in decoded if topic == "/tf_static"][0]
    assert tf.transforms[0].child_frame_id == "camera_link"


def test_ros2_objects_convert_to_ros1_layout():
    ros2 = shipped_typestore("cdr")
    Info = ros2.types["sensor_msgs/msg/CameraInfo"]
    src = to_store(ros2, "sensor_msgs/msg/CameraInfo", _camera_info(T))
    assert type(src) is Info and src.k[0] == 525.0
    ros1 = shipped_typestore("ros1")
    dst = to_store(ros1, "sensor_msgs/msg/CameraInfo", src)
    assert dst.K[4] == 525.0 and list(dst.D) == [0.1, -0.2, 0, 0, 0.01]
    assert dst.header.seq == 0 and dst.header.stamp.nanosec == T % 10**9
    raw = ros1.serialize_ros1(dst, "sensor_msgs/msg/CameraInfo")
    noetic = get_typestore(Stores.ROS1_NOETIC)  # an independent store decodes the bytes
    back = noetic.deserialize_ros1(raw, "sensor_msgs/msg/CameraInfo")
    assert back.P[2] == 319.5 and back.header.frame_id == "camera_rgb_optical_frame"


def test_dict_with_unknown_field_is_refused():
    with pytest.raises(ValueError, match="no field"):
        to_store(shipped_typestore("cdr"), "geometry_msgs/msg/Point", {"x": 1, "w": 2})
    with pytest.raises(ValueError, match="needs 9 values"):
        to_store(shipped_typestore("cdr"), "sensor_msgs/msg/CameraInfo", {"k": [1, 2]})


def test_writer_refuses_existing_output_and_removes_partial_file(tmp_path):
    (tmp_path / "x.bag").write_bytes(b"")
    with pytest.raises(UsageError, match="exists"):
        open_writer(tmp_path / "x.bag", "ros1-bag")
    target = tmp_path / "y.mcap"
    with pytest.raises(RuntimeError):
        with open_writer(target, "mcap-ros2") as w:
            w.add_topic("/a", "std_msgs/msg/String")
            w.write("/a", T, {"data": "hello"})
            raise RuntimeError("interrupted")
    assert not target.exists()
    with pytest.raises(UsageError, match="unknown container"):
        open_writer(tmp_path / "z", "ros3")
    assert set(WRITERS) == {"ros1-bag", "rosbag2-sqlite3", "rosbag2-mcap", "mcap-ros2",
                            "mcap-ros1"}


def test_custom_type_from_definition(tmp_path):
    path = tmp_path / "c.bag"
    with open_writer(path, "ros1-bag") as w:
        w.add_topic("/blob", "acme_msgs/msg/Blob", definition="uint32 id\nfloat64[] values\n")
        w.write("/blob", T, {"id": 7, "values": [1.5, 2.5]})
    with AnyReader([path]) as reader:
        (conn, _, raw), = list(reader.messages())
        msg = reader.deserialize(raw, conn.msgtype)
    assert conn.msgtype == "acme_msgs/msg/Blob" and msg.id == 7
    assert list(msg.values) == [1.5, 2.5]
