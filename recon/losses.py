"""The paper's losses (section 3.4): RGB-D (L1 + D-SSIM + depth L1), part cross-entropy, KNN sparsity, trajectory."""

from __future__ import annotations

import torch
import torch.nn.functional as F


_BANDS: dict[tuple, torch.Tensor] = {}


def _band(n: int, window: int, device) -> torch.Tensor:
    """[n, n] banded matrix applying a 1-D Gaussian (sigma 1.5) with zero padding: blur = M @ x."""
    key = (n, window, str(device))
    if key not in _BANDS:
        x = torch.arange(window, dtype=torch.float32) - (window - 1) / 2
        g = torch.exp(-(x ** 2) / (2 * 1.5 ** 2))
        g = g / g.sum()
        M = torch.zeros(n, n)
        i = torch.arange(n)
        for k in range(window):
            j = i + k - window // 2
            ok = (j >= 0) & (j < n)
            M[i[ok], j[ok]] = g[k]
        _BANDS[key] = M.to(device)
    return _BANDS[key]


def _blur(x: torch.Tensor, window: int) -> torch.Tensor:
    """Separable Gaussian blur of [C, H, W] as two banded matrix products (far faster than conv2d on a CPU)."""
    H, W = x.shape[-2:]
    return _band(H, window, x.device) @ x @ _band(W, window, x.device).T


def ssim(a: torch.Tensor, b: torch.Tensor, window: int = 11) -> torch.Tensor:
    """Mean SSIM of two [H, W, C] images in [0, 1] (Gaussian window, sigma 1.5, as 3DGS)."""
    x = a.permute(2, 0, 1)
    y = b.permute(2, 0, 1)
    n = x.shape[0]
    stats = _blur(torch.cat([x, y, x * x, y * y, x * y]), window)
    mu_x, mu_y, exx, eyy, exy = stats.split(n)
    sxx, syy, sxy = exx - mu_x ** 2, eyy - mu_y ** 2, exy - mu_x * mu_y
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    s = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x ** 2 + mu_y ** 2 + c1) * (sxx + syy + c2))
    return s.mean()


def rgbd_loss(rgb: torch.Tensor, depth: torch.Tensor, gt_rgb: torch.Tensor, gt_depth: torch.Tensor,
              gt_mask: torch.Tensor, lambda_ssim: float, lambda_depth: float, window: int = 11) -> dict[str, torch.Tensor]:
    """L_RGB-D = (1 - l_ssim) L1 + l_ssim (1 - SSIM) + l_d L1(depth) (eq. 8).

    Args:
        rgb: [H,W,3] rendered colour on a black background; gt_rgb the same for the capture.
        depth: [H,W] alpha-blended rendered depth (background 0); gt_depth [H,W] metres, 0 = none.
        gt_mask: [H,W] bool object mask. Depth is compared where the capture has depth, and on the
            background (target 0), so that no Gaussian floats where the capture saw nothing.
    """
    l1 = (rgb - gt_rgb).abs().mean()
    d_ssim = 1.0 - ssim(rgb, gt_rgb, window)
    valid = (gt_depth > 0) | ~gt_mask
    ld = (depth - gt_depth).abs()[valid].mean() if valid.any() else depth.sum() * 0
    total = (1 - lambda_ssim) * l1 + lambda_ssim * d_ssim + lambda_depth * ld
    return {"rgbd": total, "l1": l1, "dssim": d_ssim, "depth": ld}


def part_cross_entropy(weights: torch.Tensor, alpha: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of rendered part weights against the part masks (eq. 9).

    Args:
        weights: [H,W,P] composited weights ``sum_i T_i a_i w_i`` (they sum to ``alpha``).
        alpha: [H,W] composited opacity.
        labels: [H,W] int64 part ids, -1 where there is no label.
    """
    m = labels >= 0
    if not m.any():
        return weights.sum() * 0
    p = weights[m] / (alpha[m, None] + 1e-6)
    return F.nll_loss(torch.log(p.clamp_min(1e-6)), labels[m])


def knn_sparsity(weights: torch.Tensor, knn: torch.Tensor, sample: torch.Tensor | None = None) -> torch.Tensor:
    """L_sparsity = sum_i sum_{j in KNN(i)} ||w_i - w_j|| (eq. 4), averaged over the Gaussians used.

    Args:
        weights: [N,P] soft part weights; knn: [N,K] neighbour indices; sample: [S] Gaussians to use.
    """
    idx = torch.arange(len(weights), device=weights.device) if sample is None else sample
    # index_select, not indexing: its gradient is an index_add, not a (slower) accumulating index_put
    wi = weights.index_select(0, idx)
    wj = weights.index_select(0, knn.index_select(0, idx).reshape(-1)).reshape(len(idx), knn.shape[1], -1)
    return (wj - wi[:, None]).norm(dim=-1).sum(-1).mean()


def trajectory_loss(R: torch.Tensor, T: torch.Tensor, part: torch.Tensor, p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """L_traj = mean ||R_j p + T_j - q|| over 3D correspondences (eq. 6), j the part at p.

    Args:
        R: [P,3,3], T: [P,3] motion bases (canonical -> other state); part: [M] part id at each p;
        p: [M,3] canonical-state points; q: [M,3] the matched other-state points.
    """
    if len(p) == 0:
        return R.sum() * 0
    moved = torch.einsum("mij,mj->mi", R[part], p) + T[part]
    return (moved - q).norm(dim=-1).mean()
