"""``headadapt ingest``: recorded logs -> a demonstration set."""

from __future__ import annotations

import sys

import click

from headadapt_cli.clock import ALIGN_MODES
from headadapt_cli.commands.options import (
    force_option,
    json_option,
    progress_enabled,
    robot_options,
)
from headadapt_cli.robot import RobotChoice


def _topic_pairs(values: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    out = []
    for v in values:
        role, sep, topic = v.partition("=")
        if not sep or not role or not topic:
            raise click.BadParameter(f"{v!r}: expected ROLE=TOPIC", param_hint="--topic")
        out.append((role.strip(), topic.strip()))
    return tuple(out)


@click.command("ingest")
@click.argument("logs", nargs=-1, required=True, type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Demonstration set to write (Parquet).")
@click.option("--config", type=click.Path(dir_okay=False),
              help="TOML file: [ingest] settings (option names with _) and [topics] ROLE = TOPIC.")
@click.option("--rate", "rate_hz", type=float, help="Clock of the demonstrations [Hz] (20).")
@click.option("--alpha", type=float, help="EMA weight of the newest head sample (0.2).")
@click.option("--max-gap", "max_gap_s", type=float,
              help="Head gap [s] that restarts the filter; gaps reported (0.5).")
@click.option("--arm", type=click.Choice(["auto", "left", "right"]),
              help="Demonstrating arm (auto: the one that moves most, else closer to the head).")
@click.option("--task", help="Task name (default: from the log name, e.g. book_03.bag -> book).")
@click.option("--head-source", type=click.Choice(["auto", "topic", "tf", "depth"]),
              help="Where the head pose comes from (auto).")
@click.option("--head-topic", help="PoseStamped/TransformStamped topic of the head.")
@click.option("--head-frame", help="tf frame of the head (with --head-source tf).")
@click.option("--head-track", "head_tracks", multiple=True, type=click.Path(),
              help="Head-track file (CSV time,x,y,z,qx,qy,qz,qw or a log), one per log; "
                   "needed for a Baxter joint CSV.")
@click.option("--head-time-offset", "head_time_offset_s", type=float,
              help="Seconds added to the --head-track times to put them in the log's clock "
                   "(0: both are used as recorded).")
@click.option("--align", type=click.Choice(ALIGN_MODES),
              help="clock: the --head-track times as recorded (default); start: line up its "
                   "first time with the log's first arm stamp on purpose.")
@click.option("--base-frame", help="Robot base frame (base).")
@click.option("--extrinsics", type=click.Path(dir_okay=False),
              help="YAML/JSON T_base_cam (parent, child, translation, rotation); wins over tf.")
@click.option("--joints-topic", help="JointState topic (/robot/joint_states).")
@click.option("--topic", "topic_pairs", multiple=True, metavar="ROLE=TOPIC",
              help="Topic of a role: endpoint_left, gripper_right, tf, tf_static, ...")
@click.option("--clock", type=click.Choice(["header", "log"]),
              help="Stamps to use: message headers (default) or log times.")
@click.option("--split", help="'gripper' (one demonstration per grasp) or START:END[,...] [s].")
@click.option("--split-pad", "split_pad_s", type=float,
              help="Seconds kept before and after each grasp with --split gripper (0.5).")
@click.option("--min-duration", "min_duration_s", type=float,
              help="Shorter split pieces are dropped [s] (1).")
@click.option("--salvage", is_flag=True, default=None,
              help="Read truncated .bag/.mcap files up to their last complete chunk.")
@click.option("--max-message-mb", type=float,
              help="Largest message read [MB] (64); larger ones are refused on the topics "
              "used, skipped elsewhere.")
@click.option("-j", "--jobs", type=int, help="Logs read in parallel (1).")
@robot_options(base_frame=False)
@force_option
@json_option
@click.pass_context
def command(ctx: click.Context, logs: tuple[str, ...], output: str, config: str | None,
            head_tracks: tuple[str, ...], joints_topic: str | None,
            topic_pairs: tuple[str, ...], jobs: int | None, force: bool, as_json: bool,
            robot: RobotChoice, **settings: object) -> None:
    """Ingest recorded LOGS (ROS 1 .bag, rosbag2 directories, MCAP, Baxter joint CSV with
    --head-track) into one demonstration set, one demonstration per log (or per --split piece).
    Any arm (--robot, --robot-file, --urdf with --arm-joints): its sensor_msgs/JointState with the
    robot's joint names, the tool pose by forward kinematics, the gripper from its joint; a joint
    CSV time,<joint names>…[,gripper].

    \b
    Examples:
      headadapt ingest book_01.bag book_02.bag -o book.parquet
      headadapt ingest demo.mcap -o demos.parquet --head-topic /tracker/head --arm left
      headadapt ingest rec.csv --head-track rec_head.csv -o demos.parquet
      headadapt ingest rec.csv --head-track head.bag --head-topic /tracker/head -o d.parquet
      headadapt ingest long.bag -o demos.parquet --split gripper --json
      headadapt ingest feeding.mcap --robot jaco --head-topic /head_pose -o jaco.parquet
    Exit codes: 0 ok, 1 bad input (unreadable log, missing topic, no overlap, ...), 2 usage.
    Nothing is written unless every log is ingested.
    """
    from headadapt_cli.ingest.driver import ingest
    from headadapt_cli.ingest.options import load_options

    topics = dict(_topic_pairs(topic_pairs))
    if joints_topic:
        topics["joints"] = joints_topic
    if robot.given:
        settings["robot"] = robot.resolve()
    options = load_options(config, topics=tuple(topics.items()), **settings)
    show = progress_enabled(ctx)
    if show:
        with click.progressbar(length=1000 * len(logs), label="ingest", file=sys.stderr) as bar:
            done = [0.0] * len(logs)

            def progress(i: int, fraction: float) -> None:
                step = int(1000 * (fraction - done[i]))
                if step > 0:
                    done[i] += step / 1000
                    bar.update(step)

            result = ingest(logs, output, options, head_tracks=head_tracks, jobs=jobs,
                            force=force, progress=progress)
    else:
        result = ingest(logs, output, options, head_tracks=head_tracks, jobs=jobs, force=force)
    summary = result.summary()
    if as_json:
        from headadapt_cli.outputs import dumps_json

        click.echo(dumps_json(summary, indent=1))
        return
    for r in result.reports:
        head = r.head_topic or r.head_source
        if r.head_track is not None:
            head = f"track {r.head_track}"
        click.echo(f"{r.path}: {', '.join(r.demos)}; {r.arm} arm ({r.arm_reason}); head "
                   f"{head}; end-effector {r.ee_source}")
        if r.head_alignment is not None:
            a = r.head_alignment
            shift = (f"shifted by {a['shift_s']:+.3f} s ({a['mode']})" if a["shift_s"]
                     else "as recorded, in the log's clock")
            click.echo(f"  head track {shift}; overlap {a['overlap_s'][0]:.3f}–"
                       f"{a['overlap_s'][1]:.3f} s")
    for w in summary["warnings"]:
        click.echo(f"warning: {w}", err=True)
    c = summary["counts"]
    click.echo(f"wrote {result.output}: {c['demos']} demonstration(s), {c['samples']} samples "
               f"from {c['logs']} log(s)")
