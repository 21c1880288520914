"""Training views as tensors: images, depth, masks and part labels at the working resolution."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np
import torch

from recon.parts.labels import PartLabels
from twin.camera import Camera
from twin.capture import STATES, Capture, View


@dataclass
class TrainView:
    """One training view.

    Attributes:
        rgb: [H, W, 3] float in [0, 1].
        mask: [H, W] bool object mask.
        depth: [H, W] float metres, 0 = no measurement.
        labels: [H, W] int64 part ids, -1 = background / unlabelled.
        viewmat: [4, 4] world-to-camera (OpenCV).
        K: [3, 3] intrinsics at the working resolution.
        camera: the numpy camera (same intrinsics / pose).
    """

    state: str
    index: int
    rgb: torch.Tensor
    mask: torch.Tensor
    depth: torch.Tensor
    labels: torch.Tensor
    viewmat: torch.Tensor
    K: torch.Tensor
    camera: Camera

    @property
    def width(self) -> int:
        return self.camera.width

    def moved(self, C: np.ndarray) -> "TrainView":
        """This view with its camera moved by the world-side correction ``C`` (4,4): ``c2w <- C @ c2w``."""
        cam = self.camera.moved(C)
        return replace(self, camera=cam, viewmat=torch.as_tensor(cam.w2c, dtype=self.viewmat.dtype,
                                                                 device=self.viewmat.device))

    @property
    def height(self) -> int:
        return self.camera.height


def _resize(img: np.ndarray, w: int, h: int, nearest: bool) -> np.ndarray:
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_AREA)


def training_views(capture: Capture, labels: PartLabels, max_resolution: int,
                   device: torch.device | str = "cpu") -> dict[str, list[TrainView]]:
    """Both states' training views, downscaled so that the longer side is at most ``max_resolution``."""
    out: dict[str, list[TrainView]] = {}
    for state in STATES:
        out[state] = []
        for i, v in enumerate(capture.train(state)):
            H, W = v.depth.shape
            f = min(1.0, max_resolution / max(H, W))
            cam = v.camera if f == 1.0 else v.camera.scaled(f)
            w, h = cam.width, cam.height
            rgb, alpha, depth = v.rgb, v.alpha, v.depth
            lab = labels.labels[state][i]
            if f != 1.0:
                rgb = _resize(rgb, w, h, False)
                alpha = _resize(alpha, w, h, False)
                # Nearest for depth: averaging across an occlusion edge invents surfaces.
                depth = _resize(depth, w, h, True)
                lab = _resize(lab.astype(np.int32), w, h, True)
            mask = alpha >= 0.5
            depth = np.where(mask, depth, 0.0)
            lab = np.where(mask, lab, -1)
            t = lambda a, dt=torch.float32: torch.as_tensor(np.ascontiguousarray(a), dtype=dt, device=device)
            out[state].append(TrainView(state=state, index=i, rgb=t(rgb), mask=t(mask, torch.bool), depth=t(depth),
                                        labels=t(lab, torch.int64), viewmat=t(cam.w2c), K=t(cam.K), camera=cam))
    return out


def train_views(capture: Capture, state: str, labels: list[np.ndarray] | None = None) -> list[TrainView]:
    """One state's training views at the capture's resolution, for matching before training.

    ``labels``: (H,W) part ids per view; without them every object pixel is part 0.
    """
    t = lambda a, dt=torch.float32: torch.as_tensor(np.ascontiguousarray(a), dtype=dt)
    out = []
    for i, v in enumerate(capture.train(state)):
        lab = np.where(v.mask, 0, -1) if labels is None else labels[i]
        out.append(TrainView(state, i, t(v.rgb), t(v.mask, torch.bool), t(v.depth), t(lab, torch.int64),
                             t(v.camera.w2c), t(v.camera.K), v.camera))
    return out


def backproject(view: TrainView, mask: torch.Tensor | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World points (N,3) and their (N,2) pixels (row, col) of a view's valid depth."""
    depth = view.depth.cpu().numpy()
    m = None if mask is None else mask.cpu().numpy()
    return view.camera.backproject(depth, m)


def flying_pixels(depth: np.ndarray, rel: float) -> np.ndarray:
    """(H,W) bool: depth pixels (H,W, m, 0 = none) that agree with none of their measured 8-neighbours
    to within ``rel`` x their depth: the mixed pixels at depth edges that time-of-flight and stereo
    sensors return (a blend of the two surfaces, whose mix changes along the edge), and lone specks.
    A real surface pixel agrees with a neighbour on the surface it belongs to; a one-pixel-wide
    structure still has neighbours along it. A blend within ``rel`` of a neighbour stays (its error
    is at most that), and so does a run of blends of one depth (nothing tells it from a thin ledge).
    """
    d = np.asarray(depth, np.float32)
    H, W = d.shape
    pad = np.pad(d, 1)
    agrees = np.zeros((H, W), bool)
    has = np.zeros((H, W), bool)
    for di in (0, 1, 2):
        for dj in (0, 1, 2):
            if di == dj == 1:
                continue
            nb = pad[di:di + H, dj:dj + W]
            has |= nb > 0
            agrees |= (nb > 0) & (np.abs(nb - d) <= rel * d)
    return (d > 0) & has & ~agrees


def without_flying_pixels(capture: Capture, rel: float) -> tuple[Capture, int]:
    """The capture with :func:`flying_pixels` (``rel`` > 0) dropped from every view's depth, and how
    many went. Views are copied, not changed in place."""
    if rel <= 0:
        return capture, 0
    dropped = 0

    def drop(v: View) -> View:
        nonlocal dropped
        bad = flying_pixels(v.depth, rel)
        dropped += int(bad.sum())
        return replace(v, depth=np.where(bad, 0.0, v.depth).astype(np.float32)) if bad.any() else v

    return each_view(capture, drop), dropped


def each_view(capture: Capture, fn: Callable[[View], View]) -> Capture:
    """A copy of ``capture`` with every view of every state and split replaced by ``fn(view)``."""
    return replace(capture, views={state: {split: [fn(v) for v in vs] for split, vs in splits.items()}
                                   for state, splits in capture.views.items()})


def camera_normals(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H,W,3) unit surface normals of a depth map (H,W) in metres, in the camera frame (OpenCV), facing
    the camera; 0 where unknown (no depth, an image border, or a neighbour across an occlusion edge).

    Central differences of the back-projected points; a neighbour whose depth differs by more than 5 %
    lies on another surface.
    """
    depth = np.asarray(depth, np.float64)
    H, W = depth.shape
    jj, ii = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    P = np.stack([(jj - K[0, 2]) / K[0, 0] * depth, (ii - K[1, 2]) / K[1, 1] * depth, depth], -1)
    dx = np.zeros_like(P)
    dy = np.zeros_like(P)
    dx[:, 1:-1] = P[:, 2:] - P[:, :-2]
    dy[1:-1] = P[2:] - P[:-2]
    n = np.cross(dx, dy)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    valid = (depth > 0) & (norm[..., 0] > 0)
    valid[:, 1:-1] &= (depth[:, 2:] > 0) & (depth[:, :-2] > 0) & (np.abs(depth[:, 2:] - depth[:, :-2]) < 0.05 * depth[:, 1:-1] + 1e-9)
    valid[1:-1] &= (depth[2:] > 0) & (depth[:-2] > 0) & (np.abs(depth[2:] - depth[:-2]) < 0.05 * depth[1:-1] + 1e-9)
    valid[[0, -1]] = False
    valid[:, [0, -1]] = False
    n = np.where(valid[..., None], n / np.maximum(norm, 1e-12), 0.0)
    return np.where((np.sum(n * P, -1) > 0)[..., None], -n, n)  # face the camera (at the origin)


def depth_noise(depth: np.ndarray) -> float:
    """Robust std (m) of a depth map's (H,W) noise, 0 where no depth: the second differences along
    rows and columns of three pixels with depth (a plane's are ~0, independent noise's have std
    sqrt(6) x the noise's), their median absolute value x 1.4826 / sqrt(6). Depth edges and creases
    are few among the pixels, so the median does not see them."""
    d = np.asarray(depth, np.float64)
    parts = []
    for a in (d, d.T):
        ok = (a[:, 2:] > 0) & (a[:, :-2] > 0) & (a[:, 1:-1] > 0)
        parts.append((a[:, 2:] + a[:, :-2] - 2 * a[:, 1:-1])[ok])
    b = np.concatenate(parts)
    return float(1.4826 * np.median(np.abs(b)) / np.sqrt(6)) if len(b) else 0.0


def denoised_depth(depth: np.ndarray, K: np.ndarray, max_ratio: float, edge: float) -> tuple[np.ndarray, float, float]:
    """``depth`` (H,W) m (0: none) smoothed where its noise would scramble the surface normals, its
    noise (m, :func:`depth_noise`) and the smoothing's width (pixels; 0: kept as it is).

    A normal from neighbouring pixels tilts by about the depth noise over a pixel's footprint on the
    surface (median depth / focal length ``K[0, 0]``); up to ``max_ratio`` of it the depth is kept as
    it is. Noisier depth (far objects, sensors whose noise grows with depth squared) is smoothed by a
    bilateral filter wide enough to bring the ratio back to ``max_ratio`` (a derivative's noise falls
    with the square of the filter's width), blind to neighbours more than ``edge`` x the noise away
    in depth, so steps between surfaces stay steps. Pixels without depth stay without.
    """
    noise = depth_noise(depth)
    has = depth > 0
    if not has.any() or noise <= 0:
        return depth, noise, 0.0
    ratio = noise / (float(np.median(depth[has])) / K[0, 0])
    if ratio <= max_ratio:
        return depth, noise, 0.0
    width = float(np.sqrt(ratio / max_ratio))
    smooth = cv2.bilateralFilter(np.asarray(depth, np.float32), -1, edge * noise, width)
    return np.where(has, smooth, 0.0).astype(np.float32), noise, width


def without_depth_noise(capture: Capture, max_ratio: float, edge: float) -> tuple[Capture, dict | None]:
    """The capture with every view's object depth (within its mask) passed through
    :func:`denoised_depth`, and what was done: ``{"views", "smoothed", "noise_mm", "width_px"}``
    (the noise and the filter width as [min, max] over the smoothed views), or None where no view
    needed it (``max_ratio`` <= 0 turns it off). Views are copied, not changed in place."""
    if max_ratio <= 0:
        return capture, None
    noise, width, n = [], [], 0

    def smooth(v: View) -> View:
        nonlocal n
        n += 1
        m = v.mask.astype(bool)
        d, sigma, w = denoised_depth(np.where(m, v.depth, 0.0).astype(np.float32), v.camera.K, max_ratio, edge)
        if w <= 0:
            return v
        noise.append(sigma)
        width.append(w)
        return replace(v, depth=np.where(m, d, v.depth).astype(np.float32))

    out = each_view(capture, smooth)
    if not width:
        return capture, None
    return out, {"views": n, "smoothed": len(width), "noise_mm": [round(1000 * min(noise), 1), round(1000 * max(noise), 1)],
                 "width_px": [round(min(width), 2), round(max(width), 2)]}
