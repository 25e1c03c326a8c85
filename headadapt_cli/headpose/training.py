"""Training a head-pose model end to end: rendered (and Biwi) frames → patches → forest →
head shape model → validation figures, all recorded in the model.

Reproducible from ``TrainingConfig`` alone: training frames come from ``seed``, the validation
frames from ``seed + VALIDATION_SEED_OFFSET`` (other subject shapes, never used in training).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from headadapt_cli.headpose.features import PatchGeometry
from headadapt_cli.headpose.modelio import HeadPoseModel
from headadapt_cli.headpose.params import EstimatorParams
from headadapt_cli.headpose.refine import RefineParams
from headadapt_cli.headpose.scenes import PoseRanges
from headadapt_cli.headpose.shape import HeadShapeModel
from headadapt_cli.headpose.simshape import simulator_shape_model
from headadapt_cli.headpose.train import TrainParams, train_forest
from headadapt_cli.headpose.trainset import (
    FrameSpec,
    PatchSampling,
    assemble,
    biwi_frames,
    cut_frame,
    feature_pool,
    render_frames,
    rendered_parts,
)
from headadapt_cli.headpose.widen import Widening

VALIDATION_SEED_OFFSET = 1000
#: Training poses extend a little beyond the measured range, so that its edges are covered.
TRAINING_RANGES = PoseRanges(yaw_deg=85.0, pitch_deg=70.0, roll_deg=40.0, z_min_m=0.55,
                             z_max_m=1.6, border=0.12)


@dataclass(frozen=True)
class TrainingConfig:
    """Everything that decides a trained model (see the module docstring)."""

    n_frames: int = 20000
    seed: int = 1
    n_subjects: int = 2000
    occlusion_prob: float = 0.15
    empty_fraction: float = 0.12
    ranges: PoseRanges = TRAINING_RANGES
    sampling: PatchSampling = PatchSampling()
    geometry: PatchGeometry = PatchGeometry()
    forest: TrainParams = TrainParams()
    estimator: EstimatorParams = EstimatorParams()
    refine: RefineParams | None = field(default_factory=RefineParams)
    shape_subjects: int = 300
    shape_modes: int = 12
    n_val_frames: int = 40
    val_empty_fraction: float = 0.1
    biwi: str | None = None
    biwi_step: int = 10
    widening: Widening | None = None
    #: The shape model is built over the simulator's own subjects unless this is given, even
    #: when the frames are widened: with one forest trained on widened frames (20000, three
    #: quarters widened, proportions ±20 %, 16 bumps of 10 mm), shape models over widened
    #: subjects (three quarters or 30 % of them, 12 or 24 modes) let wrong poses fit too: own
    #: frames (seed 6060) median 2.1-2.3° against 1.56°, frames widened as the forest's (seed
    #: 5150) 7.6-9.4° against 7.05°, though 77-81 % of their heads were found against 64 %.
    shape_widening: Widening | None = None

    def training_spec(self) -> FrameSpec:
        return FrameSpec(self.n_frames, self.seed, n_subjects=self.n_subjects,
                         ranges=self.ranges, occlusion_prob=self.occlusion_prob,
                         empty_fraction=self.empty_fraction, widening=self.widening)

    def validation_spec(self) -> FrameSpec:
        """Validation frames: the measured ranges (:class:`PoseRanges` defaults), new subjects."""
        return FrameSpec(self.n_val_frames, self.seed + VALIDATION_SEED_OFFSET,
                         n_subjects=max(self.n_val_frames, 1),
                         empty_fraction=self.val_empty_fraction)


def train_model(config: TrainingConfig, command: str, jobs: int = 1,
                progress: Callable[[str, float], None] | None = None) -> HeadPoseModel:
    """Train, validate and describe a model; ``jobs`` processes render the frames (the model
    does not depend on it); ``progress(stage, fraction)``."""
    from headadapt_cli.headpose.validate import evaluate

    def report(stage: str, fraction: float) -> None:
        if progress is not None:
            progress(stage, fraction)

    t0 = time.perf_counter()
    spec = config.training_spec()
    parts = rendered_parts(spec, config.geometry, config.sampling, jobs,
                           lambda i, n: report("frames", i / max(n, 1)))
    if config.biwi:
        pool = feature_pool(config.seed, config.sampling)
        for k, fr in enumerate(biwi_frames(config.biwi, config.biwi_step)):
            parts.append(cut_frame(fr, spec.n_frames + k, config.seed, config.geometry,
                                   config.sampling, pool))
    tp = assemble(parts, feature_pool(config.seed, config.sampling), config.seed)
    del parts
    t_frames = time.perf_counter() - t0
    forest = train_forest(tp, config.forest, config.seed,
                          lambda i, n: report("trees", i / n))
    t_forest = time.perf_counter() - t0 - t_frames
    shape = None
    if config.refine is not None:
        report("shape model", 0.0)
        sm = simulator_shape_model(config.shape_subjects, config.seed, config.shape_modes,
                                   widening=config.shape_widening)
        # validated as it is stored: float16 fields
        shape = HeadShapeModel(sm.fields.astype(np.float16).astype(np.float32), sm.origin_m,
                               sm.voxel_m)
        report("shape model", 1.0)
    model = HeadPoseModel(forest, config.geometry, config.estimator, shape, config.refine)
    vspec = config.validation_spec()
    figures, _ = evaluate(model, render_frames(vspec),
                          progress=lambda i: report("validation", i / max(vspec.n_frames, 1)))
    training = {
        "command": command,
        "seed": config.seed,
        "config": _jsonable(asdict(config)),
        "validation": {"seed": vspec.seed, "n_frames": vspec.n_frames,
                       "n_subjects": vspec.n_subjects, "empty_fraction": vspec.empty_fraction,
                       "ranges": asdict(vspec.ranges), "figures": figures.to_dict()},
        "n_patches": tp.n, "n_head_patches": int(tp.is_head.sum()),
        "n_training_frames": int(tp.info["n_frames"]),
        "n_nodes": forest.n_nodes,
        "seconds": {"frames": round(t_frames, 1), "forest": round(t_forest, 1),
                    "total": round(time.perf_counter() - t0, 1)},
        "shape_model": (None if shape is None else
                        f"PCA of {config.shape_subjects} simulator subjects (seed "
                        f"{config.seed}{'' if config.shape_widening is None else ', widened'}), "
                        f"{shape.n_modes} modes"),
    }
    return HeadPoseModel(forest, config.geometry, config.estimator, shape, config.refine,
                         training)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x
