"""``headadapt adapt``: index + head track -> joint trajectories, MCAP, plots, summary."""

from __future__ import annotations

import click

from headadapt_cli.adapt import AdaptOverrides, AdaptSettings
from headadapt_cli.clock import ALIGN_MODES, DEFAULT_ALIGN
from headadapt_cli.commands.options import PhaseProgress, force_option, json_option, robot_options
from headadapt_cli.tasks import PRESETS, TaskParams, task_params


@click.command("adapt")
@click.argument("index", type=click.Path(dir_okay=False))
@click.argument("head_track", type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(file_okay=False),
              help="Output directory (must not exist unless --force).")
@click.option("--task", type=click.Choice(sorted(PRESETS)), default=None,
              help="Task preset (default: the demonstrations' task, else generic).")
@click.option("--beta", type=float, default=None,
              help="Eq. 2 rotation weight [m/rad] (default: the index's).")
@click.option("--k", "knn_k", type=int, default=None,
              help="Demonstrations blended per step (default: the index's).")
@click.option("--hysteresis", type=float, default=None,
              help="Keep the current demonstration unless another is nearer by this much [m].")
@click.option("--tf-midpoint", type=float, default=None, help="TF midpoint d̂ [m].")
@click.option("--tf-slope", type=float, default=None, help="TF slope k [1/m].")
@click.option("--task-point-ee", type=(float, float, float), default=None,
              help="Tool task point in the ee frame [m].")
@click.option("--task-point-head", type=(float, float, float), default=None,
              help="Head task point in the head frame [m].")
@click.option("--accel-limit", type=float, default=None,
              help="Shoulder/elbow acceleration limit [rad/s²] (wrists scaled by their speed "
                   f"limits; default {TaskParams.accel_limit_rad_s2:g}).")
@click.option("--speed-fraction", type=float, default=None,
              help="Fraction of the URDF velocity limits the plan may use.")
@click.option("--alpha", type=float, default=None,
              help=f"EMA weight of the newest head sample.  [default: {AdaptSettings.alpha}]")
@click.option("--max-gap", type=float, default=None,
              help="Head gap [s] after which the filter restarts.  "
                   f"[default: {AdaptSettings.max_gap_s}]")
@click.option("--rate", type=float, default=None,
              help=f"Output trajectory rate [Hz].  [default: {AdaptSettings.output_rate_hz}]")
@click.option("--control-rate", type=float, default=None,
              help=f"Control-step rate [Hz].  [default: {AdaptSettings.control_rate_hz}]")
@click.option("--head-topic", default=None, help="Head-pose topic when HEAD_TRACK is a log.")
@click.option("--head-source", type=click.Choice(["auto", "topic", "tf", "depth"]), default=None,
              help="Where the head pose comes from when HEAD_TRACK is a log (as for ingest).")
@click.option("--truth", "truth_path", type=click.Path(exists=False), default=None,
              help="True head track (CSV/Parquet, or a simulated log) for the task metrics.")
@click.option("--truth-topic", default="/sim/head_pose_truth", show_default=True,
              help="Head-pose topic of the truth when --truth is a log.")
@click.option("--truth-time-offset", "truth_time_offset_s", type=float, default=None,
              help="Seconds added to the --truth times to put them in the head track's clock "
                   "(0: as recorded).")
@click.option("--align", "truth_align", type=click.Choice(ALIGN_MODES), default=None,
              help="clock (default): --truth and HEAD_TRACK as recorded, in one clock; start: "
                   "line up the truth's first time with the track's on purpose.")
@click.option("--allow-unreachable", is_flag=True,
              help="Write outputs even when IK fails (exit 0).")
@click.option("--allow-contact", is_flag=True,
              help="Write outputs even when the person check fails (exit 0; the violating "
                   "samples flagged).")
@click.option("--no-person-check", is_flag=True,
              help="Do not check the trajectory against the person (stated in summary.json).")
@click.option("--person", "person_file", type=click.Path(dir_okay=False), default=None,
              help="TOML of the person's body ([body]) and the limits kept from it ([limits]); "
                   "default: an average adult, 5 cm keep-out, 0.15 m/s within 0.15 m of the "
                   "face.")
@click.option("--no-plots", is_flag=True, help="Skip the PNG figures.")
@click.option("--baseline", "baseline", default=None, metavar="NAMES",
              help="Also run baselines on the same index and track, into OUTPUT/baselines/<name>/"
                   ": replay (the demonstration nearest to the first head pose, unchanged), dmp "
                   "(a head-frame Cartesian DMP of it; needs the dmp extra), e.g. replay,dmp.")
@robot_options()
@force_option
@json_option
@click.pass_context
def command(ctx, index, head_track, output, task, beta, knn_k, hysteresis, tf_midpoint, tf_slope,
            task_point_ee, task_point_head, accel_limit, speed_fraction, alpha, max_gap, rate,
            control_rate, head_topic, head_source, truth_path, truth_topic, truth_time_offset_s,
            truth_align, allow_unreachable, allow_contact, no_person_check, person_file,
            no_plots, baseline, robot, force, as_json):
    """Adapt the demonstrations in INDEX to the head track HEAD_TRACK.

    HEAD_TRACK is a CSV (time,x,y,z,qx,qy,qz,qw: s, m, T_base_head), a Parquet file with the
    same columns, or a robot log that `ingest` reads. The robot is the index's (--robot and the
    other robot options must name the same robot and URDF). Writes joints.csv (Baxter SDK format;
    time,<joint names>,gripper for other robots),
    trajectory.parquet, trajectory.mcap, summary.json and plots into OUTPUT. Times are used as
    recorded: the outputs are stamped in HEAD_TRACK's clock, and --truth must share it (or be
    put in it with --truth-time-offset or --align start).
    Every output sample is checked against the person (body volumes hung from the head pose):
    a keep-out or near-face speed violation names the first one and writes nothing.
    Exit codes: 0 done, 1 bad input, 2 usage, 3 unreachable waypoints (of the method's; a
    baseline's are counted in its summary), 5 too close to the person or too fast near the
    face.

    \b
    Example:
      headadapt adapt book.index track.csv -o run/ --task book --json
    """
    from headadapt_cli.baselines import parse_baselines
    from headadapt_cli.pipeline import adapt_to_dir

    baselines = parse_baselines(baseline)
    overrides = AdaptOverrides(
        beta_m_per_rad=beta, knn_k=knn_k, hysteresis_m=hysteresis, tf_midpoint_m=tf_midpoint,
        tf_slope_per_m=tf_slope, task_point_ee_m=task_point_ee,
        task_point_head_m=task_point_head, accel_limit_rad_s2=accel_limit,
        speed_fraction=speed_fraction, alpha=alpha, max_gap_s=max_gap, output_rate_hz=rate,
        control_rate_hz=control_rate)
    # every option in its range before any file is read (UsageError, exit 2); the same checks
    # run again once the index's β and k are known
    overrides.settings(overrides.task_params(task_params(task or "generic")))
    with PhaseProgress(ctx, "adapting", enabled=not as_json) as progress:
        summary = adapt_to_dir(index, head_track, output, task=task, overrides=overrides,
                               robot=robot, force=force,
                               allow_unreachable=allow_unreachable, plots=not no_plots,
                               progress=progress, truth_path=truth_path,
                               head_topic=head_topic, head_source=head_source,
                               truth_topic=truth_topic, truth_align=truth_align or DEFAULT_ALIGN,
                               truth_time_offset_s=truth_time_offset_s or 0.0,
                               person_check=not no_person_check, person_file=person_file,
                               allow_contact=allow_contact, baselines=baselines)
    m = summary.metrics
    if as_json:
        from headadapt_cli.outputs import dumps_json

        click.echo(dumps_json({**summary.to_json(), "outdir": str(output)}))
        return
    click.echo(f"wrote {output}: {m['duration_adapted_s']:.2f} s adapted "
               f"(demo {m['duration_demo_s']:.2f} s), task-point error "
               f"{_fmt(m['task_error_mm'])} mm / {_fmt(m['task_error_deg'])}°, "
               f"IK failures {m['ik_failures']}, max joint speed "
               f"{m['max_joint_speed_fraction'] * 100:.0f} % of limit; {_person(summary)}")
    if baselines:
        _echo_baselines(output, summary)


def _person(summary) -> str:
    """What the person check found, in a few words."""
    m = summary.metrics
    if not summary.person.get("checked"):
        return "person check off"
    return (f"person {_fmt(m['min_person_distance_m'] * 100)} cm away at least, "
            f"{m['keep_out_violations']} keep-out and {m['near_face_speed_violations']} "
            f"speed violation(s), near the face at most {_fmt(m['near_face_max_speed_mps'])} "
            "m/s")


def _echo_baselines(output, summary) -> None:
    """One line per baseline beside the method: task-point error and the task's verdict."""
    from headadapt_cli.baselines import baseline_summaries

    rows = [("method", summary), *baseline_summaries(output).items()]
    for name, s in rows:
        m, tm = s.metrics, s.task_metrics
        verdict = ("no task metric" if not tm else
                   "task metric " + ("pass" if tm.get("pass") else "FAIL"))
        click.echo(f"  {name:7} task-point error {_fmt(m['task_error_mm'])} mm, "
                   f"{m['duration_adapted_s']:.2f} s, IK failures {m['ik_failures']}, {verdict}")


def _fmt(x) -> str:
    return "n/a" if x is None else f"{x:.2f}"
