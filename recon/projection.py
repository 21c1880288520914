"""The per-Gaussian half of :mod:`recon.rasterizer`: input checks and the EWA projection of 3D
Gaussians into a pinhole camera (autograd throughout).

Shapes: N Gaussians.
"""

from __future__ import annotations

import torch
from torch import Tensor

#: The perspective Jacobian is evaluated with x/z, y/z clamped to the image's field of view
#: widened by this fraction of the half field of view on each side (gsplat: 1.3x the FoV).
FOV_CLAMP = 0.3


def check_inputs(means, quats, scales, opacities, features, viewmat, K, width, height) -> None:
    """Raise ``ValueError`` with a message saying how to fix the call."""
    if not (isinstance(width, int) and isinstance(height, int) and width > 0 and height > 0):
        raise ValueError(f"width and height must be positive ints, got width={width!r} height={height!r}")
    if means.ndim != 2 or means.shape[1] != 3:
        raise ValueError(f"means must be [N, 3], got {tuple(means.shape)}")
    n = means.shape[0]
    expected = {"quats": (quats, (n, 4)), "scales": (scales, (n, 3)), "opacities": (opacities, (n,))}
    for name, (t, shape) in expected.items():
        if tuple(t.shape) != shape:
            raise ValueError(f"{name} must be {list(shape)} for N={n} Gaussians, got {tuple(t.shape)}")
    if features.ndim != 2 or features.shape[0] != n:
        raise ValueError(f"features must be [N, D] with N={n}, got {tuple(features.shape)}; use [N, 1] for one channel")
    if tuple(viewmat.shape) != (4, 4):
        raise ValueError(f"viewmat must be one [4, 4] world-to-camera matrix, got {tuple(viewmat.shape)}")
    if tuple(K.shape) != (3, 3):
        raise ValueError(f"K must be one [3, 3] intrinsics matrix, got {tuple(K.shape)}")
    dev = means.device
    for name, t in (("quats", quats), ("scales", scales), ("opacities", opacities), ("features", features),
                    ("viewmat", viewmat), ("K", K)):
        if t.device != dev:
            raise ValueError(f"{name} is on {t.device} but means is on {dev}: move all inputs to one device")
    if not means.is_floating_point():
        raise ValueError(f"means must be floating point, got {means.dtype}")


def _quat_to_rotmat(quats: Tensor) -> Tensor:
    """[N, 4] (w, x, y, z), any norm -> [N, 3, 3] rotation matrices."""
    q = quats / quats.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    rows = [
        1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
        2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
        2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
    ]
    return torch.stack(rows, dim=-1).reshape(-1, 3, 3)


def fov_limits(K: Tensor, width: int, height: int) -> tuple[float, float, float, float]:
    """Clamp range ``(x_lo, x_hi, y_lo, y_hi)`` of x/z and y/z for the perspective Jacobian.

    The image's own field of view, widened on each side by ``FOV_CLAMP`` times the half field of
    view (1.3x the field of view for a centred principal point, like gsplat).
    """
    fx, fy, cx, cy = (float(v) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
    mx, my = FOV_CLAMP * 0.5 * width / fx, FOV_CLAMP * 0.5 * height / fy
    return -cx / fx - mx, (width - cx) / fx + mx, -cy / fy - my, (height - cy) / fy + my


def project(means, quats, scales, viewmat, K, width, height, near, eps2d):
    """EWA projection of every Gaussian.

    Returns:
        means2d [N, 2] (u, v) pixels, z [N] camera depth, conic [N, 3] (A, B, C) of the inverse
        2D covariance ``[[A, B], [B, C]]``, cov [N, 3] (a, b, c) of the 2D covariance, and
        valid [N] bool (z >= near). Values of invalid Gaussians are finite but meaningless.
    """
    Wv = viewmat[:3, :3]
    pc = means @ Wv.T + viewmat[:3, 3]
    z = pc[:, 2]
    valid = z >= near
    # A safe depth for culled Gaussians keeps their (unused) values and gradients finite.
    rz = 1.0 / torch.where(valid, z, torch.ones_like(z))
    f = torch.stack([K[0, 0], K[1, 1]])
    xy = pc[:, :2] * rz[:, None]  # x/z, y/z
    means2d = xy * f + torch.stack([K[0, 2], K[1, 2]])
    xlo, xhi, ylo, yhi = fov_limits(K, width, height)
    t = torch.stack([xy[:, 0].clamp(xlo, xhi), xy[:, 1].clamp(ylo, yhi)], dim=-1)
    # J W with J = [[fx/z, 0, -fx tx/z], [0, fy/z, -fy ty/z]] (tx, ty: clamped x/z, y/z): [N, 2, 3]
    JW = (f * rz[:, None])[:, :, None] * (Wv[:2] - t[:, :, None] * Wv[2])
    M = _quat_to_rotmat(quats) * scales[:, None, :]  # [N, 3, 3], Sigma = M M^T
    A = torch.bmm(JW, M)  # [N, 2, 3]
    cov = torch.bmm(A, A.transpose(1, 2))  # [N, 2, 2] = J W Sigma W^T J^T
    ca, cb, cc = cov[:, 0, 0] + eps2d, cov[:, 0, 1], cov[:, 1, 1] + eps2d
    rdet = 1.0 / (ca * cc - cb * cb)
    conic = torch.stack([cc * rdet, -cb * rdet, ca * rdet], dim=-1)
    return means2d, z, conic, torch.stack([ca, cb, cc], dim=-1), valid
