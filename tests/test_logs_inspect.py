"""``headadapt inspect`` and the choice of topics per role."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from click.testing import CliRunner
from test_logs_samples import make_recording, write_recording

from headadapt_cli.cli import group
from headadapt_cli.errors import InputError
from headadapt_cli.logs.base import TopicInfo
from headadapt_cli.logs.topics import plan_topics


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("inspect")
    rec = make_recording(duration_s=1.0)
    depth = [(int(t), {"header": {"stamp": int(t), "frame_id": "camera_rgb_optical_frame"},
                       "height": 2, "width": 3, "encoding": "32FC1", "step": 12,
                       "data": bytes(24)}) for t in rec.head_t_ns[:5]]
    return write_recording(tmp / "video_02.bag", "ros1-bag", rec, extra=(
        ("/camera/depth_registered/image", "sensor_msgs/msg/Image", depth),))


def test_inspect_text(bag):
    result = CliRunner().invoke(group, ["inspect", str(bag)])
    assert result.exit_code == 0, result.output
    out = result.output
    assert "ros1-bag (profile ros1)" in out
    assert "/robot/limb/left/endpoint_state" in out and "101 msgs" in out
    assert "frame camera_rgb_optical_frame" in out and "3x2 32FC1" in out
    assert "17 joint names" in out
    assert "base->camera_link, camera_link->camera_rgb_frame" in out
    assert "head            /head_pose  (default)" in out
    assert "depth           /camera/depth_registered/image  (default)" in out


def test_inspect_json(bag, tmp_path):
    csv_path = tmp_path / "rec.csv"
    csv_path.write_text("time,left_s0,left_gripper\n0.0,0.1,100\n0.01,0.2,100\n")
    result = CliRunner().invoke(group, ["inspect", "--json", str(bag), str(csv_path)])
    assert result.exit_code == 0, result.output
    summaries = json.loads(result.output)
    s, c = summaries
    assert s["container"] == "ros1-bag" and s["roles"]["joints"] == "/robot/joint_states"
    topics = {t["topic"]: t for t in s["topics"]}
    assert topics["/head_pose"]["rate_hz"] == pytest.approx(30.0)
    assert topics["/head_pose"]["count"] == 31
    assert s["duration_s"] == pytest.approx(1.0, abs=0.01)
    assert c["container"] == "baxter-csv" and c["messages"] == 2
    assert "--head-track" in c["warnings"][0]


def test_inspect_names_the_robot_of_a_generic_joint_csv(tmp_path):
    """A joint CSV of another arm (``time,<joint names>…,gripper``) is that preset robot's."""
    csv_path = tmp_path / "jaco.csv"
    joints = ",".join(f"j2s6s200_joint_{i}" for i in range(1, 7))
    csv_path.write_text(f"time,{joints},gripper\n0.0,1,2,3,4,5,6,0\n0.02,1,2,3,4,5,6,0\n")
    result = CliRunner().invoke(group, ["inspect", "--json", str(csv_path)])
    assert result.exit_code == 0, result.output
    (topic,) = json.loads(result.output)[0]["topics"]
    assert topic["msgtype"] == "jaco joint CSV" and topic["count"] == 2


def test_inspect_exit_code_on_bad_input(tmp_path):
    empty = tmp_path / "empty.bag"
    empty.write_bytes(b"")
    proc = subprocess.run([sys.executable, "-m", "headadapt_cli", "inspect", str(empty)],
                          capture_output=True, text=True)
    assert proc.returncode == 1
    assert proc.stderr.strip() == f"headadapt: error: {empty}: empty file (0 bytes): not a log"


def _found(**topics: str) -> dict[str, TopicInfo]:
    return {t: TopicInfo(t, m, 10) for t, m in topics.items()}


def test_roles_found_by_type_when_names_differ():
    found = _found(**{
        "/lab/joints": "sensor_msgs/msg/JointState",
        "/lab/left_arm/ee": "baxter_core_msgs/msg/EndpointState",
        "/lab/right_arm/ee": "baxter_core_msgs/msg/EndpointState",
        "/tracker/face": "geometry_msgs/msg/PoseStamped",
        "/kinect/depth/raw": "sensor_msgs/msg/Image",
        "/kinect/rgb/raw": "sensor_msgs/msg/Image",
        "/tf": "tf2_msgs/msg/TFMessage", "/tf_static": "tf2_msgs/msg/TFMessage"})
    plan = plan_topics(found)
    assert plan["joints"] == "/lab/joints" and plan.how["joints"] == "by type and name"
    assert plan["endpoint_left"] == "/lab/left_arm/ee"
    assert plan["endpoint_right"] == "/lab/right_arm/ee"
    assert plan["head"] == "/tracker/face"
    assert plan["depth"] == "/kinect/depth/raw" and plan["rgb"] == "/kinect/rgb/raw"
    assert plan["tf"] == "/tf" and plan["tf_static"] == "/tf_static"
    assert plan["gripper_left"] is None and plan.how["gripper_left"] == "absent"


def test_head_is_not_guessed_between_candidates():
    found = _found(**{"/a/head": "geometry_msgs/msg/PoseStamped",
                      "/b/head": "geometry_msgs/msg/TransformStamped"})
    plan = plan_topics(found)
    assert plan["head"] is None and plan.how["head"] == "ambiguous"
    assert plan_topics(found, {"head": "/b/head"})["head"] == "/b/head"
    # a topic the user named is checked against the log: bad input (exit 1), naming the file
    with pytest.raises(InputError, match="x.bag: --head-topic /c: no such topic.*topics found: "
                                         "/a/head"):
        plan_topics(found, {"head": "/c"}, "x.bag")
    with pytest.raises(InputError, match="topic /a/head: .*of type geometry_msgs/msg/PoseStamped; "
                                         "the joints role accepts sensor_msgs/msg/JointState"):
        plan_topics(found, {"joints": "/a/head"}, "x.bag")
