"""3D correspondences between the two states: 2D feature matches lifted with depth, locality-filtered.

The paper matches with LoFTR, whose weights cannot be downloaded here; OpenCV's SIFT with Lowe's
ratio test stands in. Each view of one state is matched with its ``k`` nearest views (camera
direction) of the other state, both pixels are lifted to 3D with their depth and camera, and the
paper's 3D locality filter (supplementary section 11) drops matches whose end point lies far from
the mean end point of their start point's neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from recon.data import TrainView


@dataclass
class Matches:
    """Lifted matches from state ``a`` to state ``b``.

    Attributes:
        p: (M,3) points in state a (m, world); q: (M,3) their matches in state b.
        label_p, label_q: (M,) part ids at the two pixels (-1 unknown).
    """

    p: np.ndarray
    q: np.ndarray
    label_p: np.ndarray
    label_q: np.ndarray

    def __len__(self) -> int:
        return len(self.p)

    def subset(self, keep: np.ndarray) -> "Matches":
        return Matches(self.p[keep], self.q[keep], self.label_p[keep], self.label_q[keep])


def _gray(view: TrainView) -> np.ndarray:
    img = (view.rgb.cpu().numpy() * 255).astype(np.uint8)
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def _features(view: TrainView, sift):
    mask = view.mask.cpu().numpy().astype(np.uint8) * 255
    kp, desc = sift.detectAndCompute(_gray(view), mask)
    pts = np.array([k.pt for k in kp], np.float64).reshape(-1, 2)
    return pts, desc


def _lift(view: TrainView, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World points (M,3) of keypoints (u, v) with valid depth, their mask, and part labels."""
    depth = view.depth.cpu().numpy()
    labels = view.labels.cpu().numpy()
    H, W = depth.shape
    j = np.clip(np.floor(pts[:, 0]).astype(int), 0, W - 1)
    i = np.clip(np.floor(pts[:, 1]).astype(int), 0, H - 1)
    z = depth[i, j].astype(np.float64)
    ok = z > 0
    K = view.camera.K
    x = (pts[:, 0] - K[0, 2]) / K[0, 0] * z
    y = (pts[:, 1] - K[1, 2]) / K[1, 1] * z
    pc = np.stack([x, y, z], 1)
    c2w = view.camera.c2w
    return pc @ c2w[:3, :3].T + c2w[:3, 3], ok, labels[i, j]


def nearest_views(a: list[TrainView], b: list[TrainView], k: int) -> list[list[int]]:
    """For every view of ``a``, the ``k`` views of ``b`` looking from the most similar direction."""
    def dirs(views):
        c = np.array([v.camera.center for v in views])
        centre = c.mean(0)
        d = c - centre
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    da, db = dirs(a), dirs(b)
    sim = da @ db.T
    return [list(np.argsort(-sim[i])[:k]) for i in range(len(a))]


def match_states(a: list[TrainView], b: list[TrainView], k: int = 3, n_features: int = 2000,
                 ratio: float = 0.75) -> Matches:
    """SIFT matches from every view of ``a`` to its ``k`` nearest views of ``b``, lifted to 3D."""
    sift = cv2.SIFT_create(nfeatures=n_features)
    fa = [_features(v, sift) for v in a]
    fb = [_features(v, sift) for v in b]
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    P, Q, LP, LQ = [], [], [], []
    for ia, nbrs in enumerate(nearest_views(a, b, k)):
        pa, da = fa[ia]
        if da is None or len(da) < 2:
            continue
        wa, oka, la = _lift(a[ia], pa)
        for ib in nbrs:
            pb, db = fb[ib]
            if db is None or len(db) < 2:
                continue
            knn = matcher.knnMatch(da, db, k=2)
            good = [m[0] for m in knn if len(m) == 2 and m[0].distance < ratio * m[1].distance]
            if not good:
                continue
            qi = np.array([m.queryIdx for m in good])
            ti = np.array([m.trainIdx for m in good])
            wb, okb, lb = _lift(b[ib], pb)
            ok = oka[qi] & okb[ti]
            P.append(wa[qi[ok]])
            Q.append(wb[ti[ok]])
            LP.append(la[qi[ok]])
            LQ.append(lb[ti[ok]])
    if not P:
        z = np.zeros((0, 3))
        return Matches(z, z, np.zeros(0, int), np.zeros(0, int))
    return Matches(np.vstack(P), np.vstack(Q), np.concatenate(LP), np.concatenate(LQ))


def locality_filter(m: Matches, r: float = 0.01, r_out: float = 0.02, min_neighbours: int = 2) -> Matches:
    """The paper's 3D locality filter: keep (p, q) if ||q - mean(q_j : ||p_j - p|| < r)|| < r_out.

    Rigid motion keeps neighbourhoods together, so a false match lands far from the mean end point
    of its start point's neighbours. Matches with fewer than ``min_neighbours`` neighbours (the
    match itself included) cannot be judged and are dropped.
    """
    if len(m) == 0:
        return m
    tree = cKDTree(m.p)
    nbrs = tree.query_ball_point(m.p, r)
    keep = np.zeros(len(m), bool)
    for i, nb in enumerate(nbrs):
        if len(nb) < min_neighbours:
            continue
        keep[i] = np.linalg.norm(m.q[i] - m.q[nb].mean(0)) < r_out
    return m.subset(keep)
