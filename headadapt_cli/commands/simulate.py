"""``headadapt simulate``: simulated demonstrations and head tracks as robot logs (Baxter, or a
Kinova JACO beside a wheelchair)."""

from __future__ import annotations

import click

from headadapt_cli.commands.options import force_option, json_option, progress_enabled
from headadapt_cli.robot import DEFAULT_ROBOT
from headadapt_cli.tasks import SIM_TASKS


def _resolution(ctx, param, value: str):
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter("expected WIDTHxHEIGHT, e.g. 640x480") from None
    if w < 8 or h < 8:
        raise click.BadParameter("at least 8x8")
    return w, h


@click.command("simulate")
@click.argument("task", type=click.Choice(SIM_TASKS))
@click.option("-o", "--output", required=True, type=click.Path(file_okay=False),
              help="Output directory (demos/, tracks/, manifest.json).")
@click.option("--robot", default=DEFAULT_ROBOT, show_default=True,
              help="baxter (a person standing before it) or jaco (a Kinova JACO j2s6s200 on "
                   "the right side rail of the wheelchair the person sits in).")
@click.option("--demos", default=3, show_default=True, help="Demonstrations to record.")
@click.option("--tracks", default=4, show_default=True,
              help="Test head tracks (static, turn, moving, leave, lean, turn-away; first N).")
@click.option("--seed", default=0, show_default=True, help="Seed: same seed, same files.")
@click.option("--subject", default=0, show_default=True,
              help="Which of the seed's person shapes sits for every recording.")
@click.option("--format", "fmt", type=click.Choice(["bag", "mcap", "both"]), default="bag",
              show_default=True, help="ROS 1 bag, ROS 2 MCAP, or both.")
@click.option("--depth/--no-depth", default=False, show_default=True,
              help="Render Kinect depth (and RGB) frames into the track logs.")
@click.option("--depth-in-demos", is_flag=True, help="Also render frames into the demonstrations.")
@click.option("--resolution", default="640x480", show_default=True, callback=_resolution,
              help="Depth/RGB image size WxH.")
@click.option("--depth-rate", default=30.0, show_default=True, help="Frame rate [Hz].")
@click.option("--no-rgb", is_flag=True, help="Depth frames only.")
@click.option("--bag-compression", type=click.Choice(["none", "bz2", "lz4"]), default="none",
              show_default=True, help="Chunk compression of ROS 1 bags (MCAP: zstd).")
@click.option("--no-tracker", is_flag=True,
              help="Leave out the head-pose topic (depth frames are then the head source).")
@force_option
@json_option
@click.pass_context
def command(ctx, task, output, robot, demos, tracks, seed, subject, fmt, depth, depth_in_demos,
            resolution, depth_rate, no_rgb, bag_compression, no_tracker, force, as_json):
    """Simulate a person teaching TASK to a robot, and head tracks to adapt to.

    Writes demos/*.bag|mcap (the robot's topics at 100 Hz: Baxter's joint states in the real
    robot's layout, endpoint and gripper state; JACO's /joint_states with its finger joints and
    the kinova-ros tool pose; /tf_static with the Kinect, the true head pose on
    /sim/head_pose_truth and a tracker's noisy estimate on /head_tracker/pose) and tracks/*:
    static, turn, moving, leave (--tracks 6 adds lean and turn-away).

    \b
    Examples:
      headadapt simulate book -o sim_book --demos 3 --format both --depth --resolution 320x240
      headadapt simulate bottle --robot jaco -o sim_jaco --format mcap
    """
    from headadapt_cli.sim.session import DepthOptions
    from headadapt_cli.sim.simulate import SimulateOptions, simulate

    formats = ("bag", "mcap") if fmt == "both" else (fmt,)
    depth_opts = (DepthOptions(resolution[0], resolution[1], depth_rate, not no_rgb)
                  if depth or depth_in_demos else None)
    from headadapt_cli.errors import UsageError
    from headadapt_cli.sim.session import TRACKS

    if not 0 <= tracks <= len(TRACKS):
        raise UsageError(f"--tracks must be between 0 and {len(TRACKS)}")
    opts = SimulateOptions(task=task, demos=demos, tracks=TRACKS[:tracks], seed=seed,
                           formats=formats,
                           depth=depth_opts, depth_in_demos=depth_in_demos,
                           tracker=not no_tracker, subject=subject, robot=robot,
                           compression=None if bag_compression == "none" else bag_compression)
    show = progress_enabled(ctx) and not as_json
    manifest = simulate(output, opts, force=force,
                        progress=(lambda f: click.echo(f"  writing {f}", err=True)) if show
                        else None)
    if as_json:
        from headadapt_cli.outputs import dumps_json

        click.echo(dumps_json(manifest))
    else:
        click.echo(f"wrote {output}: {len(manifest['files'])} log(s) of task {task} on {robot}")
