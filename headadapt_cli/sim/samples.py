"""The committed ``sample_logs/``: ``python -m headadapt_cli.sim.samples sample_logs``.

Three tasks, each with three demonstrations and test head tracks (with ground truth):

- ``book``: ROS 1 bags (lz4 chunks), the tracker's head-pose topic; tracks static, moving, leave.
- ``bottle``: ROS 2 MCAP (zstd), the tracker's head-pose topic; tracks turn, moving.
- ``video``: ROS 2 MCAP with Kinect depth frames (320x240, 10 Hz) and **no** head-pose topic:
  the head pose comes from the depth head-pose estimator; track moving.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from headadapt_cli.sim.session import DepthOptions
from headadapt_cli.sim.simulate import SimulateOptions, simulate

SAMPLES = {
    "book": SimulateOptions(task="book", tracks=("static", "moving", "leave"), formats=("bag",),
                            compression="lz4", seed=1),
    "bottle": SimulateOptions(task="bottle", tracks=("turn", "moving"), formats=("mcap",), seed=2),
    "video": SimulateOptions(task="video", tracks=("moving",), formats=("mcap",), seed=3,
                             depth=DepthOptions(320, 240, 10.0, rgb=False), depth_in_demos=True,
                             tracker=False),
}

_WHAT = {"static": "a head offset 5 cm and turned 12° from every demonstration, still",
         "turn": "a slow turn of 25° in yaw and 8° in pitch",
         "moving": "a person who moves 6 cm and turns 12° during the execution",
         "leave": "a head drifting 15 cm and 30° out of the demonstrated range"}


def readme(manifests: dict[str, dict]) -> str:
    """The sample_logs README: every file, its topics and counts, and what it shows."""
    lines = ["# Sample logs", "",
             "Simulated sessions of a person teaching Baxter the paper's three tasks, and head "
             "tracks to adapt to. Regenerate with `make sample-logs` (deterministic: the same "
             "messages; numbers equal to 1e-9 of their scale on another machine or library "
             "build). `make demo` runs the whole pipeline on them.", "",
             "Every log has `/robot/joint_states` (100 Hz, the real robot's 17-name layout plus "
             "the gripper fingers as separate one-name messages), "
             "`/robot/limb/left/endpoint_state` (100 Hz), "
             "`/robot/end_effector/left_gripper/state` (20 Hz), `/tf_static` (the Kinect's "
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
                     "estimator."}[task]


def write_samples(out: Path) -> dict[str, dict]:
    """Regenerate every sample under ``out`` (replacing what is there)."""
    out.mkdir(parents=True, exist_ok=True)
    manifests = {}
    for task, opts in SAMPLES.items():
        print(f"simulating {task} ...", file=sys.stderr)
        manifests[task] = simulate(out / task, opts, force=True)
    (out / "README.md").write_text(readme(manifests) + "\n")
    return manifests


if __name__ == "__main__":
    target = Path(sys.argv[1] if len(sys.argv) > 1 else "sample_logs")
    if target.exists() and not (target / "README.md").exists() and any(target.iterdir()):
        sys.exit(f"{target} exists and is not a sample_logs folder")
    for child in ("book", "bottle", "video"):
        if (target / child).exists():
            shutil.rmtree(target / child)
    m = write_samples(target)
    total = sum(f["bytes"] for v in m.values() for f in v["files"])
    print(json.dumps({"files": sum(len(v["files"]) for v in m.values()), "bytes": total}))
