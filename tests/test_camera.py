"""The camera convention: OpenGL files, OpenCV inside, pixel centres at +0.5."""

import numpy as np
import pytest

from twin.camera import Camera, look_at, opencv_from_opengl, opengl_from_opencv


def test_opengl_opencv_round_trip_and_meaning():
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    gl = np.eye(4)
    gl[:3, :3] = Rotation.random(random_state=1).as_matrix()
    gl[:3, 3] = rng.normal(size=3)
    cv = opencv_from_opengl(gl)
    np.testing.assert_allclose(opengl_from_opencv(cv), gl, atol=1e-12)
    # OpenGL looks down -Z with +Y up; OpenCV looks down +Z with +Y down.
    np.testing.assert_allclose(cv[:3, 2], -gl[:3, 2])
    np.testing.assert_allclose(cv[:3, 1], -gl[:3, 1])
    np.testing.assert_allclose(cv[:3, 0], gl[:3, 0])


def test_look_at_points_the_optical_axis_at_the_target():
    c2w = look_at(np.array([2.0, 0.0, 0.0]), np.zeros(3))
    np.testing.assert_allclose(c2w[:3, 2], [-1, 0, 0], atol=1e-12)  # +Z forward
    assert c2w[2, 1] < 0  # image +Y (down) points to world -Z
    np.testing.assert_allclose(c2w[:3, :3].T @ c2w[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(c2w[:3, :3]) == pytest.approx(1.0)


def test_project_backproject_round_trip():
    rng = np.random.default_rng(2)
    cam = Camera.from_fov(0.8, 0.7, 64, 48, look_at(np.array([1.0, -2.0, 1.5]), np.zeros(3)))
    depth = rng.uniform(1.0, 3.0, size=(48, 64)).astype(np.float32)
    pts, pix = cam.backproject(depth)
    uv, z = cam.project(pts)
    np.testing.assert_allclose(z, depth[pix[:, 0], pix[:, 1]], rtol=1e-5)
    np.testing.assert_allclose(uv[:, 0], pix[:, 1] + 0.5, atol=1e-4)
    np.testing.assert_allclose(uv[:, 1], pix[:, 0] + 0.5, atol=1e-4)


def test_centre_pixel_ray_is_the_optical_axis():
    cam = Camera.from_fov(0.8, 0.8, 64, 64, look_at(np.array([0.0, -3.0, 0.0]), np.zeros(3)))
    o, d = cam.pixel_rays()
    # The principal point (32, 32) lies between pixels 31 and 32: their mean ray is the axis.
    mean = d[31:33, 31:33].reshape(-1, 3).mean(0)
    np.testing.assert_allclose(mean / np.linalg.norm(mean), [0, 1, 0], atol=1e-9)
