"""The committed ``sample_logs/``: ``headadapt sample-logs -o sample_logs`` (``make sample-logs``).

Baxter's three tasks, each with three demonstrations and test head tracks (with ground truth),
and one set on a Kinova JACO:

- ``book``: ROS 1 bags (lz4 chunks), the tracker's head-pose topic; tracks static, moving, leave.
- ``bottle``: ROS 2 MCAP (zstd), the tracker's head-pose topic; tracks turn, moving.
- ``video``: ROS 2 MCAP with Kinect depth frames (320x240, 10 Hz) and **no** head-pose topic:
  the head pose comes from the depth head-pose estimator; track moving.
- ``jaco-bottle``: the bottle task on a JACO (j2s6s200) beside a wheelchair, kinova-ros topics,
  ROS 2 MCAP, the tracker's head-pose topic; track moving.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

from headadapt_cli.errors import UsageError
from headadapt_cli.sim.session import DepthOptions
from headadapt_cli.sim.simulate import SimulateOptions, simulate

log = logging.getLogger(__name__)

SAMPLES = {
    "book": SimulateOptions(task="book", tracks=("static", "moving", "leave"), formats=("bag",),
                            compression="lz4", seed=1),
    "bottle": SimulateOptions(task="bottle", tracks=("turn", "moving"), formats=("mcap",), seed=2),
    "video": SimulateOptions(task="video", tracks=("moving",), formats=("mcap",), seed=3,
                             depth=DepthOptions(320, 240, 10.0, rgb=False), depth_in_demos=True,
                             tracker=False),
    "jaco-bottle": SimulateOptions(task="bottle", robot="jaco", tracks=("moving",),
                                   formats=("mcap",), seed=6),
}

_WHAT = {"static": "a head offset 5 cm and turned 12° from every demonstration, still",
         "turn": "a slow turn of 25° in yaw and 8° in pitch",
         "moving": "a person who moves 6 cm and turns 12° during the execution",
         "leave": "a head drifting 15 cm and 30° out of the demonstrated range",
         "lean": "a person leaning 12 cm toward the arm during the approach",
         "turn-away": "a person turning 40° away from the arm during the hold"}


def readme(manifests: dict[str, dict]) -> str:
    """The sample_logs README: every file, its topics and counts, and what it shows."""
    lines = ["# Sample logs", "",
             "Simulated sessions of a person teaching Baxter the paper's three tasks, and a "
             "Kinova JACO the bottle task, and head tracks to adapt to. Regenerate with "
             "`make sample-logs` (deterministic: the same "
             "messages; numbers equal to 1e-9 of their scale on another machine or library "
             "build). `make demo` runs the whole pipeline on them.", "",
             "Every Baxter log has `/robot/joint_states` (100 Hz, the real robot's 17-name "
             "layout plus the gripper fingers as separate one-name messages), "
             "`/robot/limb/left/endpoint_state` (100 Hz), "
             "`/robot/end_effector/left_gripper/state` (20 Hz). Every JACO log (a j2s6s200 on "
             "the right side rail of the wheelchair the person sits in, as kinova-ros records "
             "it) has `/joint_states` (100 Hz: `j2s6s200_joint_1` … `_6` and the finger joints "
             "`j2s6s200_joint_finger_1`, `_2`, 0 rad open) and "
             "`/j2s6s200_driver/out/tool_pose` (100 Hz, `j2s6s200_link_base`). "
             "Both have `/tf_static` (the Kinect's "
             "chain) and the true head pose on `/sim/head_pose_truth` (`base`, 30 Hz). "
             "`/head_tracker/pose` is a tracker's estimate in `camera_rgb_optical_frame` "
             "(2 mm / 1° noise, 3 % dropouts and one 0.7 s gap, 50 ms latency). "
             "`/camera/depth/image_raw` holds 16UC1 Kinect v1 depth with its `camera_info`.", ""]
    for task, m in manifests.items():
        lines += [f"## {task}", "", _task_line(task), "",
                  "| file | bytes | duration | topics (messages) | shows |",
                  "|---|---|---|---|---|"]
        for f in m["files"]:
            topics = ", ".join(f"`{t}` ({n})" for t, n in sorted(f["topics"].items()))
            shows = ("a demonstration" if f["kind"] == "demonstration"
                     else _WHAT[f["track"]])
            lines.append(f"| `{task}/{f['path']}` | {f['bytes']:,} | {f['duration_s']:.1f} s | "
                         f"{topics} | {shows} |")
        lines.append("")
    return "\n".join(lines)


def _task_line(task: str) -> str:
    return {"book": "Hold a book open 35 cm from the eyes, facing them. ROS 1 bags.",
            "bottle": "Bring the bottle's mouth 1 cm from the person's mouth. ROS 2 MCAP.",
            "video": "Point the wrist camera at the face from 50 cm. ROS 2 MCAP with depth "
                     "frames and no head-pose topic: the head comes from the depth "
                     "estimator.",
            "jaco-bottle": "The bottle task on a Kinova JACO beside the wheelchair: its mouth "
                           "1 cm from the person's mouth. ROS 2 MCAP, kinova-ros topics."}[task]


def write_samples(out: str | Path, say: Callable[[str], None] = log.info) -> dict[str, dict]:
    """Regenerate every sample under ``out``; a task folder is replaced only where headadapt
    wrote it (``simulate``'s output rule)."""
    out = Path(out)
    if out.exists() and not (out / "README.md").exists() and any(out.iterdir()):
        raise UsageError("exists and is not a sample_logs folder (no README.md)", path=out)
    out.mkdir(parents=True, exist_ok=True)
    manifests = {}
    for task, opts in SAMPLES.items():
        say(f"simulating {task} ...")
        manifests[task] = simulate(out / task, opts, force=True)
    (out / "README.md").write_text(readme(manifests) + "\n")
    return manifests
