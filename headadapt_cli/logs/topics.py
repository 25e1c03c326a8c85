"""Which topic of a log plays which role (head, joints, end-effector, gripper, depth, ...).

Each role has accepted message types and default names from the Baxter/Kinect drivers
(FORMATS.md). A topic is chosen, in order: by the user (option or config file; it must exist
and have an accepted type), by its default name, or by its type, preferring names with the
role's keywords. Several candidates for the head are not guessed between: the head is chosen
by name keywords (``head``, ``face``) or by the user.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from headadapt_cli.errors import InputError, UsageError
from headadapt_cli.logs.base import TopicInfo
from headadapt_cli.logs.fields import STAMPED_POSES

POSE_TYPES = tuple(STAMPED_POSES)
IMAGE = ("sensor_msgs/msg/Image",)
#: tf messages: ROS 2 and newer ROS 1 stacks (tf2_msgs), older ROS 1 stacks (tf, same layout)
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")


@dataclass(frozen=True)
class Role:
    """A role: accepted types, default topic names (preferred first), name keywords, the
    option that overrides it."""

    name: str
    msgtypes: tuple[str, ...]
    defaults: tuple[str, ...] = ()
    keywords: tuple[str, ...] = ()
    avoid: tuple[str, ...] = ()
    option: str = ""
    guess: bool = True  # pick the first of several candidates (else: leave it to the user)
    need_keyword: bool = False  # a topic without a keyword is not a candidate (arm sides)

    @property
    def hint(self) -> str:
        """How the user chooses this role's topic."""
        return self.option or f"--topic {self.name}=TOPIC"


ROLES: dict[str, Role] = {r.name: r for r in (
    Role("joints", ("sensor_msgs/msg/JointState",), ("/robot/joint_states",), ("joint",),
         option="--joints-topic"),
    Role("endpoint_left", ("baxter_core_msgs/msg/EndpointState",),
         ("/robot/limb/left/endpoint_state",), ("left",), need_keyword=True),
    Role("endpoint_right", ("baxter_core_msgs/msg/EndpointState",),
         ("/robot/limb/right/endpoint_state",), ("right",), need_keyword=True),
    Role("gripper_left", ("baxter_core_msgs/msg/EndEffectorState",),
         ("/robot/end_effector/left_gripper/state",), ("left",), need_keyword=True),
    Role("gripper_right", ("baxter_core_msgs/msg/EndEffectorState",),
         ("/robot/end_effector/right_gripper/state",), ("right",), need_keyword=True),
    Role("head", POSE_TYPES, ("/head_pose", "/head/pose", "/face_pose"), ("head", "face"),
         option="--head-topic", guess=False),
    Role("tf", TF_TYPES, ("/tf",), avoid=("static",)),
    Role("tf_static", TF_TYPES, ("/tf_static",), ("static",),
         need_keyword=True),
    Role("depth", IMAGE, ("/camera/depth_registered/image_raw", "/camera/depth_registered/image",
                          "/camera/depth/image_raw", "/camera/depth/image"), ("depth",),
         need_keyword=True),
    Role("rgb", IMAGE, ("/camera/rgb/image_color", "/camera/rgb/image_rect_color",
                        "/camera/rgb/image_raw"), ("rgb", "color"), ("depth", "hand"),
         need_keyword=True),
    Role("camera_info", ("sensor_msgs/msg/CameraInfo",),
         ("/camera/depth_registered/camera_info", "/camera/rgb/camera_info",
          "/camera/depth/camera_info"), ("camera",), ("hand",)),
)}


@dataclass(frozen=True)
class TopicPlan:
    """Role -> chosen topic (``None``: absent), and how each was chosen."""

    topics: dict[str, str | None]
    how: dict[str, str] = field(default_factory=dict)
    candidates: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def __getitem__(self, role: str) -> str | None:
        return self.topics.get(role)


def plan_topics(found: Mapping[str, TopicInfo],
                overrides: Mapping[str, str | None] | None = None,
                path: object | None = None) -> TopicPlan:
    """Choose a topic for every role among ``found`` (topic -> info) of the log at ``path``.

    A topic the user named that the log lacks, or whose type the role does not accept, is bad
    input (exit 1) naming the file, the topic, its type and the types accepted."""
    named: dict[str, str] = {k: v for k, v in (overrides or {}).items() if v}
    unknown = set(named) - set(ROLES)
    if unknown:
        raise UsageError(f"unknown topic role(s) {', '.join(sorted(unknown))}; "
                         f"roles are {', '.join(ROLES)}")
    topics: dict[str, str | None] = {}
    how: dict[str, str] = {}
    candidates: dict[str, tuple[str, ...]] = {}
    for role in ROLES.values():
        typed = sorted(t for t, info in found.items()
                       if info.msgtype in role.msgtypes and info.count > 0)
        candidates[role.name] = tuple(typed)
        if role.name in named:
            topics[role.name] = _checked_override(role, named[role.name], found, path)
            how[role.name] = "chosen"
            continue
        topics[role.name], how[role.name] = _choose(role, typed)
    return TopicPlan(topics, how, candidates)


def _checked_override(role: Role, topic: str, found: Mapping[str, TopicInfo],
                      path: object | None) -> str:
    if topic not in found:
        raise InputError(f"{role.hint} {topic}: no such topic in the log; topics found: "
                         f"{describe(found)}", path=path)
    if found[topic].msgtype not in role.msgtypes:
        raise InputError(f"{role.hint} {topic}: the topic is of type {found[topic].msgtype}; "
                         f"the {role.name} role accepts {' or '.join(role.msgtypes)}",
                         path=path, topic=topic)
    return topic


def _choose(role: Role, typed: list[str]) -> tuple[str | None, str]:
    for name in role.defaults:
        if name in typed:
            return name, "default"
    usable = [t for t in typed if not any(a in t.lower() for a in role.avoid)]
    named = [t for t in usable if any(k in t.lower() for k in role.keywords)]
    pool = named if named or role.need_keyword else usable
    if len(pool) == 1 or (pool and role.guess):
        return pool[0], "by type and name" if named else "by type"
    return None, "ambiguous" if pool else "absent"


def describe(found: Mapping[str, TopicInfo]) -> str:
    """``/a (pkg/msg/T), /b (...)`` for error messages."""
    return ", ".join(f"{t} ({i.msgtype})" for t, i in sorted(found.items())) or "none"


def require(plan: TopicPlan, role: str, found: Mapping[str, TopicInfo], path: object,
            what: str) -> str:
    """The topic of ``role``, or an error listing the topics found and the option to choose."""
    topic = plan[role]
    if topic is not None:
        return topic
    r = ROLES[role]
    cands = plan.candidates.get(role, ())
    if cands:
        msg = (f"no {what} topic chosen: several topics of type {' or '.join(r.msgtypes)} "
               f"({', '.join(cands)}); choose one with {r.hint}")
    else:
        msg = (f"no {what} topic (type {' or '.join(r.msgtypes)}); topics found: "
               f"{describe(found)}; choose one with {r.hint}")
    raise InputError(msg, path=path)
