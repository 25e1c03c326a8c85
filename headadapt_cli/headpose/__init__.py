"""Head pose from Kinect depth frames with random regression forests (Fanelli et al., 2013).

Modules: :mod:`.features` (range integral images, rectangle tests), :mod:`.forest` (node
arrays, vectorised evaluation), :mod:`.meanshift` (vote clustering), :mod:`.shape` (head shape
model), :mod:`.refine` (fit of the head's points to it), :mod:`.params` (estimator settings),
:mod:`.estimate` (one frame), :mod:`.stream` (a stream of frames), :mod:`.logtrack` (a recorded
log), :mod:`.biwi` (the Biwi database layout), :mod:`.modelio` (the model file). Training only:
:mod:`.train` (growing trees), :mod:`.trainset` / :mod:`.scenes` (training frames rendered by
the simulator), :mod:`.simshape` (the shape model from simulator subjects), :mod:`.training` /
:mod:`.validate` (making and measuring a model); only these import :mod:`headadapt_cli.sim`.
Cameras are :class:`headadapt_cli.camera.PinholeCamera`.

Typical use::

    from headadapt_cli.headpose import estimate_stream
    for sample in estimate_stream(frames):          # (t_ns, frame_id, depth, K) tuples
        if sample.found:
            use(sample.T_cam_head)
"""

from headadapt_cli.headpose.estimate import HeadPoseEstimate, estimate_frame
from headadapt_cli.headpose.modelio import HeadPoseModel, default_model_path, load_model
from headadapt_cli.headpose.params import EstimatorParams
from headadapt_cli.headpose.stream import HeadPoseSample, estimate_stream

__all__ = ["EstimatorParams", "HeadPoseEstimate", "HeadPoseModel", "HeadPoseSample",
           "default_model_path", "estimate_frame", "estimate_stream",
           "load_model"]
