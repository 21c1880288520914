"""Brute-force dense reference of :func:`recon.rasterizer.rasterize`, for tests only.

Every pixel against every Gaussian (memory ``H * W * N``), Gaussians sorted front to back once,
transmittance by ``cumprod``. The projection is written independently of the fast path (full
matrices, quaternion rotation by Hamilton products, ``torch.linalg.inv`` for the conic) so that
the two agreeing means something; only the conventions (alpha clamp and cut-off, the Jacobian's
field-of-view clamp, the footprint definition of ``radii``) are shared on purpose.

Same signature and output as :func:`recon.rasterizer.rasterize`.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from recon.projection import fov_limits
from recon.rasterizer import ALPHA_MAX, ALPHA_MIN, RenderOutput

__all__ = ["rasterize_reference"]


def _hamilton(p: Tensor, q: Tensor) -> Tensor:
    """[..., 4] x [..., 4] -> [..., 4] quaternion product (w, x, y, z)."""
    pw, px, py, pz = p.unbind(-1)
    qw, qx, qy, qz = q.unbind(-1)
    return torch.stack([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ], dim=-1)


def _rotmat(quats: Tensor) -> Tensor:
    """[N, 4] -> [N, 3, 3]: column k is q e_k q^-1 for the normalised q."""
    q = quats / torch.linalg.vector_norm(quats, dim=-1, keepdim=True)
    qc = q * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=q.dtype, device=q.device)
    cols = []
    for k in range(3):
        e = torch.zeros(4, dtype=q.dtype, device=q.device)
        e[k + 1] = 1.0
        cols.append(_hamilton(_hamilton(q, e.expand_as(q)), qc)[:, 1:])
    return torch.stack(cols, dim=-1)


def _project(pc: Tensor, zs: Tensor, quats: Tensor, scales: Tensor, Rv: Tensor, K: Tensor, width: int, height: int,
             eps2d: float) -> tuple[Tensor, Tensor, Tensor]:
    """EWA splatting: 2D covariance ``J Rv Sigma Rv^T J^T + eps2d I`` [N, 2, 2], its inverse (the conic)
    and the projected centres [N, 2] in pixels, from camera-frame centres ``pc`` [N, 3] and depths ``zs`` [N]."""
    dt, dev = pc.dtype, pc.device
    R = _rotmat(quats)
    S = torch.diag_embed(scales)
    Sigma = R @ S @ S.transpose(-1, -2) @ R.transpose(-1, -2)
    Sigma_cam = Rv @ Sigma @ Rv.T
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    xlo, xhi, ylo, yhi = fov_limits(K, width, height)
    xz = (pc[:, 0] / zs).clamp(xlo, xhi)
    yz = (pc[:, 1] / zs).clamp(ylo, yhi)
    zero = torch.zeros_like(zs)
    J = torch.stack([
        torch.stack([fx / zs, zero, -fx * xz / zs], dim=-1),
        torch.stack([zero, fy / zs, -fy * yz / zs], dim=-1),
    ], dim=-2)  # [N, 2, 3]
    cov2d = J @ Sigma_cam @ J.transpose(-1, -2) + eps2d * torch.eye(2, dtype=dt, device=dev)
    conic = torch.linalg.inv(cov2d)  # [N, 2, 2]
    uv = torch.stack([fx * pc[:, 0] / zs + cx, fy * pc[:, 1] / zs + cy], dim=-1)  # [N, 2]
    return cov2d, conic, uv


def _radii(cov2d: Tensor, uv: Tensor, opacities: Tensor, valid: Tensor, width: int, height: int) -> Tensor:
    """Footprint radii [N] (int32 pixels) by the fast path's definition: the half extent of the box where
    alpha >= 1/255; 0 for a Gaussian behind the camera, transparent or off the image."""
    r2 = 2.0 * torch.log((opacities * 255.0).clamp(min=1e-30))
    ex = torch.sqrt(r2.clamp(min=0) * cov2d[:, 0, 0]) * (1.0 + 1e-5) + 1e-6
    ey = torch.sqrt(r2.clamp(min=0) * cov2d[:, 1, 1]) * (1.0 + 1e-5) + 1e-6
    u, v = uv.unbind(-1)

    def overlaps(c: Tensor, e: Tensor, size: int) -> Tensor:
        first = torch.ceil(c - e - 0.5).clamp(min=0)
        last = torch.floor(c + e - 0.5).clamp(max=size - 1)
        return last >= first

    inside = overlaps(u, ex, width) & overlaps(v, ey, height)
    vis = valid & (opacities > ALPHA_MIN) & (r2 > 0) & inside
    return torch.where(vis, torch.ceil(torch.maximum(ex, ey)), torch.zeros_like(ex)).to(torch.int32).detach()


def rasterize_reference(
    means: Tensor,  # [N, 3]
    quats: Tensor,  # [N, 4]
    scales: Tensor,  # [N, 3]
    opacities: Tensor,  # [N]
    features: Tensor,  # [N, D]
    viewmat: Tensor,  # [4, 4]
    K: Tensor,  # [3, 3]
    width: int,
    height: int,
    near: float = 0.01,
    eps2d: float = 0.3,
    min_transmittance: float = 1e-4,
    median_depth: bool = True,
) -> RenderOutput:
    """Dense reference; see :func:`recon.rasterizer.rasterize` for the arguments and outputs."""
    dt, dev = means.dtype, means.device
    viewmat, K = viewmat.to(dt), K.to(dt)
    n = means.shape[0]
    Rv, tv = viewmat[:3, :3], viewmat[:3, 3]
    pc = torch.einsum("ij,nj->ni", Rv, means) + tv
    z = pc[:, 2]
    valid = z >= near
    zs = torch.where(valid, z, torch.ones_like(z))

    cov2d, conic, uv = _project(pc, zs, quats, scales, Rv, K, width, height, eps2d)

    # Every pixel centre against every Gaussian.
    jj, ii = torch.meshgrid(torch.arange(width, dtype=dt, device=dev), torch.arange(height, dtype=dt, device=dev),
                            indexing="xy")
    pix = torch.stack([jj + 0.5, ii + 0.5], dim=-1).reshape(-1, 1, 2)  # [HW, 1, 2]
    dlt = pix - uv[None]  # [HW, N, 2]
    maha = torch.einsum("pni,nij,pnj->pn", dlt, conic, dlt)
    alpha = torch.minimum(opacities[None] * torch.exp(-0.5 * maha), torch.tensor(ALPHA_MAX, dtype=dt, device=dev))
    alpha = torch.where((alpha >= ALPHA_MIN) & valid[None], alpha, torch.zeros_like(alpha))

    order = torch.argsort(torch.where(valid, z, torch.full_like(z, math.inf)), stable=True)
    a = alpha[:, order]
    T = torch.cumprod(torch.cat([torch.ones_like(a[:, :1]), 1.0 - a[:, :-1]], dim=1), dim=1)
    w = T * a
    if min_transmittance > 0:
        w = torch.where(T >= min_transmittance, w, torch.zeros_like(w))
    feats = (w @ features[order].to(dt)).reshape(height, width, -1)
    depth = (w @ z[order]).reshape(height, width)
    acc = w.sum(1).reshape(height, width)

    med = None
    if median_depth:
        crossed = (T * (1.0 - a)) <= 0.5  # [HW, N]
        has = crossed.any(1)
        first = torch.argmax(crossed.to(torch.int8), dim=1)
        zm = z[order][first]
        med = torch.where(has, zm, torch.zeros_like(zm)).reshape(height, width)

    radii = _radii(cov2d, uv, opacities, valid, width, height)
    return RenderOutput(features=feats, depth=depth, alpha=acc, median_depth=med, radii=radii, means2d=uv,
                        num_pairs=int((w > 0).sum()))
