"""Simulator: a parametric person, a Kinect v1 depth/RGB renderer, and simulated sessions.

The rendering API (:mod:`.kinect`, :mod:`.person`, :mod:`.render`) is re-exported here.
"""

from headadapt_cli.sim.kinect import (
    KinectNoise,
    depth_to_mm,
    kinect_axial_sigma_m,
    kinect_depth_camera,
    kinect_lateral_sigma_px,
    kinect_rgb_camera,
    mm_to_depth,
    quantize_depth,
)
from headadapt_cli.sim.person import (
    LABEL_BODY,
    LABEL_HEAD,
    LABEL_NONE,
    LABEL_OCCLUDER,
    LABEL_SCENE,
    Chair,
    Occluder,
    Scene,
    SubjectShape,
    random_occluder,
    subject_shapes,
)
from headadapt_cli.sim.render import RenderedFrame, render_depth, render_rgb

__all__ = [
    "KinectNoise", "depth_to_mm", "kinect_axial_sigma_m", "kinect_depth_camera",
    "kinect_lateral_sigma_px", "kinect_rgb_camera", "mm_to_depth", "quantize_depth",
    "LABEL_BODY", "LABEL_HEAD", "LABEL_NONE", "LABEL_OCCLUDER", "LABEL_SCENE",
    "Chair", "Occluder", "Scene", "SubjectShape", "random_occluder", "subject_shapes",
    "RenderedFrame", "render_depth", "render_rgb",
]
