"""Per-view camera pose corrections learned with the Gaussians: gradients of the rendering to the camera.

A view's correction is a camera-side twist ``xi`` (6,) = (rotation vector (rad), translation (m)),
both in the camera's own frame: the corrected camera-to-world is ``c2w @ exp(xi)``. The rasterizer
takes a fixed ``viewmat``; rendering the Gaussians moved by ``c2w @ exp(xi)^-1 @ w2c`` through the
given camera is the same image as rendering them through the corrected camera, and autograd
carries the gradient through that rigid move to ``xi`` (``tests/test_camera_pose.py`` checks it
against the reference rasterizer's own gradient of a corrected ``viewmat``, and by gradcheck).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from recon.gaussians import quat_multiply, quat_to_rotmat, rotmat_to_quat


def axis_angle_quat(w: torch.Tensor) -> torch.Tensor:
    """[..., 3] rotation vectors (rad) -> [..., 4] unit (w, x, y, z) quaternions, smooth at zero."""
    theta2 = (w * w).sum(-1, keepdim=True)
    theta = torch.sqrt(theta2 + 1e-24)
    half = 0.5 * torch.sinc(theta / (2 * math.pi))  # sin(theta/2)/theta
    return torch.cat([torch.cos(theta / 2), half * w], -1)


def twist_matrix(xi: torch.Tensor) -> torch.Tensor:
    """(6,) twist -> (4,4) rigid transform: rotation exp(xi[:3]), then translation xi[3:]."""
    T = torch.eye(4, dtype=xi.dtype, device=xi.device)
    T[:3, :3] = quat_to_rotmat(axis_angle_quat(xi[:3]))
    T[:3, 3] = xi[3:]
    return T


def corrected_viewmat(viewmat: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
    """(4,4) world-to-camera of the corrected camera ``c2w @ exp(xi)``: ``exp(xi)^-1 @ viewmat``."""
    D = twist_matrix(xi)
    Rt = D[:3, :3].T
    inv = torch.eye(4, dtype=xi.dtype, device=xi.device)
    inv[:3, :3] = Rt
    inv[:3, 3] = -Rt @ D[:3, 3]
    return inv @ viewmat


def camera_move(viewmat: torch.Tensor, xi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The rigid move of the Gaussians that stands for the corrected camera ``c2w @ exp(xi)`` seen
    through the given ``viewmat`` (4,4): ``c2w @ exp(xi)^-1 @ w2c`` as a (4,4) matrix and the (4,)
    quaternion of its rotation. Differentiable in ``xi``."""
    V = viewmat.detach()
    A = torch.linalg.inv(V) @ corrected_viewmat(V, xi)
    q_v = torch.as_tensor(rotmat_to_quat(V[:3, :3].cpu().numpy().astype(np.float64)), dtype=xi.dtype,
                          device=xi.device)
    q_v_inv = q_v * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=xi.dtype, device=xi.device)
    return A, quat_multiply(q_v_inv, quat_multiply(axis_angle_quat(-xi[:3]), q_v))


def move_gaussians(means: torch.Tensor, quats: torch.Tensor, A: torch.Tensor,
                   q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Means [N,3] and quaternions [N,4] after the rigid move ``A`` (4,4) whose rotation is ``q`` (4,)."""
    return means @ A[:3, :3].T + A[:3, 3], quat_multiply(q.expand_as(quats), quats)


def gaussians_for_corrected_camera(means: torch.Tensor, quats: torch.Tensor, viewmat: torch.Tensor,
                                   xi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Means [N,3] and quaternions [N,4] moved so that the given ``viewmat`` (4,4) sees them as the
    corrected camera (``c2w @ exp(xi)``) sees the originals. Differentiable in all inputs but ``viewmat``."""
    return move_gaussians(means, quats, *camera_move(viewmat, xi))


def world_correction(c2w: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """(4,4) world-side form ``C`` of a camera-side twist: ``C @ c2w == c2w @ exp(xi)``."""
    D = twist_matrix(torch.as_tensor(np.asarray(xi, np.float64))).numpy()
    return c2w @ D @ np.linalg.inv(c2w)


def remove_world_mean(xis: np.ndarray, c2w: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(V,6) camera-side twists less their common world motion (to first order): the mean rotation
    about ``centre`` and mean displacement of it, which would move the whole frame (the gauge)."""
    R, p = c2w[:, :3, :3], c2w[:, :3, 3]
    w_world = np.einsum("vij,vj->vi", R, xis[:, :3])
    d_world = np.cross(w_world, centre - p) + np.einsum("vij,vj->vi", R, xis[:, 3:])
    w_bar, d_bar = w_world.mean(0), d_world.mean(0)
    out = xis.copy()
    out[:, :3] -= np.einsum("vji,j->vi", R, w_bar)
    out[:, 3:] -= np.einsum("vji,vj->vi", R, d_bar - np.cross(w_bar, centre - p))
    return out
