"""Task metrics: geometry with a known answer, pass and fail."""

import numpy as np
from scipy.spatial.transform import Rotation

from headadapt_cli.geometry import pose_mul
from headadapt_cli.taskmetrics import HAND_CAMERA, task_metrics, task_samples
from headadapt_cli.tasks import TASKS, task_params

HEAD = np.array([[1.0, 0.3, 0.4, *Rotation.from_euler("z", 180, degrees=True).as_quat()]])


def tool_facing_head(params, distance, tilt_deg=0.0, lateral=0.0):
    """A tool pose whose task point is ``distance`` in front of the head's task point, its z
    axis pointing back at the head (optionally tilted and shifted sideways)."""
    R_head = Rotation.from_quat(HEAD[0, 3:])
    target = HEAD[0, :3] + R_head.apply(np.asarray(params.task_point_head_m) +
                                        [distance, lateral, 0.0])
    # tool z = −x_head; tool x = z_head
    R = R_head * Rotation.from_matrix(np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0.0]]).T).inv()
    R = R * Rotation.from_euler("x", tilt_deg, degrees=True)
    p = target - R.apply(params.task_point_ee_m)
    return np.concatenate([p, R.as_quat()])[None]


def run(task, tool):
    p = task_params(task)
    cam = pose_mul(tool, np.array([*p.task_point_ee_m, 0, 0, 0, 1.0]))
    samples = task_samples(TASKS[task].metric, HEAD, tool, cam, p)
    return task_metrics(task, samples, np.array([True]), truth=True)


def test_book_at_reading_distance_passes_and_tilted_book_fails():
    p = task_params("book")
    m = run("book", tool_facing_head(p, 0.35))
    assert m["pass"] and abs(m["eyes_to_book_m"]["mean"] - 0.35) < 1e-9
    assert m["book_gaze_angle_deg"]["max"] < 1e-6
    tilted = run("book", tool_facing_head(p, 0.35, tilt_deg=15))
    assert not tilted["pass"] and abs(tilted["book_gaze_angle_deg"]["max"] - 15) < 1e-6
    assert not run("book", tool_facing_head(p, 0.45))["pass"]


def test_video_face_offset_in_pixels():
    p = task_params("video")
    centred = run("video", tool_facing_head(p, 0.5))
    assert centred["pass"] and centred["face_offset_px"]["max"] < 1e-6
    # 5 cm sideways at 0.5 m: 405 px * 0.05 / 0.5 = 40.5 px = 6.3 % of 640
    off = run("video", tool_facing_head(p, 0.5, lateral=0.05))
    assert not off["pass"]
    np.testing.assert_allclose(off["face_offset_px"]["max"], HAND_CAMERA.fx * 0.1, rtol=1e-6)


def test_bottle_distance():
    p = task_params("bottle")
    assert run("bottle", tool_facing_head(p, 0.015))["pass"]
    assert not run("bottle", tool_facing_head(p, 0.03))["pass"]


def test_targets_are_numbers_once_and_read_as_before():
    """Each figure's target is one pair of numbers; the summary's text derives from it."""
    texts = {f.key: f.target_text for spec in TASKS.values() if spec.metric
             for f in spec.metric.figures if f.in_summary}
    assert texts == {"face_offset_pct_width": "<= 5", "face_offset_px": "<= 32",
                     "eyes_to_book_m": "0.35 ± 0.05", "book_gaze_angle_deg": "<= 10",
                     "bottle_to_mouth_m": "<= 0.02"}
    assert [n for n, s in TASKS.items() if s.needs_hand_camera] == ["video"]
    assert TASKS["generic"].metric is None and TASKS["generic"].sim_distance_m is None
