"""A differentiable 3D Gaussian rasterizer in plain PyTorch, built to be fast on a CPU.

Design ("sparse pixel-Gaussian pairs"). The CUDA rasterizers pad per-tile Gaussian lists; on a
CPU, with no warps to hide it, the padding is the whole cost. This renderer instead works on the
exact list of (pixel, Gaussian) pairs whose alpha is at least 1/255:

1. **Projection** (autograd, per Gaussian; :mod:`recon.projection`): EWA splatting
   ``Sigma2d = J W Sigma W^T J^T + eps2d I``, its inverse (the conic), the pixel-space centre
   ``means2d`` and the camera depth ``z``.
2. **Pairs** (no gradients): each visible Gaussian, front to back, is expanded row by row into
   the pixels inside its exact alpha >= 1/255 ellipse ``d^T Sigma2d^-1 d <= 2 ln(255 o)``; a
   *stable* sort on a small (int16/int32) pixel key groups the pairs by pixel and keeps them
   front to back inside each pixel. Alpha exponents come from the row expansion (per-row
   coefficients read in memory order, not the Gaussians' per pair in pixel order); ``log T`` (a
   running sum of ``log(1 - alpha)`` in float64, segmented by pixel) and the weights ``T alpha``
   are computed here once; pairs behind ``T < min_transmittance`` are dropped (early termination)
   and the median-depth Gaussian of every pixel is found.
3. **Compositing** (one autograd node, :class:`_Composite`): the weights form a sparse
   [H*W, M] matrix (M visible Gaussians), so the image is one sparse-dense product with the
   packed per-Gaussian payload (features, depth, 1). Its backward is written by hand: two sparse
   products, a segmented suffix sum for the transmittance and the closed-form derivative of
   alpha w.r.t. the projected Gaussian, reduced per footprint row (three sums over dx), then per
   Gaussian, by two more sparse products. On a CPU
   this replaces the serial ``index_add`` scatters that autograd would use (~10x slower).

The same code runs on CUDA (every tensor is made on the inputs' device); there the sparse products
are replaced by ``index_add``/``index_select``, which GPUs do well. :mod:`recon.rasterizer_reference`
is the dense brute-force version the tests compare against (outputs and gradients).

Shapes: N Gaussians, M visible ones, D feature channels, H x W pixels, P pairs.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import NamedTuple, Optional

import torch
from torch import Tensor

from recon.projection import check_inputs, project

__all__ = ["RenderOutput", "rasterize", "ALPHA_MIN", "ALPHA_MAX"]

#: Pairs with alpha below this are dropped (3DGS).
ALPHA_MIN = 1.0 / 255.0
#: Alpha is clamped to at most this (3DGS), so that ``1 - alpha`` never vanishes.
ALPHA_MAX = 0.99
#: Early termination compacts the pair list when it drops more than this fraction of the pairs,
#: and otherwise only zeroes the dropped pairs' alpha (compaction costs about as much as the
#: backward pass of a third of the pairs).
ET_COMPACT_FRACTION = 1.0 / 3.0


@dataclass
class RenderOutput:
    """What :func:`rasterize` returns.

    Attributes:
        features: [H, W, D] ``sum_i T_i a_i f_i`` (no background added).
        depth: [H, W] ``sum_i T_i a_i z_i``, camera z, *not* divided by ``alpha``.
        alpha: [H, W] ``sum_i T_i a_i`` = 1 - final transmittance.
        median_depth: [H, W] camera z of the first Gaussian (front to back) at which ``1 - T``
            reaches 0.5, 0 where it never does; differentiable w.r.t. that Gaussian's z (a
            gather). ``None`` when ``rasterize(..., median_depth=False)``.
        radii: [N] int32, half extent in pixels of each Gaussian's alpha >= 1/255 footprint
            (``ceil`` of the larger axis), 0 for culled Gaussians (behind ``near``, opacity below
            1/255 or footprint outside the image).
        means2d: [N, 2] pixel-space centres ``(u, v)``. When the inputs require grad it has
            ``retain_grad()`` set, so after ``backward()`` ``means2d.grad`` is the view-space
            positional gradient used by 3DGS densification, in pixel units (multiply column 0 by
            ``W / 2`` and column 1 by ``H / 2`` for the NDC-unit gradient of the 3DGS paper).
        num_pairs: number of (pixel, Gaussian) pairs composited (alpha >= 1/255, in front of the
            early-termination cut).
    """

    features: Tensor
    depth: Tensor
    alpha: Tensor
    median_depth: Optional[Tensor]
    radii: Tensor
    means2d: Tensor
    num_pairs: int = 0


def _pixel_key_dtype(n_pixels: int) -> torch.dtype:
    # Sorting a small key is several times faster than sorting int64.
    return torch.int16 if n_pixels <= 32767 else torch.int32


def _pack_geometry(means2d: Tensor, conic: Tensor, opacities: Tensor) -> Tensor:
    """[N, 6] (u, v, -A/2, -B, -C/2, log o): what :func:`_pair_alpha` reads per Gaussian.

    ``[[A, B], [B, C]]`` is the conic (inverse 2D covariance), so that the exponent of a pair is
    ``(-A/2 dx + -B dy) dx + -C/2 dy^2 + log o``.
    """
    log_o = torch.log(opacities.clamp(min=1e-30))[:, None]
    return torch.cat([means2d, conic * conic.new_tensor([-0.5, -1.0, -0.5]), log_o], dim=-1)


def _pair_alpha(e: Tensor) -> Tensor:
    """Alpha of each pair from its exponent ``e = -0.5 d^T Sigma2d^-1 d + log o`` [P]:
    ``min(0.99, exp(e))``, set to 0 below 1/255."""
    alpha = torch.exp(e).clamp(max=ALPHA_MAX)
    # threshold(x, t, 0) keeps x > t: t is the float just below 1/255, so alpha >= 1/255 is kept
    # (it is ~20x faster than torch.where on a CPU).
    below = torch.nextafter(torch.tensor(ALPHA_MIN, dtype=alpha.dtype), torch.tensor(0.0, dtype=alpha.dtype))
    return torch.nn.functional.threshold(alpha, float(below), 0.0)


def _positions(rows: Tensor, n: int, dtype: torch.dtype) -> Tensor:
    """[n] ``out[rows[i]] = i``, and ``len(rows)`` where no row points (``rows`` [m], int64, no repeats).
    By ``scatter_``, which on a CPU is several times faster than index assignment."""
    m = rows.numel()
    return torch.full((n,), m, dtype=dtype, device=rows.device).scatter_(0, rows, torch.arange(m, dtype=dtype,
                                                                                              device=rows.device))


def _crow(counts: Tensor) -> Tensor:
    """[n + 1] int32 row pointers of n consecutive segments of ``counts`` [n] members each."""
    crow = torch.zeros(counts.numel() + 1, dtype=torch.int32, device=counts.device)
    torch.cumsum(counts, 0, dtype=torch.int32, out=crow[1:])
    return crow


def _segment_crow(pid: Tensor, n: int) -> Tensor:
    """[n + 1] row pointers: the members of segment i (listed sorted by ``pid``) are ``crow[i]:crow[i + 1]``."""
    return _crow(torch.bincount(pid, minlength=n))


def _segment_exclusive_cumsum(x: Tensor, pid: Tensor, crow: Tensor) -> Tensor:
    """[P] ``out[p] = sum of x[j] over the pairs j before p in p's pixel`` (pairs sorted by pixel)."""
    if x.numel() == 0:
        return x.clone()
    excl = torch.cumsum(x, 0) - x
    start = excl.index_select(0, crow[:-1].clamp(max=x.numel() - 1))  # [HW], junk for empty pixels
    return excl - start.index_select(0, pid)


def _segment_suffix_sum(x: Tensor, pid: Tensor, crow: Tensor) -> Tensor:
    """[P] ``out[k] = sum of x[p] over the pairs p after k in k's pixel`` (pairs sorted by pixel)."""
    if x.numel() == 0:
        return x.clone()
    cs = torch.cumsum(x, 0)
    end = cs.index_select(0, (crow[1:] - 1).clamp(min=0))  # [HW]
    return end.index_select(0, pid) - cs


@dataclass
class _Pairs:
    """The (pixel, Gaussian) pairs to composite, sorted by pixel then front to back (no grad).

    order: [M] the visible Gaussians front to back; "rank" r stands for Gaussian ``order[r]``.
    pid, rank: [P] pixel index (row * W + col) and Gaussian rank of each pair.
    alpha, trans, weight: [P] alpha, transmittance T in front of the pair, and T * alpha.
    alpha_de: [P] d alpha / d exponent (alpha, or 0 where clamped at 0.99).
    pix_crow: [HW + 1] the pairs of pixel i are ``pix_crow[i]:pix_crow[i + 1]``.
    rank_crow: [M + 1], by_rank: [P], pid_by_rank: [P]: the same pairs grouped by Gaussian rank
        (in increasing pixel order inside a Gaussian): their positions in the sorted list, and
        their pixels.
    The geometry is kept per row of a Gaussian's footprint (one Gaussian and one dy per row), per
    pair only dx, both in the grouped order: dx [P] (pixel centre u minus the Gaussian's u), pair_row [P]; row_crow
    [R + 1] (row j's pairs), row_geo [R, 4] (qa, qb, qc, dy: :func:`_pack_geometry`'s terms, dy = the
    row's pixel centre v minus the Gaussian's v), row_rank [R], rank_row_crow [M + 1] (rank r's rows).
    med_pid, med_gid: the median-depth pair (pixel, Gaussian index) of each pixel that has one.
    radii: [N] int32.
    """

    order: Tensor
    pid: Tensor
    rank: Tensor
    alpha: Tensor
    alpha_de: Tensor
    trans: Tensor
    weight: Tensor
    pix_crow: Tensor
    rank_crow: Tensor
    by_rank: Tensor
    pid_by_rank: Tensor
    dx: Tensor
    pair_row: Tensor
    row_crow: Tensor
    row_geo: Tensor
    row_rank: Tensor
    rank_row_crow: Tensor
    med_pid: Tensor
    med_gid: Tensor
    radii: Tensor


# A hair of padding so that round-off never leaves out a pixel whose alpha is >= 1/255; the alpha test
# in :func:`_pair_alpha` makes the decision.
FOOTPRINT_PAD = 1.0 + 1e-4


def _footprints(geo, cov, valid, width: int, height: int):
    """Each Gaussian's pixel box: ``(vis, r2, y0, ny, radii)``, [N] each -- visible (in front, on the image,
    opaque enough), the squared Mahalanobis radius of its alpha >= 1/255 ellipse, first row, row count,
    and the radius in pixels (int32, 0 when not visible)."""
    u, v, log_o = geo[:, 0], geo[:, 1], geo[:, 5]
    # Exact footprint: alpha >= 1/255  <=>  d^T Sigma2d^-1 d <= r2 = 2 ln(255 o). Its bounding
    # box has half extents sqrt(r2 a), sqrt(r2 c) (a, c: the covariance's diagonal).
    r2 = 2.0 * (log_o + math.log(255.0))
    vis = valid & (r2 > 0)
    r2 = torch.where(vis, r2, torch.zeros_like(r2))
    pad = FOOTPRINT_PAD
    ex = torch.sqrt(r2 * cov[:, 0]) * pad + 1e-4
    ey = torch.sqrt(r2 * cov[:, 2]) * pad + 1e-4
    # Column j is inside when its centre j + 0.5 lies in [u - ex, u + ex] (same for rows).
    x0 = torch.ceil(u - ex - 0.5).clamp(0, width)
    x1 = torch.floor(u + ex - 0.5).clamp(-1, width - 1)
    y0 = torch.ceil(v - ey - 0.5).clamp(0, height)
    y1 = torch.floor(v + ey - 0.5).clamp(-1, height - 1)
    ny = (y1 - y0 + 1).clamp(min=0)
    vis = vis & (x1 >= x0) & (ny > 0)
    radii = torch.where(vis, torch.ceil(torch.maximum(ex, ey)), torch.zeros_like(ex)).to(torch.int32)
    return vis, r2, y0, ny, radii


class _Expanded(NamedTuple):
    """What :func:`_expand_rows` returns (int32 indices). Per pair [P], grouped by Gaussian, front to
    back, in pixel order inside one: pixel, Gaussian rank, row, alpha exponent, dx.
    Per row [R]: (qa, qb, qc, dy) [R, 4], Gaussian rank, pair count."""

    pid_u: Tensor
    rank_u: Tensor
    pair_row: Tensor
    e_u: Tensor
    dx: Tensor
    row_geo: Tensor
    row_rank: Tensor
    cnt: Tensor


def _expand_rows(geo_o, ny_o, r2_o, y0_o, width: int) -> _Expanded:
    """Expand each visible Gaussian (front to back) into the rows of its box, and each row into its pairs,
    with each pair's alpha exponent ``(qa dx + qb dy) dx + qc dy^2 + log o`` (:func:`_pack_geometry`)."""
    dev, dt = geo_o.device, geo_o.dtype
    i32 = torch.int32
    pad = FOOTPRINT_PAD
    n_vis = geo_o.shape[0]
    # Expand each Gaussian into the rows of its box, and each row into the span of columns where
    # the ellipse d^T Q d <= r2 (Q = [[A, B], [B, C]], the conic) crosses the row's centre line:
    # for row offset dy, dx lies in (-B dy +- sqrt(A r2 - det(Q) dy^2)) / A.
    n_rows = int(ny_o.sum()) if n_vis else 0
    row_rank = torch.repeat_interleave(torch.arange(n_vis, device=dev, dtype=i32), ny_o, output_size=n_rows)
    row_start = torch.cumsum(ny_o, 0, dtype=i32) - ny_o
    per_row = torch.stack([geo_o[:, 0], geo_o[:, 1], geo_o[:, 2], geo_o[:, 3], geo_o[:, 4], geo_o[:, 5],
                           r2_o, y0_o - row_start.to(dt)],
                          dim=-1).index_select(0, row_rank)
    gu, gv, qa, qb, qc, log_o, gr2, gy0 = per_row.unbind(-1)  # qa = -A/2, qb = -B, qc = -C/2
    row = gy0 + torch.arange(n_rows, device=dev, dtype=dt)
    dy = row + 0.5 - gv
    A, B = -2.0 * qa, -qb
    det = A * (-2.0 * qc) - B * B
    half = torch.sqrt((A * gr2 - det * dy * dy).clamp(min=0.0)) / A * pad + 1e-4
    mid = gu - B * dy / A
    c0 = torch.ceil(mid - half - 0.5).clamp(0, width)
    c1 = torch.floor(mid + half - 0.5).clamp(-1, width - 1)
    cnt = (c1 - c0 + 1).clamp(min=0).to(i32)
    n_pairs = int(cnt.sum()) if n_rows else 0
    # Pair k (global index) of row j is column c0 + k - first[j]: pixel (row * W + c0 - first) + k.
    first = torch.cumsum(cnt, 0, dtype=i32) - cnt  # exact integers
    ints = torch.stack([row.to(i32) * width + c0.to(i32) - first, first,
                        torch.arange(n_rows, device=dev, dtype=i32)], dim=-1)
    # Per row, what every pair of it needs: dx of its first column, and the exponent's coefficients in dx.
    coef = torch.stack([c0 + 0.5 - gu, qa, qb * dy, qc * dy * dy + log_o], dim=-1)
    ints, coef = (torch.repeat_interleave(t, cnt, dim=0, output_size=n_pairs) for t in (ints, coef))
    k = torch.arange(n_pairs, device=dev, dtype=i32)
    pid_u = ints[:, 0] + k
    pair_row = ints[:, 2]
    dx = coef[:, 0] + (k - ints[:, 1]).to(dt)
    e_u = (coef[:, 1] * dx + coef[:, 2]) * dx + coef[:, 3]
    return _Expanded(pid_u=pid_u, rank_u=row_rank.index_select(0, pair_row), pair_row=pair_row, e_u=e_u,
                     dx=dx, row_geo=torch.stack([qa, qb, qc, dy], dim=-1), row_rank=row_rank, cnt=cnt)


@torch.no_grad()
def _build_pairs(geo, z, cov, valid, width, height, min_transmittance, want_median) -> _Pairs:
    """Every (pixel, Gaussian) pair inside the Gaussian's alpha >= 1/255 ellipse, sorted by pixel
    then front to back, with its alpha and compositing weight; minus the pairs behind early
    termination.

    Args (all detached):
        geo: [N, 6] :func:`_pack_geometry`. z: [N] camera depth. cov: [N, 3] (a, b, c) 2D
        covariance. valid: [N] z >= near.
    """
    dev, dt = geo.device, geo.dtype
    n_pix = width * height
    i32 = torch.int32
    vis, r2, y0, ny, radii = _footprints(geo, cov, valid, width, height)

    # Visible Gaussians front to back (stable: equal depths keep index order).
    n_vis = int(vis.sum())
    order = torch.argsort(torch.where(vis, z, torch.full_like(z, math.inf)), stable=True)[:n_vis]
    geo_o = geo.index_select(0, order)

    ny_o = ny.index_select(0, order).to(i32)
    ex = _expand_rows(geo_o, ny_o, r2.index_select(0, order), y0.index_select(0, order), width)
    pid_u, rank_u, pair_row, dx = ex.pid_u, ex.rank_u, ex.pair_row, ex.dx
    n_pairs = int(pid_u.numel())

    # Group by pixel with a small key, stably, so that each pixel's pairs stay front to back.
    key, perm = torch.sort(pid_u.to(_pixel_key_dtype(n_pix)), stable=True)
    pid = key.to(i32)
    rank = rank_u.index_select(0, perm)
    by_rank = _positions(perm, n_pairs, i32)  # sorted position of each pair, listed grouped by Gaussian
    pix_crow = _segment_crow(pid, n_pix)

    alpha = _pair_alpha(ex.e_u).index_select(0, perm)
    # log(1 - alpha) per pair in the working precision, its running sum in float64 (P terms).
    log1m = torch.log1p(-alpha).double()
    log_t = _segment_exclusive_cumsum(log1m, pid, pix_crow)
    med_pid = med_gid = torch.zeros(0, dtype=i32, device=dev)
    if want_median:
        h = math.log(0.5)
        # T is non-increasing inside a pixel: exactly one pair takes it across 0.5, or none.
        m = torch.nonzero((log_t > h) & (log_t + log1m <= h)).squeeze(1)
        med_pid, med_gid = pid.index_select(0, m), order.index_select(0, rank.index_select(0, m))
    compacted = False
    if min_transmittance > 0:
        # The dropped pairs are each pixel's tail: the kept ones' transmittance is unchanged.
        kept = log_t >= math.log(min_transmittance)
        n_kept = int(kept.sum())
        if n_pairs - n_kept > ET_COMPACT_FRACTION * n_pairs:
            # Many dropped: compact every per-pair array (costs ~as much as ~1/3 of the pairs' backward).
            new_pos = torch.where(kept, torch.cumsum(kept, 0, dtype=i32) - 1, torch.full_like(by_rank, -1))
            np_u = new_pos.index_select(0, by_rank)
            ku = torch.nonzero(np_u >= 0).squeeze(1)
            by_rank, pid_u, rank_u = np_u.index_select(0, ku), pid_u.index_select(0, ku), rank_u.index_select(0, ku)
            pair_row, dx = pair_row.index_select(0, ku), dx.index_select(0, ku)
            ks = torch.nonzero(kept).squeeze(1)
            pid, rank = pid.index_select(0, ks), rank.index_select(0, ks)
            alpha, log_t = alpha.index_select(0, ks), log_t.index_select(0, ks)
            pix_crow = _segment_crow(pid, n_pix)
            compacted = True
        elif n_kept < n_pairs:
            # Few dropped: keep them with alpha = 0, which takes them out of the forward and the
            # backward alike (weight 0, factor 1 - alpha = 1 for the pairs behind).
            alpha = alpha * kept
    trans = torch.exp(log_t).to(dt)
    # d alpha / d exponent: alpha, but 0 where it is clamped at 0.99 (cut pairs already have alpha 0)
    alpha_de = alpha * (alpha < ALPHA_MAX)
    rank_row_crow = _crow(ny_o)
    if compacted:
        rank_crow, row_crow = _segment_crow(rank_u, n_vis), _segment_crow(pair_row, int(ex.cnt.numel()))
    else:
        row_crow = _crow(ex.cnt)
        rank_crow = row_crow.index_select(0, rank_row_crow)  # a Gaussian's pairs are its rows' pairs
    return _Pairs(order=order, pid=pid, rank=rank, alpha=alpha, alpha_de=alpha_de, trans=trans, weight=trans * alpha,
                  pix_crow=pix_crow, rank_crow=rank_crow, by_rank=by_rank, pid_by_rank=pid_u, dx=dx,
                  pair_row=pair_row, row_crow=row_crow, row_geo=ex.row_geo, row_rank=ex.row_rank,
                  rank_row_crow=rank_row_crow, med_pid=med_pid, med_gid=med_gid, radii=radii)


def _csr(crow: Tensor, col: Tensor, values: Tensor, n_cols: int) -> Tensor:
    """[R, n_cols] CSR matrix with row pointers ``crow`` [R + 1], columns and values [nnz]."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
        return torch.sparse_csr_tensor(crow, col, values, size=(crow.numel() - 1, n_cols), check_invariants=False)


# The three sparse products of the compositing, each with an index-based version for GPUs.
# On a CPU index_add is serial (and slow with int32 indices); MKL's CSR products are not.


def _pixels_times(p: _Pairs, w: Tensor, F: Tensor) -> Tensor:
    """[HW, C]: ``out[i] = sum over the pairs p of pixel i of w[p] F[rank[p]]``."""
    if F.device.type == "cpu":
        return _csr(p.pix_crow, p.rank, w, F.shape[0]) @ F
    out = torch.zeros(p.pix_crow.numel() - 1, F.shape[1], dtype=F.dtype, device=F.device)
    return out.index_add_(0, p.pid, F.index_select(0, p.rank) * w[:, None])


def _ranks_times(p: _Pairs, w: Tensor, G: Tensor) -> Tensor:
    """[M, C]: ``out[r] = sum over the pairs p of Gaussian r of w[p] G[pid[p]]`` (G [HW, C])."""
    if G.device.type == "cpu":
        return _csr(p.rank_crow, p.pid_by_rank, w.index_select(0, p.by_rank), G.shape[0]) @ G
    out = torch.zeros(p.rank_crow.numel() - 1, G.shape[1], dtype=G.dtype, device=G.device)
    return out.index_add_(0, p.rank, G.index_select(0, p.pid) * w[:, None])


def _segments_sum(crow: Tensor, seg: Tensor, X: Tensor, w: Optional[Tensor] = None) -> Tensor:
    """[S, C]: ``out[s] = sum of w[i] X[i]`` over the members i of segment s (X [n, C] listed segment
    by segment, ``crow`` [S + 1] its row pointers, ``seg`` [n] each member's segment; w [n], default 1)."""
    w = torch.ones(X.shape[0], dtype=X.dtype, device=X.device) if w is None else w
    if X.device.type == "cpu":
        return _csr(crow, torch.arange(X.shape[0], dtype=crow.dtype, device=X.device), w, X.shape[0]) @ X
    return torch.zeros(crow.numel() - 1, X.shape[1], dtype=X.dtype, device=X.device).index_add_(0, seg, X * w[:, None])


def _pair_dots(p: _Pairs, G: Tensor, F: Tensor) -> Tensor:
    """[P]: ``G[pid[p]] . F[rank[p]]`` (G [HW, C], F [M, C])."""
    if G.device.type == "cpu":
        pattern = _csr(p.pix_crow, p.rank, p.weight, F.shape[0])
        return torch.sparse.sampled_addmm(pattern, G, F.T, beta=0.0).values()
    return (G.index_select(0, p.pid) * F.index_select(0, p.rank)).sum(-1)


class _Composite(torch.autograd.Function):
    """``out[i] = sum_p T_p alpha_p F[rank_p]`` over the pairs p of pixel i, with a hand-written backward.

    Forward: the weights were computed without gradients in :func:`_build_pairs`, so the forward
    is one sparse product. Backward, for ``g = dL/dout`` [HW, C]:

    - ``dF[r] = sum_p w_p g[pid_p]`` over Gaussian r's pairs;
    - ``dL/dw_p = g[pid_p] . F[rank_p]``;
    - ``dL/dalpha_k = dL/dw_k T_k - S_k / (1 - alpha_k)``, ``S_k = sum of dL/dw_p w_p`` over the
      pairs p behind k in its pixel (``w_p`` contains the factor ``1 - alpha_k``);
    - with ``alpha = o exp(e)``, ``e = qa dx^2 + qb dx dy + qc dy^2 + log o``, ``d = pixel - (u, v)``
      (zero where alpha is clamped at 0.99 or cut at 1/255): ``de/du = -(2 qa dx + qb dy)``,
      ``de/dv = -(qb dx + 2 qc dy)``, ``de/dqa = dx^2``, ``de/dqb = dx dy``, ``de/dqc = dy^2``,
      ``de/dlog o = 1``; summed per row of a Gaussian's footprint (dy is one per row, so the sums
      of ``de``, ``de dx`` and ``de dx^2`` over the row are all it takes), then per Gaussian.

    Inputs: geo [N, 6] (packed, :func:`_pack_geometry`) and F [N, C] of all Gaussians, taken here in
    the pairs' visible order; the pairs ride along as a non-tensor argument. The gradients go back to
    index order by a gather (autograd's for a row selection is a serial scatter on a CPU).
    """

    @staticmethod
    def forward(ctx, geo: Tensor, F: Tensor, pairs: _Pairs) -> Tensor:
        ctx.pairs, ctx.n = pairs, F.shape[0]  # everything the backward needs per pair (alpha, T, dx, ...)
        F = F.index_select(0, pairs.order)
        ctx.save_for_backward(F)
        return _pixels_times(pairs, pairs.weight, F)

    @staticmethod
    def backward(ctx, g: Tensor):
        p: _Pairs = ctx.pairs
        (F,) = ctx.saved_tensors
        g = g.contiguous()
        d_geo = d_F = None
        if ctx.needs_input_grad[1]:
            d_F = _ranks_times(p, p.weight, g)
        if ctx.needs_input_grad[0]:
            gw = _pair_dots(p, g, F)
            behind = _segment_suffix_sum((gw * p.weight).double(), p.pid, p.pix_crow)
            g_alpha = gw * p.trans - behind.to(gw.dtype) / (1.0 - p.alpha)
            ge = (g_alpha * p.alpha_de).index_select(0, p.by_rank)  # grouped by Gaussian, row by row
            # Per row (qa, qb, qc, dy fixed): S0, Sx, Sxx = sums of ge (1, dx, dx^2), made here only.
            dx_pow = torch.stack([torch.ones_like(p.dx), p.dx, p.dx * p.dx], dim=-1)
            S0, Sx, Sxx = _segments_sum(p.row_crow, p.pair_row, dx_pow, ge).unbind(-1)
            qa, qb, qc, dy = p.row_geo.unbind(-1)
            per_row = torch.stack([-(2.0 * qa * Sx + qb * dy * S0), -(qb * Sx + 2.0 * qc * dy * S0),
                                   Sxx, dy * Sx, dy * dy * S0, S0], dim=-1)
            d_geo = _segments_sum(p.rank_row_crow, p.row_rank, per_row)
        at = _positions(p.order, ctx.n, p.order.dtype)  # row M of the padded gradients is 0: the Gaussians not visible
        back = lambda d: None if d is None else torch.cat([d, d.new_zeros(1, d.shape[1])]).index_select(0, at)
        return back(d_geo), back(d_F), None


def rasterize(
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
    """Render one view of N 3D Gaussians, differentiably, on any device.

    Args:
        means: [N, 3] world positions (m).
        quats: [N, 4] rotations (w, x, y, z); normalised here.
        scales: [N, 3] standard deviations along the local axes (m), positive (already activated).
        opacities: [N] in (0, 1) (already activated).
        features: [N, D] per-Gaussian features composited like colour (e.g. RGB + part weights).
        viewmat: [4, 4] world-to-camera, OpenCV convention (+Z forward, +X right, +Y down).
        K: [3, 3] pinhole intrinsics in pixels; pixel (row i, col j) has its centre at
            (u, v) = (j + 0.5, i + 0.5), u = fx x / z + cx.
        width, height: image size W, H in pixels.
        near: Gaussians whose centre has camera z < near are culled.
        eps2d: added to the diagonal of every 2D covariance (pixels^2), as 3DGS/gsplat do.
        min_transmittance: early termination: a pixel stops compositing once the transmittance in
            front of the next Gaussian is below this (the Gaussian that takes it below is still
            composited). 0 composites everything.
        median_depth: also compute :attr:`RenderOutput.median_depth`.

    Returns:
        :class:`RenderOutput` (features [H, W, D], depth [H, W], alpha [H, W], median_depth
        [H, W] or None, radii [N], means2d [N, 2], num_pairs).

    Per pair: ``a = min(0.99, o exp(-0.5 d^T Sigma2d^-1 d))``, pairs with ``a < 1/255`` dropped;
    pairs composited front to back by the camera z of the Gaussian centre with
    ``T_i = prod_{j<i} (1 - a_j)``. Gradients reach means, quats, scales, opacities and features
    (not viewmat or K).
    """
    check_inputs(means, quats, scales, opacities, features, viewmat, K, width, height)
    dev, dt = means.device, means.dtype
    viewmat, K = viewmat.to(dt), K.to(dt)
    n_pix = width * height
    d = features.shape[1]

    means2d, z, conic, cov, valid = project(means, quats, scales, viewmat, K, width, height, near, eps2d)
    if means2d.requires_grad:
        means2d.retain_grad()
    geo = _pack_geometry(means2d, conic, opacities.to(dt))
    pairs = _build_pairs(geo.detach(), z.detach(), cov.detach(), valid, width, height, float(min_transmittance),
                         bool(median_depth))

    # Rows: the visible Gaussians front to back. Payload: features, depth and 1 (for alpha).
    F = torch.cat([features.to(dt), z[:, None], torch.ones_like(z)[:, None]], dim=-1)
    buf = _Composite.apply(geo, F, pairs)  # [HW, D + 2]
    feat_img, depth_img, alpha_img = buf.view(height, width, d + 2).split([d, 1, 1], dim=-1)

    med = None
    if median_depth:
        med = torch.zeros(n_pix, dtype=dt, device=dev).index_add(
            0, pairs.med_pid, z.index_select(0, pairs.med_gid)).view(height, width)
    return RenderOutput(
        features=feat_img,
        depth=depth_img.squeeze(-1),
        alpha=alpha_img.squeeze(-1),
        median_depth=med,
        radii=pairs.radii,
        means2d=means2d,
        num_pairs=int((pairs.weight > 0).sum()),
    )
