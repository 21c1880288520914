"""Pinhole cameras in one convention, and conversions at the file boundary.

Inside twin every camera-to-world matrix ``c2w`` is in the **OpenCV** convention: the camera looks
down +Z, +X is right, +Y is down. Pixel ``(row i, column j)`` has its centre at image coordinates
``(u, v) = (j + 0.5, i + 0.5)``; the principal point of a capture is the image centre ``(W/2, H/2)``.
Capture files (Blender / NeRF / ArtGS) store OpenGL camera-to-world matrices (looking down -Z, +Y
up); :func:`opencv_from_opengl` is the only place that converts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def opencv_from_opengl(c2w_gl: np.ndarray) -> np.ndarray:
    """(4,4) OpenGL camera-to-world -> OpenCV camera-to-world (negate the camera's Y and Z columns)."""
    return np.asarray(c2w_gl, dtype=np.float64) @ _GL_TO_CV


def opengl_from_opencv(c2w_cv: np.ndarray) -> np.ndarray:
    """Inverse of :func:`opencv_from_opengl` (the same matrix: it is its own inverse)."""
    return np.asarray(c2w_cv, dtype=np.float64) @ _GL_TO_CV


@dataclass
class Camera:
    """A pinhole camera.

    Attributes:
        K: (3,3) intrinsics in pixels.
        c2w: (4,4) camera-to-world, OpenCV convention, metres.
        width, height: image size in pixels.
    """

    K: np.ndarray
    c2w: np.ndarray
    width: int
    height: int

    @classmethod
    def from_fov(cls, angle_x: float, angle_y: float | None, width: int, height: int, c2w: np.ndarray) -> "Camera":
        """From full fields of view in radians (Blender's ``camera_angle_x/y``), centred principal point."""
        fx = width / (2.0 * np.tan(angle_x / 2.0))
        fy = fx if angle_y is None else height / (2.0 * np.tan(angle_y / 2.0))
        K = np.array([[fx, 0.0, width / 2.0], [0.0, fy, height / 2.0], [0.0, 0.0, 1.0]])
        return cls(K=K, c2w=np.asarray(c2w, dtype=np.float64), width=int(width), height=int(height))

    @property
    def w2c(self) -> np.ndarray:
        R, t = self.c2w[:3, :3], self.c2w[:3, 3]
        out = np.eye(4)
        out[:3, :3] = R.T
        out[:3, 3] = -R.T @ t
        return out

    @property
    def center(self) -> np.ndarray:
        return self.c2w[:3, 3].copy()

    @property
    def angle_x(self) -> float:
        return float(2.0 * np.arctan(self.width / (2.0 * self.K[0, 0])))

    @property
    def angle_y(self) -> float:
        return float(2.0 * np.arctan(self.height / (2.0 * self.K[1, 1])))

    def pixel_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """World-frame rays through every pixel centre.

        Returns:
            origins (H,W,3) and directions (H,W,3) scaled so that a ray point ``o + z * d`` has
            camera z-depth ``z`` (the direction's camera-frame z component is 1).
        """
        jj, ii = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        x = (jj - self.K[0, 2]) / self.K[0, 0]
        y = (ii - self.K[1, 2]) / self.K[1, 1]
        d_cam = np.stack([x, y, np.ones_like(x)], axis=-1)
        d_world = d_cam @ self.c2w[:3, :3].T
        origins = np.broadcast_to(self.c2w[:3, 3], d_world.shape).copy()
        return origins, d_world

    def backproject(self, depth: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World points (N,3) of the pixels with depth > 0 (and ``mask``), and their (N,2) (row, col)."""
        valid = depth > 0
        if mask is not None:
            valid &= mask
        ii, jj = np.nonzero(valid)
        z = depth[ii, jj].astype(np.float64)
        x = (jj + 0.5 - self.K[0, 2]) / self.K[0, 0] * z
        y = (ii + 0.5 - self.K[1, 2]) / self.K[1, 1] * z
        pts_cam = np.stack([x, y, z], axis=-1)
        pts = pts_cam @ self.c2w[:3, :3].T + self.c2w[:3, 3]
        return pts, np.stack([ii, jj], axis=-1)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project (N,3) world points: (N,2) image coordinates (u = column + 0.5 convention) and (N,) z-depth."""
        w2c = self.w2c
        pc = np.asarray(points, dtype=np.float64) @ w2c[:3, :3].T + w2c[:3, 3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.K[0, 0] * pc[:, 0] / z + self.K[0, 2]
            v = self.K[1, 1] * pc[:, 1] / z + self.K[1, 2]
        return np.stack([u, v], axis=-1), z

    def moved(self, C: np.ndarray) -> "Camera":
        """The same camera moved by the world-side rigid transform ``C`` (4,4): ``c2w <- C @ c2w``."""
        return Camera(K=self.K.copy(), c2w=np.asarray(C) @ self.c2w, width=self.width, height=self.height)

    def scaled(self, factor: float) -> "Camera":
        """The same camera for an image resized by ``factor`` (e.g. 0.5 halves width and height)."""
        w, h = int(round(self.width * factor)), int(round(self.height * factor))
        K = self.K.copy()
        K[0] *= w / self.width
        K[1] *= h / self.height
        return Camera(K=K, c2w=self.c2w.copy(), width=w, height=h)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """(4,4) OpenCV camera-to-world of a camera at ``eye`` looking at ``target`` with world ``up`` above."""
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:  # looking straight along up: pick any right vector
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c2w = np.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = x, y, z, eye
    return c2w
