"""``headadapt estimate-head``: head track from the depth frames of a log."""

from __future__ import annotations

import click

from headadapt_cli.commands.options import PhaseProgress, force_option, json_option


@click.command("estimate-head")
@click.argument("log", type=click.Path(exists=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Head track to write (.csv or .parquet).")
@click.option("--model", "model_path", type=click.Path(dir_okay=False), default=None,
              help="Head-pose model (default: the one shipped with headadapt).")
@click.option("--depth-topic", default=None, help="Depth image topic (default: found).")
@click.option("--info-topic", default=None,
              help="camera_info topic (default: the one beside the depth topic).")
@click.option("--intrinsics", default=None, metavar="FX,FY,CX,CY",
              help="Depth camera intrinsics [px], instead of camera_info.")
@click.option("--base-frame", default="base", show_default=True,
              help="Robot base frame of the base-frame track.")
@click.option("--extrinsics", type=click.Path(dir_okay=False), default=None,
              help="T_base_cam file (YAML/JSON), instead of the log's /tf_static.")
@click.option("--frame", type=click.Choice(["both", "base", "camera"]), default="both",
              show_default=True,
              help="Track(s) to write: base frame at OUTPUT and camera frame at "
                   "OUTPUT_cam (both), or one of them at OUTPUT.")
@click.option("--step", type=click.IntRange(1), default=1, show_default=True,
              help="Use every n-th depth frame.")
@click.option("--no-refine", is_flag=True,
              help="Forest votes only, no fit to the head shape model.")
@click.option("--single-pass", is_flag=True,
              help="Every frame alone (default: session mode, every frame fitted again to the "
                   "person's head surface fused from the session's confident frames).")
@click.option("--salvage", is_flag=True, help="Read what a damaged log still holds.")
@force_option
@json_option
@click.pass_context
def command(ctx, log, output, model_path, depth_topic, info_topic, intrinsics, base_frame,
            extrinsics, frame, step, no_refine, single_pass, salvage, force, as_json):
    """Estimate the head pose in every depth frame of LOG (16UC1 mm or 32FC1 m).

    Frames without a head give empty rows (NaN); the track is in the robot base frame
    (T_base_head = T_base_cam · T_cam_head, T_base_cam from /tf_static or --extrinsics) and
    in the camera's optical frame. Frames are streamed; in session mode (the default) each
    keeps its head's points (about 10 kB) for the second pass, and a log with several people
    is split where the fused head surface stops fitting.

    \b
    Example:
      headadapt estimate-head session.bag -o head.csv
    """
    from headadapt_cli.headpose.pipeline import estimate_head_file

    with PhaseProgress(ctx, "estimating") as bar:
        info = estimate_head_file(log, output, model_path=model_path, depth_topic=depth_topic,
                                  info_topic=info_topic, intrinsics=intrinsics,
                                  base_frame=base_frame, extrinsics=extrinsics, frame=frame,
                                  step=step, refine=not no_refine,
                                  session=not single_pass, salvage=salvage,
                                  force=force, progress=bar)
    if as_json:
        from headadapt_cli.outputs import dumps_json

        click.echo(dumps_json(info))
        return
    click.echo(f"wrote {', '.join(info['outputs'])}: head found in {info['found']} of "
               f"{info['frames']} depth frame(s) of {info['depth_topic']}")
    if info["session"]:
        click.echo(f"  session mode: {info['session_refitted']} frame(s) fitted to the person's "
                   f"head surface, {info['session_recovered']} more found on it, "
                   f"{info['session_segments']} segment(s)")
    for reason, n in sorted(info["no_pose"].items(), key=lambda kv: -kv[1]):
        click.echo(f"  no pose in {n} frame(s): {reason}")
    if not info["base_track"] and frame != "camera":
        click.echo(f"  no base-frame track: {info['base_error']}", err=True)
