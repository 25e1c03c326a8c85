"""Test-time settings of the head-pose estimator, stored in the model file.

Kept apart from :mod:`.estimate` so that the model file (:mod:`.modelio`) holds them without
importing the estimator (which imports the model's type).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class EstimatorParams:
    """Test-time settings of :func:`~headadapt_cli.headpose.estimate.estimate_frame` (its
    module docstring says what each does)."""

    coarse_stride: int = 5
    coarse_trees: int = 2
    fine_trees: int = 10
    coarse_p: float = 0.6
    coarse_convex_mm: float = 12.0
    fine_stride_m: float = 0.01
    roi_m: float = 0.16
    vote_p: float = 0.9
    max_var_offset_m2: float = 0.0015
    max_var_rot_rad2: float = 0.03
    ms_radius_m: float = 0.03
    min_votes: int = 600
    session_min_votes: int = 300
    min_rot_votes: int = 50
    refine_radius_m: float = 0.13
    refine_max_rms_m: float = 0.003
    refine_max_cost: float = 0.12
    refine_cost_per_vote: float = 1e-4
    max_see_through: float = 0.12
    see_through_m: float = 0.05
    min_vote_support: float = 0.08
    max_shape_norm: float = 7.5
    max_planar_fraction: float = 0.75
    max_sphere_fraction: float = 0.85
    max_quadric_fraction: float = 0.85
    shape_tolerance_m: float = 0.003
    shape_tolerance_per_m2: float = 0.0015
    max_support_votes: int = 400
    refine_max_step_m: float = 0.05
    max_neck_gap: float = 0.5
    neck_gap_m: float = 0.15
    min_body_support: float = 0.3
    body_margin_m: float = 0.1

    def to_dict(self) -> dict:
        return asdict(self)
