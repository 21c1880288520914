"""A view's depth and shading as the pose registrations read them (:func:`depth_view`), and the
residuals of one view against others (:func:`view_terms`): point-to-plane distances of its depth to
theirs, seen along their pixel rays (:func:`associate`), and the differences of its shading from
theirs where they see the same surface (:func:`photometric_pairs`). recon/poses.py solves for the
poses with them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from twin.capture import View
from recon.data import camera_normals

@dataclass
class DepthView:
    """A view's depth as the registration uses it (camera frame, OpenCV).

    Attributes:
        points: (H,W,3) back-projected pixels (m); normals: (H,W,3) unit normals, 0 where unknown;
        valid: (H,W) bool pixels usable as targets; samples: (N,2) (row, col) of the pixels registered;
        c2w: (4,4) the given pose; K: (3,3); shade: (H,W) log luminance, blurred (:func:`log_shade`),
        and shade_grad: (H,W,2) its derivatives along columns and rows (per pixel); None without colour;
        smooth: (H,W) bool pixels with depth and off depth edges (creases included), where shade is read.
    """

    points: np.ndarray
    normals: np.ndarray
    valid: np.ndarray
    samples: np.ndarray
    c2w: np.ndarray
    K: np.ndarray
    shade: np.ndarray | None = None
    shade_grad: np.ndarray | None = None
    smooth: np.ndarray | None = None


# Log luminance offset: keeps the log finite on black pixels and noise there from dominating.
SHADE_EPS = 0.02


def log_shade(rgb: np.ndarray, mask: np.ndarray, blur_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(H,W) log luminance of ``rgb`` (H,W,3) in [0,1], blurred by a Gaussian of ``blur_px`` pixels
    within ``mask`` (H,W) (normalised, so the background does not bleed in), and its (H,W,2) column
    and row derivatives. The log turns an exposure or white-balance gain into an offset, which the
    photometric pairs remove (:func:`photometric_pairs`)."""
    rgb = np.asarray(rgb, np.float32)[..., :3]
    Y = np.log(SHADE_EPS + rgb @ np.array([0.299, 0.587, 0.114], np.float32))
    m = mask.astype(np.float32)
    if blur_px > 0:
        num = cv2.GaussianBlur(Y * m, (0, 0), blur_px)
        den = cv2.GaussianBlur(m, (0, 0), blur_px)
        Y = np.where(den > 1e-3, num / np.maximum(den, 1e-3), 0.0).astype(np.float32)
    gc = np.zeros_like(Y)
    gr = np.zeros_like(Y)
    gc[:, 1:-1] = (Y[:, 2:] - Y[:, :-2]) / 2
    gr[1:-1, :] = (Y[2:, :] - Y[:-2, :]) / 2
    return Y, np.stack([gc, gr], -1)


def _host(a) -> np.ndarray:
    """A numpy copy of an array or (CPU or GPU) tensor: training views hold tensors on the device."""
    return a.detach().cpu().numpy() if hasattr(a, "detach") else np.array(a)


def depth_view(view: View, max_points: int, rng: np.random.Generator, flat_cos: float = 0.95,
               keep: np.ndarray | None = None, blur_px: float = 1.0) -> DepthView:
    """A view's :class:`DepthView`, without the pixels at depth edges (flying pixels and mixed depth
    there would pull the registration), those without a normal, and those at a crease (a normal
    disagreeing with a 4-neighbour's by more than ``flat_cos``): a crease pixel's normal is a blend of
    two faces', whose small, one-sided residuals would slide a view along the directions its other
    pixels leave open. ``view``: a capture :class:`View` or a training view (its mask, depth, camera);
    ``keep``: (H,W) bool, the only pixels registered and paired with (e.g. one part's); ``blur_px``:
    the blur of its shading (:func:`log_shade`), kept when the view has colour."""
    mask = _host(view.mask).astype(bool)
    if keep is not None:
        mask &= keep
    depth = np.where(mask, _host(view.depth).astype(np.float64), 0.0)
    K = view.camera.K
    H, W = depth.shape
    jj, ii = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    P = np.stack([(jj - K[0, 2]) / K[0, 0] * depth, (ii - K[1, 2]) / K[1, 1] * depth, depth], -1)
    N = camera_normals(depth, K)
    # A pixel whose depth leaves the line through its two neighbours (along a row or a column) by
    # more than 1 % of its depth straddles an edge. A slope alone is no edge: an oblique face's
    # depth changes by centimetres per pixel and is what pins the directions a frontal face leaves open.
    lo = cv2.erode(depth.astype(np.float32), np.ones((3, 3), np.uint8))
    bend = np.zeros_like(depth)
    bend[:, 1:-1] = np.abs(depth[:, 2:] + depth[:, :-2] - 2 * depth[:, 1:-1])
    bend[1:-1, :] = np.maximum(bend[1:-1, :], np.abs(depth[2:, :] + depth[:-2, :] - 2 * depth[1:-1, :]))
    smooth = (depth > 0) & (lo > 0) & (bend < 0.02 * depth)
    valid = smooth & (np.abs(N).sum(-1) > 0)
    for axis in (0, 1):
        for shift in (1, -1):
            valid &= np.sum(N * np.roll(N, shift, axis=axis), -1) > flat_cos
    # Depth comes quantised (1 mm steps): a normal from two neighbours tilts by degrees at each step,
    # the same way over a whole face. Averaged over 5x5 flat pixels the tilts cancel.
    Ns = cv2.boxFilter(np.where(valid[..., None], N, 0.0), -1, (5, 5), normalize=False)
    N = Ns / np.maximum(np.linalg.norm(Ns, axis=-1, keepdims=True), 1e-12)
    ii, jj = np.nonzero(valid)
    if len(ii) > max_points:
        sel = np.sort(rng.choice(len(ii), max_points, replace=False))
        ii, jj = ii[sel], jj[sel]
    rgb = getattr(view, "rgb", None)
    shade, grad = (None, None) if rgb is None else log_shade(_host(rgb), smooth, blur_px)
    return DepthView(P, N, valid, np.stack([ii, jj], -1), view.camera.c2w.copy(), K, shade, grad, smooth)


def registration_view(view: View, cfg, rng: np.random.Generator, keep: np.ndarray | None = None) -> DepthView:
    """:func:`depth_view` with the registration settings of ``cfg`` (a :class:`recon.config.ReconConfig`:
    ``register_points``, ``register_flat_cos``, ``register_blur_px``)."""
    return depth_view(view, cfg.register_points, rng, cfg.register_flat_cos, keep=keep, blur_px=cfg.register_blur_px)


def _apply(C: np.ndarray, x: np.ndarray, normals: bool = False) -> np.ndarray:
    return x @ C[:3, :3].T + (0.0 if normals else C[:3, 3])


def associate(src: np.ndarray, src_n: np.ndarray, dst: DepthView, dst_c2w: np.ndarray, gate: float,
              min_cos: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Projective data association: each world point of ``src`` (N,3) (normals ``src_n``) meets the
    surface of ``dst`` seen along the same pixel ray (``dst_c2w`` its current pose).

    Returns (M,) indices into ``src``, the (M,3) world target points and their (M,3) normals, for the
    pairs closer than ``gate`` (m) with normals agreeing to ``min_cos``.
    """
    R, t = dst_c2w[:3, :3], dst_c2w[:3, 3]
    x = (src - t) @ R
    z = x[:, 2]
    H, W = dst.valid.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        col = np.floor(dst.K[0, 0] * x[:, 0] / z + dst.K[0, 2])
        row = np.floor(dst.K[1, 1] * x[:, 1] / z + dst.K[1, 2])
    ok = (z > 0) & (col >= 0) & (col < W) & (row >= 0) & (row < H)
    idx = np.nonzero(ok)[0]
    r, c = row[idx].astype(int), col[idx].astype(int)
    keep = dst.valid[r, c]
    idx, r, c = idx[keep], r[keep], c[keep]
    q = dst.points[r, c] @ R.T + t
    n = dst.normals[r, c] @ R.T
    keep = (np.linalg.norm(src[idx] - q, axis=1) < gate) & (np.sum(src_n[idx] * n, 1) > min_cos)
    return idx[keep], q[keep], n[keep]


def _bilinear(img: np.ndarray, row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """``img`` (H,W[,k]) at continuous pixel coordinates ``row``, ``col`` (M,) (pixel (i,j)'s centre at
    (i+0.5, j+0.5)); the caller keeps them at least half a pixel inside the image."""
    r, c = row - 0.5, col - 0.5
    r0, c0 = np.floor(r).astype(int), np.floor(c).astype(int)
    fr, fc = r - r0, c - c0
    if img.ndim == 3:
        fr, fc = fr[:, None], fc[:, None]
    return ((img[r0, c0] * (1 - fc) + img[r0, c0 + 1] * fc) * (1 - fr)
            + (img[r0 + 1, c0] * (1 - fc) + img[r0 + 1, c0 + 1] * fc) * fr)


def photometric_pairs(src: np.ndarray, src_shade: np.ndarray, dst: DepthView, dst_c2w: np.ndarray, gate: float,
                      centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shading agreement of world points ``src`` (N,3), whose own shade (log luminance, N,) is
    ``src_shade``, with the view ``dst`` (at camera-to-world ``dst_c2w``) where it sees them: the
    (M,) residuals (dst's shade there minus the point's, their median removed: a gain between the
    views' exposures is an offset in the log) and their (M,6) Jacobian rows in the increment of
    a depth pair's (:func:`view_terms`). A point counts where ``dst`` has smooth depth within ``gate`` (m) of
    the point's (it sees that surface, not one in front). Depth leaves a view free to slide along
    the line where its faces meet; the texture and shading there do not."""
    R, t = dst_c2w[:3, :3], dst_c2w[:3, 3]
    x = (src - t) @ R
    z = x[:, 2]
    H, W = dst.smooth.shape
    K = dst.K
    with np.errstate(divide="ignore", invalid="ignore"):
        col = K[0, 0] * x[:, 0] / z + K[0, 2]
        row = K[1, 1] * x[:, 1] / z + K[1, 2]
    ok = (z > 0) & (col >= 1) & (col < W - 1) & (row >= 1) & (row < H - 1)
    idx = np.nonzero(ok)[0]
    r, c = row[idx].astype(int), col[idx].astype(int)
    keep = dst.smooth[r, c] & (np.abs(dst.points[r, c, 2] - z[idx]) < gate)
    idx = idx[keep]
    if len(idx) < 10:
        return np.zeros(0), np.zeros((0, 6))
    xs, zs = x[idx], z[idx]
    res = _bilinear(dst.shade, row[idx], col[idx]) - src_shade[idx]
    g = _bilinear(dst.shade_grad, row[idx], col[idx])
    d_cam = np.stack([g[:, 0] * K[0, 0] / zs, g[:, 1] * K[1, 1] / zs,
                      -(g[:, 0] * K[0, 0] * xs[:, 0] + g[:, 1] * K[1, 1] * xs[:, 1]) / zs ** 2], 1)
    gw = d_cam @ R.T
    return res - np.median(res), np.concatenate([np.cross(src[idx] - centre, gw), gw], 1)


def tukey_weights(r: np.ndarray, scale: float) -> np.ndarray:
    """(M,) Tukey biweights of residuals ``r`` (M,) at ``scale``: 0 beyond it."""
    u = r / scale
    return np.where(np.abs(u) < 1, (1 - u * u) ** 2, 0.0)


def robust_scale(residuals: np.ndarray, floor: float) -> float:
    """Tukey's scale from the residuals (m): 4.685 robust standard deviations (MAD), at least ``floor``."""
    if len(residuals) < 10:
        return floor
    return max(floor, 4.685 * 1.4826 * float(np.median(np.abs(residuals))))


def world_samples(dv: DepthView, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,3) points and (N,3) normals of the view's sampled pixels, moved by the camera-to-world ``pose`` (4,4)."""
    ii, jj = dv.samples[:, 0], dv.samples[:, 1]
    return _apply(pose, dv.points[ii, jj]), _apply(pose, dv.normals[ii, jj], normals=True)


@dataclass
class ViewTerms:
    """One view's weighted residuals against its targets' depth and shading, for Gauss-Newton.

    Attributes:
        r: (M,) residuals (depth pairs in m; shading pairs in log luminance); w: (M,) their weights
            (Tukey, over the squared robust std, times ``register_data_weight``; the shading's also
            times ``register_photometric``), so ``sum w r^2`` is the cost in units of the prior's;
        J_src: (M,6) Jacobian rows in the view's world-side increment (rotation about the centre,
            translation); J_dst: (M,6) in the target's; target: (M,) which target each row is against;
        scale: the depth residuals' Tukey scale (m); inliers: share of the view's samples paired within it.
    """

    r: np.ndarray
    w: np.ndarray
    J_src: np.ndarray
    J_dst: np.ndarray
    target: np.ndarray
    scale: float
    inliers: float

    def source_equations(self) -> tuple[np.ndarray, np.ndarray]:
        """Gauss-Newton H (6,6) and g (6,) of the view's own increment, its targets held."""
        WJ = self.J_src * self.w[:, None]
        return WJ.T @ self.J_src, WJ.T @ self.r


def view_terms(dv: DepthView, pose: np.ndarray, targets: list[DepthView], target_poses: np.ndarray, gate: float,
               floor: float, centre: np.ndarray, cfg) -> ViewTerms | None:
    """The :class:`ViewTerms` of a view (at camera-to-world ``pose`` (4,4)) against ``targets`` (at
    ``target_poses`` (K,4,4)), or None with fewer than 50 depth pairs. ``gate`` (m) pairs points this
    close; ``floor`` (m) is the least Tukey scale; ``cfg``: ``register_min_cos``,
    ``register_data_weight``, ``register_photometric``.

    A depth pair's residual is the point-to-plane distance ``n . (s - q)``; the target's increment
    moves ``q``, so its row is the source's with ``q`` in place of ``s``, negated. A shading pair
    reads the target's image where the point falls; the target's increment moves the point the
    other way in its camera, so its row is the source's negated."""
    src, src_n = world_samples(dv, pose)
    rows = []
    for k, (t, P) in enumerate(zip(targets, target_poses)):
        idx, q, n = associate(src, src_n, t, P, gate, cfg.register_min_cos)
        s = src[idx]
        rows.append((np.sum(n * (s - q), 1), np.concatenate([np.cross(s - centre, n), n], 1),
                     -np.concatenate([np.cross(q - centre, n), n], 1), np.full(len(idx), k)))
    r = np.concatenate([x[0] for x in rows])
    if len(r) < 50:
        return None
    scale = robust_scale(r, floor)
    J_src, J_dst, target = (np.vstack([x[1] for x in rows]), np.vstack([x[2] for x in rows]),
                            np.concatenate([x[3] for x in rows]))
    w = tukey_weights(r, scale) / (scale / 4.685) ** 2
    inliers = float(np.mean(np.abs(r) < scale)) * len(r) / max(1, len(src) * len(targets))
    if cfg.register_photometric > 0 and dv.shade is not None and all(t.shade is not None for t in targets):
        ii, jj = dv.samples[:, 0], dv.samples[:, 1]
        photo = [photometric_pairs(src, dv.shade[ii, jj], t, P, gate, centre) for t, P in zip(targets, target_poses)]
        rp, Jp = np.concatenate([p[0] for p in photo]), np.vstack([p[1] for p in photo])
        if len(rp) >= 50:
            scale_p = robust_scale(rp, 1e-3)
            r, J_src, J_dst = np.concatenate([r, rp]), np.vstack([J_src, Jp]), np.vstack([J_dst, -Jp])
            target = np.concatenate([target] + [np.full(len(p[0]), k) for k, p in enumerate(photo)])
            w = np.concatenate([w, cfg.register_photometric * tukey_weights(rp, scale_p) / (scale_p / 4.685) ** 2])
    return ViewTerms(r, w * cfg.register_data_weight, J_src, J_dst, target, scale, inliers)
