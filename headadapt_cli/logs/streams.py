"""One pass over a log gathering the numeric streams ingest needs (images are never read).

Joint states are indexed by name (the real robot's 17 names in one message and the gripper
fingers in separate one-name messages; the simulator's 19 names), end-effector poses from
``endpoint_state``, gripper positions from ``EndEffectorState.timestamp``/``position``, head
poses in the frame named by each header, and the tf tree. Stamps are header stamps (``clock``
``header``; a zero stamp falls back to the log time, counted) or log times (``clock`` ``log``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.logs.base import LogReader, ReadStats
from headadapt_cli.logs.fields import frame_name, stamp_ns, stamped_pose, transform7
from headadapt_cli.logs.series import Rows, Series, clean
from headadapt_cli.logs.tf import TfTree
from headadapt_cli.model import ARMS
from headadapt_cli.robot import RobotSpec, baxter_robot

#: gripper finger joints (URDF, prismatic) and their travel [m]: 0 closed ... travel open
FINGER_JOINTS = {"l_gripper_l_finger_joint": 0, "l_gripper_r_finger_joint": 0,
                 "r_gripper_l_finger_joint": 1, "r_gripper_r_finger_joint": 1}
FINGER_TRAVEL_M = 0.020833


@dataclass(frozen=True)
class LogStreams:
    """The cleaned streams of one log. ``joints`` in the robot's ``all_joint_names`` order;
    ``head`` values are ``T_frame_head`` (7) plus the index of the frame in ``head_frames``;
    ``fingers`` are each arm's gripper opening [%] from its finger (gripper) joints."""

    joints: Series | None
    fingers: Series | None
    endpoint: dict[str, Series | None]
    gripper: dict[str, Series | None]
    head: Series | None
    head_frames: tuple[str, ...]
    tf: TfTree
    joint_layouts: dict[int, int]
    counts: dict[str, dict[str, int]]
    stats: ReadStats
    start_ns: int | None = None
    end_ns: int | None = None
    topics: dict[str, str | None] = field(default_factory=dict)


class _JointLayout:
    """Joint states of one name list: where their positions go (robot joints, fingers) and the
    messages' order, stamps and positions, gathered as they come and stacked in blocks."""

    BLOCK = 1024

    def __init__(self, names: tuple[str, ...], index: dict[str, int],
                 fingers: dict[str, int]) -> None:
        arm = [(i, index[n]) for i, n in enumerate(names) if n in index]
        fing = [(i, fingers[n]) for i, n in enumerate(names) if n in fingers]
        self.width = len(names)
        self.src = np.array([a for a, _ in arm], dtype=int)
        self.dst = np.array([b for _, b in arm], dtype=int)
        self.fsrc = np.array([a for a, _ in fing], dtype=int)
        self.fdst = np.array([b for _, b in fing], dtype=int)
        self.used = bool(arm or fing)
        self._seq: list[int] = []
        self._t: list[int] = []
        self._pos: list = []
        self._blocks: list[tuple[NDArray, NDArray, NDArray]] = []

    def add(self, seq: int, t_ns: int, position) -> None:
        self._seq.append(seq)
        self._t.append(t_ns)
        self._pos.append(position)
        if len(self._t) >= self.BLOCK:
            self._flush()

    def _flush(self) -> None:
        if self._t:
            pos = np.array(self._pos, dtype=float).reshape(len(self._t), self.width)
            self._blocks.append((np.array(self._seq, dtype=np.int64),
                                 np.array(self._t, dtype=np.int64), pos))
            self._seq, self._t, self._pos = [], [], []

    def arrays(self) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
        """(arrival order, stamps [ns], positions (N, names))."""
        self._flush()
        return (np.concatenate([b[0] for b in self._blocks]),
                np.concatenate([b[1] for b in self._blocks]),
                np.concatenate([b[2] for b in self._blocks]))


def _in_order(parts: list[tuple[NDArray, NDArray, NDArray]], width: int) -> Rows | None:
    """Rows of several layouts' (arrival order, stamps, values), in arrival order."""
    if not parts:
        return None
    seq = np.concatenate([p[0] for p in parts])
    order = np.argsort(seq, kind="stable")
    rows = Rows(width)
    rows.extend(np.concatenate([p[1] for p in parts])[order],
                np.concatenate([p[2] for p in parts])[order])
    return rows


class _Collector:
    """Per-topic handlers filling row buffers while the log streams by."""

    def __init__(self, topics: dict[str, str | None], clock: str, tf: TfTree,
                 head_frame_cb: Callable[[str], None], robot: RobotSpec) -> None:
        self.topics = topics
        self.robot = robot
        self._arm_index = {name: i for i, name in enumerate(robot.all_joint_names)}
        self._width = len(self._arm_index)
        # gripper joints: Baxter's fingers (0 closed … FINGER_TRAVEL_M open), else each arm's
        # gripper joint(s) as its robot description maps them to %
        if robot.is_baxter:
            self._fingers = dict(FINGER_JOINTS)
        else:
            self._fingers = {j: k for k, a in enumerate(robot.arms)
                             if a.gripper_source == "joint" for j in a.gripper_joints}
        self.clock = clock
        self.tf = tf
        self.head_frame_cb = head_frame_cb
        self.rows: dict[str, Rows] = {}
        self.counts: dict[str, Counter] = {}
        self.layouts: Counter = Counter()
        self.head_frames: dict[str, int] = {}
        self._layouts: dict[tuple[str, ...], _JointLayout] = {}
        self._joint_seq = 0
        self.handlers: dict[str, Callable] = {}
        role_handlers = {"joints": self._joints, "head": self._head, "tf": self._tf,
                         "tf_static": self._tf_static}
        for arm in ARMS:
            role_handlers[f"endpoint_{arm}"] = self._endpoint
            role_handlers[f"gripper_{arm}"] = self._gripper
        for role, handler in role_handlers.items():
            topic = topics.get(role)
            if topic:
                self.handlers.setdefault(topic, handler)
                self.counts.setdefault(topic, Counter())

    def _rows(self, key: str, width: int) -> Rows:
        rows = self.rows.get(key)
        if rows is None:
            rows = self.rows[key] = Rows(width)
        return rows

    def _stamp(self, topic: str, t: object, log_ns: int) -> int:
        if self.clock == "log":
            return log_ns
        ns = stamp_ns(t)
        if ns == 0:
            self.counts[topic]["stamp_missing"] += 1
            return log_ns
        return ns

    def _joints(self, topic: str, msgtype: str, log_ns: int, msg) -> None:
        names = msg.name
        layout = self._layouts.get(names if isinstance(names, tuple) else tuple(names))
        if layout is None:
            layout = self._layouts[tuple(names)] = _JointLayout(
                tuple(names), self._arm_index, self._fingers)
        self.layouts[len(names)] += 1
        pos = msg.position
        if len(pos) != len(names):
            self.counts[topic]["bad_length"] += 1
            return
        t = self._stamp(topic, msg.header.stamp, log_ns)
        if layout.used:
            layout.add(self._joint_seq, t, pos)
            self._joint_seq += 1

    def joint_rows(self) -> tuple[Rows | None, Rows | None]:
        """Rows of the joints (in the robot's joint order) and of the fingers' openings [%],
        in the order the messages came."""
        joints: list[tuple[NDArray, NDArray, NDArray]] = []
        fingers: list[tuple[NDArray, NDArray, NDArray]] = []
        arms = self.robot.arms
        for layout in self._layouts.values():
            if not layout.used:
                continue
            seq, t, pos = layout.arrays()
            if len(layout.src):
                row = np.full((len(t), self._width), np.nan)
                row[:, layout.dst] = pos[:, layout.src]
                joints.append((seq, t, row))
            if len(layout.fsrc):
                opening = np.full((len(t), len(arms)), np.nan)
                for side in range(len(arms)):
                    vals = pos[:, layout.fsrc[layout.fdst == side]]
                    if vals.shape[1]:
                        if self.robot.is_baxter:
                            opening[:, side] = (100.0 * np.mean(np.abs(vals), axis=1)
                                                / FINGER_TRAVEL_M)
                        else:
                            opening[:, side] = [arms[side].gripper_pct(float(m))
                                                for m in np.mean(vals, axis=1)]
                fingers.append((seq, t, opening))
        return _in_order(joints, self._width), _in_order(fingers, len(arms))

    def _endpoint(self, topic: str, msgtype: str, log_ns: int, msg) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        self._rows(topic, 7).append(self._stamp(topic, msg.header.stamp, log_ns),
                                    (p.x, p.y, p.z, q.x, q.y, q.z, q.w))

    def _gripper(self, topic: str, msgtype: str, log_ns: int, msg) -> None:
        self._rows(topic, 1).append(self._stamp(topic, msg.timestamp, log_ns), (msg.position,))

    def _head(self, topic: str, msgtype: str, log_ns: int, msg) -> None:
        frame, pose = stamped_pose(msgtype, msg)
        idx = self.head_frames.get(frame)
        if idx is None:
            idx = self.head_frames[frame] = len(self.head_frames)
            self.head_frame_cb(frame)
        self._rows("head", 8).append(self._stamp(topic, msg.header.stamp, log_ns),
                                     (*pose, idx))

    def _tf(self, topic: str, msgtype: str, log_ns: int, msg, static: bool = False) -> None:
        for tr in msg.transforms:
            self.tf.add(frame_name(tr.header.frame_id), frame_name(tr.child_frame_id),
                        self._stamp(topic, tr.header.stamp, log_ns), transform7(tr.transform),
                        static)

    def _tf_static(self, topic: str, msgtype: str, log_ns: int, msg) -> None:
        self._tf(topic, msgtype, log_ns, msg, static=True)


def collect_streams(log: LogReader, topics: dict[str, str | None], *, clock: str = "header",
                    tf: TfTree | None = None, required_frames: tuple[str, ...] = (),
                    progress: Callable[[float], None] | None = None,
                    robot: RobotSpec | None = None) -> LogStreams:
    """Read ``log`` once, keeping only the numeric streams of the roles in ``topics``; joint
    states by the names of ``robot``'s joints (default Baxter's).

    ``required_frames``: tf frames whose chain to the root must be kept in full (a head frame
    given by name); head frames named by the head topic's headers are added as they appear.
    ``progress(fraction)`` is called now and then with the fraction of the log's time read.
    """
    tf = tf if tf is not None else TfTree()
    for frame in required_frames:
        tf.require(frame)
    col = _Collector(topics, clock, tf, tf.require, baxter_robot() if robot is None else robot)
    handlers = col.handlers
    start_ns = 0 if log.start_ns is None else log.start_ns
    span = (log.end_ns - start_ns) if log.start_ns is not None and log.end_ns else 0
    counts = col.counts
    messages = log.messages(list(handlers), ordered=False, partial=True)
    for i, (topic, msgtype, log_ns, msg) in enumerate(messages):
        counts[topic]["messages"] += 1
        handlers[topic](topic, msgtype, log_ns, msg)
        if progress is not None and i % 512 == 0 and span > 0:
            progress(max(0.0, min(1.0, (log_ns - start_ns) / span)))
    if progress is not None:
        progress(1.0)

    joint_rows, finger_rows = col.joint_rows()
    rows_of = {**col.rows, "joints": joint_rows, "fingers": finger_rows}

    def series(key: str, topic: str | None) -> Series | None:
        rows = rows_of.get(key)
        if rows is None or not len(rows) or topic is None:
            return None
        t, v = rows.arrays()
        return clean(topic, t, v, dict(col.counts.get(topic, {})))

    joints_topic = topics.get("joints")
    joints = series("joints", joints_topic)
    endpoint = {arm: series(topics.get(f"endpoint_{arm}") or "", topics.get(f"endpoint_{arm}"))
                for arm in ARMS}
    gripper = {arm: series(topics.get(f"gripper_{arm}") or "", topics.get(f"gripper_{arm}"))
               for arm in ARMS}
    head = series("head", topics.get("head"))
    report = {t: dict(c) for t, c in counts.items()}
    for s in (joints, head, *endpoint.values(), *gripper.values()):
        if s is not None:
            report[s.topic] = {**report.get(s.topic, {}), **s.counts}
    return LogStreams(
        joints=joints,
        fingers=series("fingers", joints_topic),
        endpoint=endpoint,
        gripper=gripper,
        head=head,
        head_frames=tuple(col.head_frames),
        tf=tf,
        joint_layouts=dict(col.layouts),
        counts=report,
        stats=log.stats,
        start_ns=log.start_ns,
        end_ns=log.end_ns,
        topics=dict(topics),
    )
