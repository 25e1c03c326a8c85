"""``headadapt train-head-model``: train the depth head-pose forest on rendered frames."""

from __future__ import annotations

import click

from headadapt_cli.commands.options import force_option, json_option, progress_enabled


@click.command("train-head-model")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Model file to write (.npz).")
@click.option("--frames", "n_frames", type=click.IntRange(10), default=20000, show_default=True,
              help="Rendered training frames.")
@click.option("--subjects", "n_subjects", type=click.IntRange(1), default=2000,
              show_default=True, help="Subject shapes among the training frames.")
@click.option("--seed", type=int, default=1, show_default=True,
              help="Seed of the training frames (validation frames use seed + 1000).")
@click.option("--trees", type=click.IntRange(1, 64), default=10, show_default=True)
@click.option("--depth", "max_depth", type=click.IntRange(2, 30), default=20, show_default=True,
              help="Maximum tree depth.")
@click.option("--features", "n_features", type=click.IntRange(1), default=200,
              show_default=True, help="Candidate tests per node.")
@click.option("--val-frames", type=click.IntRange(1), default=40, show_default=True,
              help="Validation frames recorded in the model.")
@click.option("--no-refine", is_flag=True, help="No head shape model (no refinement) in the model.")
@click.option("--biwi", type=click.Path(file_okay=False), default=None,
              help="Also train on a Biwi Kinect Head Pose Database folder.")
@click.option("--biwi-step", type=click.IntRange(1), default=10, show_default=True,
              help="Use every n-th Biwi frame.")
@click.option("--widen", type=click.FloatRange(0.0, 1.0), default=None,
              help="Fraction of the frames widened beyond the simulator's heads and camera "
                   "(other shapes, hair, beards, glasses, caps, time-of-flight and stereo noise, "
                   "cups, head-sized objects), e.g. 0.75.  [default: 0: the simulator's own "
                   "only]")
@click.option("--patches", type=click.IntRange(3), default=None,
              help="Patches cut from each frame with a person (head, near and far in the "
                   "proportions 12:5:5).  [default: 22]")
@click.option("--shape-subjects", type=click.IntRange(2), default=None,
              help="Subjects whose head distance fields make the shape model.  [default: 300]")
@click.option("--jobs", type=click.IntRange(1, 64), default=1, show_default=True,
              help="Processes rendering the frames (the model does not depend on it).")
@force_option
@json_option
@click.pass_context
def command(ctx, output, n_frames, n_subjects, seed, trees, max_depth, n_features, val_frames,
            no_refine, biwi, biwi_step, widen, patches, shape_subjects, jobs, force, as_json):
    """Train a head-pose model on frames rendered by the simulator (and Biwi, if given).

    The command line, seed, hyper-parameters and validation figures are recorded in the model;
    the same command gives the same model. The package ships one (the default of
    `estimate-head`).

    \b
    Example:
      headadapt train-head-model -o head.npz --frames 20000 --seed 1 --jobs 2
    """
    from headadapt_cli.headpose.pipeline import train_model_file

    args = [f"-o {output}", f"--frames {n_frames}", f"--subjects {n_subjects}",
            f"--seed {seed}", f"--trees {trees}", f"--depth {max_depth}",
            f"--features {n_features}", f"--val-frames {val_frames}"]
    if widen is not None:
        args.append(f"--widen {widen:g}")
    if patches is not None:
        args.append(f"--patches {patches}")
    if shape_subjects is not None:
        args.append(f"--shape-subjects {shape_subjects}")
    if no_refine:
        args.append("--no-refine")
    if biwi:
        args += [f"--biwi {biwi}", f"--biwi-step {biwi_step}"]
    command_line = "headadapt train-head-model " + " ".join(args)
    bar = _StageBar(ctx)
    info = train_model_file(output, n_frames=n_frames, n_subjects=n_subjects, seed=seed,
                            trees=trees, max_depth=max_depth, n_features=n_features,
                            val_frames=val_frames, refine=not no_refine, biwi=biwi,
                            biwi_step=biwi_step, jobs=jobs, force=force,
                            command=command_line, progress=bar, widen=widen, patches=patches,
                            shape_subjects=shape_subjects)
    bar.close()
    if as_json:
        from headadapt_cli.outputs import dumps_json

        click.echo(dumps_json(info))
    else:
        f = info["validation"]["figures"]

        def num(key: str) -> str:     # None when no validation frame was detected
            return "-" if f[key] is None else f"{f[key]:.1f}"

        click.echo(f"wrote {output} ({info['size_mb']:.1f} MB, {info['n_nodes']} nodes); "
                   f"validation on {f['n_person_frames']} + {f['n_empty_frames']} frames: "
                   f"MAE yaw/pitch/roll {num('mae_yaw_deg')}/{num('mae_pitch_deg')}/"
                   f"{num('mae_roll_deg')} deg, median centre {num('median_centre_mm')} mm, "
                   f"detection {100 * f['detection_rate']:.1f} %")


class _StageBar:
    """One line per stage on a terminal: frames, trees, validation."""

    def __init__(self, ctx: click.Context) -> None:
        self.enabled = progress_enabled(ctx)
        self.stage: str | None = None

    def __call__(self, stage: str, fraction: float) -> None:
        if not self.enabled:
            return
        if stage != self.stage and self.stage is not None:
            click.echo("", err=True)
        self.stage = stage
        click.echo(f"\r{stage}: {100 * fraction:5.1f} %", nl=False, err=True)

    def close(self) -> None:
        if self.enabled and self.stage is not None:
            click.echo("", err=True)
