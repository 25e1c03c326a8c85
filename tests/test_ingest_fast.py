"""What ingest's fast paths rely on: standard types known by their md5sum, decoders made without
parsing a definition, and partial decoders that read the same fields as the full ones."""

from __future__ import annotations

import numpy as np
import pytest

from headadapt_cli.logs import open_log
from headadapt_cli.logs.partial import partial_decoder
from headadapt_cli.logs.types import ROS1, STANDARD_ROS1_MD5, make_decoder, shipped_typestore
from headadapt_cli.logs.writer import open_writer

GRIPPER = "baxter_core_msgs/msg/EndEffectorState"
POSE = "geometry_msgs/msg/PoseStamped"
TF = "tf2_msgs/msg/TFMessage"


def _messages(rng, n):
    """(stamp, head pose, gripper state, tf) with frame names of every length (alignment)."""
    for _ in range(n):
        t = int(rng.integers(0, 2**31)) * 10**9 + int(rng.integers(0, 10**9))
        frame = "f" * int(rng.integers(0, 9))
        pose = {"header": {"stamp": t, "frame_id": frame},
                "pose": {"position": dict(zip("xyz", rng.normal(size=3))),
                         "orientation": dict(zip("xyzw", rng.normal(size=4)))}}
        gripper = {"timestamp": t, "id": int(rng.integers(0, 2**32)),
                   "enabled": int(rng.integers(0, 3)), "position": float(rng.uniform(0, 100)),
                   "force": float(rng.uniform(0, 100)), "state": "{}" * int(rng.integers(0, 4)),
                   "command": "go", "command_sender": "x", "command_sequence": 7}
        tf = {"transforms": [{
            "header": {"stamp": t + k, "frame_id": "/" + frame + str(k)},
            "child_frame_id": "c" * int(rng.integers(0, 5)) + str(k),
            "transform": {"translation": dict(zip("xyz", rng.normal(size=3))),
                          "rotation": dict(zip("xyzw", rng.normal(size=4)))}}
            for k in range(int(rng.integers(0, 4)))]}
        yield t, pose, gripper, tf


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """The same messages in a ROS 1 bag (standard md5sums) and a ROS 2 MCAP."""
    out = {}
    for container, name in (("ros1-bag", "fast.bag"), ("mcap-ros2", "fast.mcap")):
        path = tmp_path_factory.mktemp("fast") / name
        with open_writer(path, container) as w:
            for topic, msgtype in (("/head", POSE), ("/grip", GRIPPER), ("/tf", TF)):
                w.add_topic(topic, msgtype)
            for t, pose, gripper, tf in _messages(np.random.default_rng(1), 60):
                w.write("/head", t, pose)
                w.write("/grip", t, gripper)
                w.write("/tf", t, tf)
        out[container] = path
    return out


def test_the_standard_md5sums_are_the_shipped_types():
    store = shipped_typestore(ROS1)
    for msgtype, md5 in STANDARD_ROS1_MD5.items():
        assert store.generate_msgdef(msgtype)[1] == md5, msgtype


def test_a_bag_of_standard_types_opens_without_parsing_a_definition(logs):
    with open_log(logs["ros1-bag"]) as log:
        decoders = {c.topic: c.decoder for c in log.connections}
        assert all(d is not None and d.standard for d in decoders.values())
        assert all(partial_decoder(d) is not None for d in decoders.values())
        list(log.messages(partial=True))
        # the partial decoders read every message: no store was built
        assert not any("_resolved" in vars(d) for d in decoders.values())
        raw = next(log.raw_messages(["/grip"]))
        msg = decoders["/grip"](raw.data)  # the full decoder parses the log's definition
    assert decoders["/grip"].source == "log" and msg.command_sequence == 7


def test_a_standard_md5sum_with_a_definition_that_does_not_parse_takes_the_shipped_type():
    md5 = STANDARD_ROS1_MD5[POSE]
    decoder, why = make_decoder(POSE, ROS1, "this is not a definition ][", "msg", md5)
    assert decoder is not None and why == "" and decoder.source == "shipped"
    other, why = make_decoder(POSE, ROS1, "float64 x\n", "msg", "0" * 32)
    assert other is not None and not other.standard and other.source == "log"
    assert partial_decoder(other) is None


@pytest.mark.parametrize("container", ["ros1-bag", "mcap-ros2"])
def test_partial_pose_gripper_and_tf_equal_full_decoding(logs, container):
    with open_log(logs[container]) as log:
        fast = {c.topic: partial_decoder(c.decoder) for c in log.connections}
        full = {c.topic: c.decoder for c in log.connections}
        raws = list(log.raw_messages())
    assert fast["/head"] is not None
    if container == "ros1-bag":  # gripper and tf have ROS 1 partial decoders only
        assert fast["/grip"] is not None and fast["/tf"] is not None
    checked = 0
    for raw in raws:
        if fast[raw.topic] is None:
            continue
        a, b = fast[raw.topic](raw.data), full[raw.topic](raw.data)
        if raw.topic == "/head":
            pa, pb = a.pose, b.pose
            assert (a.header.stamp.sec, a.header.stamp.nanosec, a.header.frame_id) == (
                b.header.stamp.sec, b.header.stamp.nanosec, b.header.frame_id)
            assert tuple(pa.position) + tuple(pa.orientation) == (
                pb.position.x, pb.position.y, pb.position.z, pb.orientation.x,
                pb.orientation.y, pb.orientation.z, pb.orientation.w)
        elif raw.topic == "/grip":
            assert (a.timestamp.sec, a.timestamp.nanosec, a.position) == (
                b.timestamp.sec, b.timestamp.nanosec, b.position)
        else:
            assert len(a.transforms) == len(b.transforms)
            for x, y in zip(a.transforms, b.transforms, strict=True):
                assert (x.header.stamp.sec, x.header.stamp.nanosec, x.header.frame_id,
                        x.child_frame_id) == (y.header.stamp.sec, y.header.stamp.nanosec,
                                              y.header.frame_id, y.child_frame_id)
                tr, rot = y.transform.translation, y.transform.rotation
                assert tuple(x.transform.translation) + tuple(x.transform.rotation) == (
                    tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w)
        checked += 1
    assert checked >= (180 if container == "ros1-bag" else 60)


def test_gripper_and_tf_of_another_shape_take_the_full_decoder(tmp_path):
    import struct

    from rosbags.rosbag1 import Writer

    path = tmp_path / "odd.bag"
    with Writer(path) as w:  # the standard names with other fields
        grip = w.add_connection("/g", GRIPPER, msgdef="float64 position\n", md5sum="*")
        tf = w.add_connection("/tf", TF, msgdef="float64 x\n", md5sum="*")
        w.write(grip, 1, struct.pack("<d", 42.5))
        w.write(tf, 2, struct.pack("<d", 1.5))
    with open_log(path) as log:
        assert all(not c.decoder.standard and partial_decoder(c.decoder) is None
                   for c in log.connections)
        msgs = {m.topic: m.msg for m in log.messages(partial=True)}
    assert msgs["/g"].position == 42.5 and msgs["/tf"].x == 1.5


def test_joint_states_of_mixed_name_lists_keep_their_order_and_values(tmp_path):
    """Arm joints, one-name finger messages, unknown names and a bad length, interleaved; more
    messages than a block: rows as a message-by-message reading gives them."""
    from headadapt_cli.logs.series import Rows
    from headadapt_cli.logs.streams import FINGER_TRAVEL_M, collect_streams
    from headadapt_cli.robot import baxter_robot

    robot = baxter_robot()
    arm = list(robot.all_joint_names)
    layouts = [arm, arm[::-1] + ["head_pan"], ["l_gripper_l_finger_joint"],
               ["r_gripper_l_finger_joint", "r_gripper_r_finger_joint", arm[0]], ["other"]]
    rng = np.random.default_rng(2)
    path = tmp_path / "joints.bag"
    expected_q, expected_f = [], []
    with open_writer(path, "ros1-bag") as w:
        w.add_topic("/j", "sensor_msgs/msg/JointState")
        for i in range(Rows.BLOCK + 200):
            names = layouts[int(rng.integers(0, len(layouts)))]
            q = rng.uniform(-0.02, 0.02, len(names))
            t = 10**9 + 10**7 * i
            w.write("/j", t, {"header": {"stamp": t}, "name": names, "position": q})
            row = np.full(len(arm), np.nan)
            fingers = {0: [], 1: []}
            for n, v in zip(names, q, strict=True):
                if n in arm:
                    row[arm.index(n)] = v
                elif "finger" in n:
                    fingers[0 if n.startswith("l_") else 1].append(abs(v))
            if np.isfinite(row).any():
                expected_q.append(row)
            if fingers[0] or fingers[1]:
                expected_f.append([100.0 * np.mean(f) / FINGER_TRAVEL_M if f else np.nan
                                   for f in (fingers[0], fingers[1])])
        w.write("/j", 5, {"header": {"stamp": 5}, "name": arm, "position": [0.0]})
    with open_log(path) as log:
        streams = collect_streams(log, {"joints": "/j"}, robot=robot)
    np.testing.assert_allclose(streams.joints.values, expected_q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(streams.fingers.values, expected_f, rtol=1e-12, atol=1e-15)
    assert streams.counts["/j"]["bad_length"] == 1
