"""``headadapt simulate``: a task's demonstrations and test head tracks as robot logs, on Baxter
or a wheelchair-mounted Kinova JACO (:data:`~headadapt_cli.sim.scenario.SIM_ROBOTS`)."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from headadapt_cli.atomic import SIMULATION, atomic_dir, claim_output, holds_outputs
from headadapt_cli.errors import UsageError
from headadapt_cli.robot import DEFAULT_ROBOT, preset_robot
from headadapt_cli.sim.scenario import SIM_ROBOTS
from headadapt_cli.sim.session import (
    TRACKS,
    DepthOptions,
    TrackerModel,
    demonstration_sessions,
    track_session,
    write_session_log,
)
from headadapt_cli.tasks import SIM_TASKS

#: --format -> (container, file suffix)
FORMATS = {"bag": ("ros1-bag", ".bag"), "mcap": ("mcap-ros2", ".mcap")}


@dataclass(frozen=True)
class SimulateOptions:
    """What to simulate: the robot (a preset of :data:`SIM_ROBOTS`) and its arm (``None``: its
    first), counts, seed, containers, depth frames and the tracker topic."""

    task: str
    demos: int = 3
    tracks: tuple[str, ...] = TRACKS
    seed: int = 0
    formats: tuple[str, ...] = ("bag",)
    depth: DepthOptions | None = None
    depth_in_demos: bool = False
    tracker: bool = True
    arm: str | None = None
    compression: str | None = None
    subject: int = 0
    robot: str = DEFAULT_ROBOT

    def check(self) -> None:
        if self.robot not in SIM_ROBOTS:
            raise UsageError(f"unknown robot {self.robot!r} for simulate; one of "
                             f"{', '.join(SIM_ROBOTS)}")
        if self.task not in SIM_TASKS:
            raise UsageError(f"unknown task {self.task!r}; one of {', '.join(SIM_TASKS)}")
        if self.demos < 1:
            raise UsageError("--demos must be at least 1")
        unknown = set(self.tracks) - set(TRACKS)
        if unknown:
            raise UsageError(f"unknown track kind(s) {sorted(unknown)}; one of {TRACKS}")
        if not self.tracker and self.depth is None:
            raise UsageError("without the tracker topic the logs need --depth for the head")


@holds_outputs
def simulate(out: str | Path, opts: SimulateOptions, force: bool = False,
             progress: Callable[[str], None] | None = None) -> dict:
    """Write ``demos/`` and ``tracks/`` logs and ``manifest.json`` into ``out``; return it."""
    from headadapt_cli.kinematics import ArmKinematics

    opts.check()
    robot = preset_robot(opts.robot)
    arm = robot.arm(opts.arm).name
    claim_output(out, kind=SIMULATION, force=force)
    kin = ArmKinematics(robot, arm)
    sessions = demonstration_sessions(kin, opts.task, opts.demos, opts.seed, opts.subject)
    rest = sessions[0].q_arm_rad[0]
    duration = max(s.t_s[-1] for s in sessions) + 3.0
    tracks = [track_session(kin, opts.task, kind, opts.seed, duration, rest, opts.subject)
              for kind in opts.tracks]
    tracker = TrackerModel() if opts.tracker else None
    # the robot is named when it is not the default (manifests without it are Baxter's)
    manifest: dict = {"task": opts.task, "seed": opts.seed, "arm": arm,
                      **({"robot": robot.name} if robot.name != DEFAULT_ROBOT else {}),
                      "subject": opts.subject,
                      "tracker_topic": opts.tracker, "files": []}
    with atomic_dir(out, force=force, kind=SIMULATION) as tmp:
        for folder, group in (("demos", sessions), ("tracks", tracks)):
            (tmp / folder).mkdir()
            for session in group:
                depth = opts.depth if (folder == "tracks" or opts.depth_in_demos) else None
                for fmt in opts.formats:
                    container, suffix = FORMATS[fmt]
                    rel = f"{folder}/{session.name}{suffix}"
                    if progress is not None:
                        progress(rel)
                    compression = opts.compression if fmt == "bag" else "zstd"
                    counts = write_session_log(tmp / rel, container, session, kin, opts.seed,
                                               tracker=tracker, depth=depth,
                                               compression=compression)
                    manifest["files"].append({
                        "path": rel, "kind": session.kind, "container": container,
                        "bytes": (tmp / rel).stat().st_size,
                        "duration_s": round(float(session.t_s[-1]), 3), "topics": counts,
                        **({"track": session.meta["track"]} if "track" in session.meta else {})})
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest
