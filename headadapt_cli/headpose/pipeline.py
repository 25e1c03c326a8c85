"""What the head-pose commands do, below the command line: train a model file, estimate a
head track from a log. Nothing here imports click or prints."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from headadapt_cli.atomic import claim_output, holds_outputs
from headadapt_cli.headpose.modelio import HEADPOSE_MODEL
from headadapt_cli.headtrack import HEAD_TRACK


@holds_outputs
def train_model_file(output: str | Path, *, n_frames: int, n_subjects: int, seed: int,
                     trees: int, max_depth: int, n_features: int, val_frames: int,
                     refine: bool, biwi: str | None, biwi_step: int, jobs: int, force: bool,
                     command: str, widen: float | None = None, patches: int | None = None,
                     shape_subjects: int | None = None,
                     progress: Callable[[str, float], None] | None = None) -> dict:
    """Train a model (:func:`training.train_model`) and write it; a summary for the command.
    ``widen``: the fraction of widened frames (:mod:`.widen`; 0 or None: the simulator's own
    frames only, as the shipped model was trained; the shape model is the simulator's own
    either way, see :attr:`.training.TrainingConfig.shape_widening`);
    ``patches``: patches per person frame (None: the default), head / near / far in proportion;
    ``shape_subjects``: subjects of the shape model (None: the default)."""
    from headadapt_cli.headpose.modelio import save_model
    from headadapt_cli.headpose.training import TrainingConfig, train_model
    from headadapt_cli.headpose.widen import Widening

    claim_output(output, kind=HEADPOSE_MODEL, force=force, inputs=[biwi])
    base = TrainingConfig()
    config = replace(base, n_frames=n_frames, n_subjects=n_subjects, seed=seed,
                     forest=replace(base.forest, n_trees=trees, max_depth=max_depth,
                                    n_features=n_features),
                     n_val_frames=val_frames, refine=base.refine if refine else None,
                     biwi=str(biwi) if biwi else None, biwi_step=biwi_step)
    if widen:
        config = replace(config, widening=Widening(fraction=widen))
    if patches is not None:
        config = replace(config, sampling=config.sampling.scaled(patches))
    if shape_subjects is not None:
        config = replace(config, shape_subjects=shape_subjects)
    model = train_model(config, command, jobs=jobs, progress=progress)
    save_model(output, model)
    t = model.training
    return {"output": str(output), "size_mb": Path(output).stat().st_size / 1e6,
            "n_nodes": t["n_nodes"], "n_patches": t["n_patches"], "seconds": t["seconds"],
            "validation": t["validation"], "command": command}


def parse_intrinsics(text: str | None):
    """``FX,FY,CX,CY`` [px] → :class:`~headadapt_cli.camera.PinholeCamera` (``None`` passes
    through)."""
    from headadapt_cli.camera import PinholeCamera
    from headadapt_cli.errors import UsageError

    if text is None:
        return None
    try:
        fx, fy, cx, cy = (float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"--intrinsics must be FX,FY,CX,CY in pixels, not {text!r}") from None
    if not (fx > 0 and fy > 0):
        raise UsageError(f"--intrinsics needs positive focal lengths, not {text!r}")
    return PinholeCamera(fx, fy, cx, cy)


@holds_outputs
def estimate_head_file(log: str | Path, output: str | Path, *, model_path: str | None = None,
                       depth_topic: str | None = None, info_topic: str | None = None,
                       intrinsics: str | None = None, base_frame: str = "base",
                       extrinsics: str | None = None, frame: str = "both", step: int = 1,
                       refine: bool = True, session: bool = True, salvage: bool = False,
                       force: bool = False,
                       progress: Callable[[float], None] | None = None) -> dict:
    """Estimate the head in every depth frame of ``log`` and write the track(s) (``session``:
    the second pass of :mod:`.session`; it needs the fit, so not without ``refine``)."""
    from headadapt_cli.errors import UsageError
    from headadapt_cli.headpose.logtrack import estimate_log, write_tracks
    from headadapt_cli.headpose.modelio import load_model

    out = Path(output)
    if out.suffix.lower() not in (".csv", ".parquet"):
        raise UsageError(f"head track output must end in .csv or .parquet, not {out.name!r}")
    inputs = (log, model_path, extrinsics)
    claim_output(out, kind=HEAD_TRACK, force=force, inputs=inputs)
    if frame == "both":
        claim_output(out.with_name(f"{out.stem}_cam{out.suffix}"), kind=HEAD_TRACK, force=force,
                     inputs=inputs)
    model = load_model(model_path)
    if not refine:
        model = model.with_settings(refine=False)
    track = estimate_log(log, depth_topic=depth_topic, info_topic=info_topic,
                         intrinsics=parse_intrinsics(intrinsics), base_frame=base_frame,
                         extrinsics=extrinsics, model=model, step=step, salvage=salvage,
                         progress=progress, session=session and refine)
    written = write_tracks(out, track, frame)
    return {"log": str(log), "outputs": [str(p) for p in written],
            "depth_topic": track.depth_topic, "info_topic": track.info_topic,
            "camera_frame": track.camera_frame, "base_frame": track.base_frame,
            "base_track": track.T_base_head is not None and frame != "camera",
            "base_error": track.base_error, "frames": track.n_frames, "found": track.n_found,
            "refined": track.counts.get("refined", 0), "no_pose": track.reasons,
            "session": session and refine,
            "session_segments": track.counts.get("session_segments", 0),
            "session_refitted": track.counts.get("session_refitted", 0),
            "session_recovered": track.counts.get("session_recovered", 0),
            "t0_ns": int(track.t_ns[0]),
            "model": str(model_path) if model_path else "shipped"}
