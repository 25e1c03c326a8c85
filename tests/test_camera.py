"""The shared pinhole camera: camera matrices, image size, projection."""

import numpy as np
import pytest

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.errors import InputError
from headadapt_cli.taskmetrics import HAND_CAMERA


def test_camera_matrix_is_checked():
    assert PinholeCamera.from_K([[575, 0, 320], [0, 575, 240], [0, 0, 1]]).fy == 575
    with pytest.raises(InputError, match="9 values"):
        PinholeCamera.from_K([1, 2, 3])
    with pytest.raises(InputError, match="focal"):
        PinholeCamera.from_K(np.zeros(9))


def test_camera_matrix_round_trips_and_keeps_the_image_size():
    cam = PinholeCamera.from_K(HAND_CAMERA.K.ravel(), 640, 400)
    assert cam == HAND_CAMERA
    assert cam.size_px() == (640, 400)
    np.testing.assert_allclose(cam.K, [[405, 0, 320], [0, 405, 200], [0, 0, 1]])


def test_a_bare_camera_matrix_has_no_rays():
    bare = PinholeCamera(405.0, 405.0, 320.0, 200.0)
    with pytest.raises(ValueError, match="no image size"):
        bare.rays()
    # projection needs no image size; behind the camera is NaN
    uv = bare.project([[0.1, -0.05, 0.5], [0.0, 0.0, -1.0]])
    np.testing.assert_allclose(uv[0], [320 + 405 * 0.2, 200 - 405 * 0.1])
    assert np.isnan(uv[1]).all()
    np.testing.assert_allclose(bare.backproject(uv[:1], [0.5]), [[0.1, -0.05, 0.5]], atol=1e-12)


def test_rays_hit_their_pixel_centres():
    cam = PinholeCamera(100.0, 90.0, 15.5, 11.5, 32, 24)
    rays = cam.rays()
    assert rays.shape == (24, 32, 3) and rays.dtype == np.float32
    v, u = np.mgrid[0:24, 0:32]
    np.testing.assert_allclose(cam.project(rays.reshape(-1, 3) * 2.0),
                               np.stack([u.ravel(), v.ravel()], -1), atol=1e-4)
