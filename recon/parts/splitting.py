"""One motion's label cut into parts: pieces apart by a gap or a colour edge.

Two drawers on one axis opening by nearly the same amount have one motion within the sensor's
noise; they are two parts where their surfaces do not touch or where the colour changes between
them. Parts that share a colour, touch and move alike (two identical drawers opened by the same
amount) stay one part: nothing in two RGB-D states tells them apart.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from recon.motion_init import PartMotion
from recon.parts.evidence import Scene, clusters
from twin.capture import STATES


def pieces(scene: Scene, m: PartMotion, labels: dict[str, np.ndarray], k: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pieces of label ``k`` (motion ``m``; ``labels`` per state (M_s,)): (N,) start and (N',)
    end point indices with the label, and for each the (N,) / (N',) index of its piece.

    A piece is a connected component of the start points with the label, linked by steps under
    ``split_gap`` or ``split_spacings`` point spacings (sampling holes in one part's surface reach
    about a pixel's footprint) and not across a colour edge. End points follow the piece whose
    start points, moved by ``m``, lie nearest.
    """
    idx = np.nonzero(labels["start"] == k)[0]
    eidx = np.nonzero(labels["end"] == k)[0]
    owner = np.zeros(len(idx), np.int64)
    if len(idx) == 0 or len(eidx) == 0:
        return idx, eidx, owner, np.zeros(len(eidx), np.int64)
    S = scene.clouds["start"]
    cfg = scene.cfg
    groups = clusters(S[idx], max(cfg.split_gap, cfg.split_spacings * scene.spacing["start"]), 1,
                      scene.chroma["start"][idx], scene.colour_tol)
    for i, piece in enumerate(groups):
        owner[piece] = i
    _, nn = cKDTree(S[idx] @ m.R.T + m.T).query(scene.clouds["end"][eidx])
    return idx, eidx, owner, owner[nn]


def reassign_pieces(scene: Scene, models: list[PartMotion], labels: dict[str, np.ndarray]
                    ) -> dict[str, np.ndarray]:
    """Per state (M_s,) labels where each piece (:func:`pieces`) of a moving label that another
    motion fits clearly better (``reassign_ratio`` times the soft fit, plus ``reassign_margin`` of
    a part's worth) takes that motion's label.

    Region growing hands a point to the motion that reaches it first, not to the one that fits it:
    a drawer whose own motion has few seeds (its faces slide along themselves, so other slides fit
    them too) is grown into from its neighbour's region, across the colour edge between them. The
    piece would then be a part of its own to the split, which cannot refit its slide from faces
    that slide along themselves.
    """
    cfg = scene.cfg
    out = {s: labels[s].copy() for s in STATES}
    fit = {s: np.stack([scene.point_fit(m, s) for m in models], 1) for s in STATES}
    for k in range(1, len(models)):
        idx, eidx, owner, e_owner = pieces(scene, models[k], labels, k)
        for i in range(owner.max() + 1 if len(idx) else 0):
            got = fit["start"][idx[owner == i]].sum(0) + fit["end"][eidx[e_owner == i]].sum(0)
            j = int(got.argmax())
            if j != k and got[j] >= cfg.reassign_ratio * got[k] + cfg.reassign_margin * scene.min_size:
                out["start"][idx[owner == i]] = j
                out["end"][eidx[e_owner == i]] = j
    return out


def split_disconnected(scene: Scene, models: list[PartMotion], labels: dict[str, np.ndarray],
                       moved: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
    """Per state (M_s,) labels with every moving label split into its separate pieces
    (:func:`pieces`), and the number of labels.

    A piece becomes a part of its own if it holds a part's worth of points in both states and half
    a part's worth of them, in one state, is seen to have ``moved`` (per state (M_s,) flags: the
    identity is contradicted there; a piece of the base that the label grew into is not); every
    other piece joins the part piece most of its points lie nearest (the fragments of a drawer's
    sides belong to that drawer, not to the largest piece).
    """
    out = {s: labels[s].copy() for s in STATES}
    n = len(models)
    for k in range(1, len(models)):
        if (labels["start"] == k).sum() < 2 * scene.min_size:
            continue
        idx, eidx, owner, e_owner = pieces(scene, models[k], labels, k)
        if len(eidx) == 0:
            continue

        def evidence(i: int) -> int:
            return max(int(moved["start"][idx[owner == i]].sum()), int(moved["end"][eidx[e_owner == i]].sum()))

        sizes = np.bincount(owner)
        big = [i for i in np.argsort(-sizes, kind="stable")
               if sizes[i] >= scene.min_size and (e_owner == i).sum() >= scene.min_size
               and evidence(i) >= scene.min_size / 2]
        if len(big) < 2:
            continue
        part = np.full(len(sizes), -1)
        part[big] = np.arange(len(big))
        on_big = part[owner] >= 0
        _, nn = cKDTree(scene.clouds["start"][idx[on_big]]).query(scene.clouds["start"][idx[~on_big]])
        nearest = part[owner[on_big]][nn]
        for i in np.nonzero(part < 0)[0]:
            part[i] = np.bincount(nearest[owner[~on_big] == i], minlength=len(big)).argmax()
        new = np.concatenate([[k], n + np.arange(len(big) - 1)])  # the largest keeps label k
        out["start"][idx] = new[part[owner]]
        out["end"][eidx] = new[part[e_owner]]
        n += len(big) - 1
    return out, n


def slide_lengths(scene: Scene, T: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) flags of the (N,3) start points ``pts`` that face the slide ``T`` (3,) (m), and (N,) for
    each the slide length along ``T``'s direction (m) that puts it exactly on the end state's
    surface (nan where it does not face the slide).

    A face across the slide direction (a drawer's front, its back wall) fixes how far it slid: its
    point p lands on the end surface's plane (point q, normal n) after a slide of (q - p).n / (n.d)
    along d. Faces along the slide fix nothing (any slide keeps them on their plane).
    """
    cfg = scene.cfg
    d = T / np.linalg.norm(T)
    _, q = scene.trees["end"].query(pts + T)
    n = scene.normals["end"][q]
    c = n @ d
    face = np.abs(c) >= np.cos(np.radians(cfg.slide_face_deg))
    length = np.full(len(pts), np.nan)
    length[face] = np.einsum("mi,mi->m", scene.clouds["end"][q[face]] - pts[face], n[face]) / c[face]
    # A face that lands on another face (the base's front beside a drawer) is not this slide's.
    face &= np.abs(length - np.linalg.norm(T)) < scene.tol
    length[~face] = np.nan
    return face, length


def two_slides(scene: Scene, pts: np.ndarray, length: np.ndarray) -> np.ndarray | None:
    """(N,) 0/1 halves of the (N,3) points ``pts`` with (N,) slide lengths ``length`` (m) (all
    finite: faces across the slide) that slid by clearly different lengths, or None.

    The lengths are smoothed over each point's ``slide_smooth_k`` nearest points (median) and cut
    where the two halves' spread is least (Otsu). A cut that leaves one half under
    ``slide_split_min_faces`` of a part's worth of points is no cut: it isolates a patch of odd
    points (faces landing on a neighbouring face, a strip seen at a grazing angle), not a part. The
    cut holds when the halves' median lengths differ by ``slide_split_sigmas`` times the lengths'
    own noise (the robust spread of each point about its half's median: the depth noise, seen
    through the faces' slant) and each half is one region, not a salt-and-pepper of noise:
    ``slide_split_agreement`` of the points' nearest points lie in their own half.
    """
    cfg = scene.cfg
    fewest = max(cfg.slide_smooth_k, int(cfg.slide_split_min_faces * scene.min_size))
    if len(pts) < 2 * fewest:
        return None
    _, nn = cKDTree(pts).query(pts, k=cfg.slide_smooth_k)
    smooth = np.median(length[nn], axis=1)
    order = np.argsort(smooth)
    v = smooth[order]
    n = np.arange(1, len(v))
    left = np.cumsum(v)[:-1]
    between = (left / n - (v.sum() - left) / (len(v) - n)) ** 2 * n * (len(v) - n)
    cut = int(between.argmax()) + 1
    if min(cut, len(v) - cut) < fewest:  # the cut isolates a handful of odd points: no second part
        return None
    half = np.zeros(len(pts), np.int64)
    half[order[cut:]] = 1
    med = np.array([np.median(length[half == h]) for h in (0, 1)])
    noise = 1.4826 * np.median(np.abs(length - med[half]))
    if abs(med[1] - med[0]) < cfg.slide_split_sigmas * max(noise, 1e-9):
        return None
    if (half[nn[:, 1:]] == half[:, None]).mean() < cfg.slide_split_agreement:
        return None
    return half


def split_slides(scene: Scene, motions: list[PartMotion], labels: dict[str, np.ndarray], K: int
                 ) -> tuple[dict[str, np.ndarray], int]:
    """Per state (M_s,) labels with every sliding label that holds parts sliding by clearly
    different lengths cut into them (:func:`two_slides`, again on each half), and the number of
    labels.

    Two drawers of one colour side by side, pulled out a couple of millimetres apart, share one
    motion within the fit tolerance, touch (no gap parts them) and have no colour edge between
    them; but each drawer's front is one plane, and the two planes lie apart by the difference of
    the slides, far above the depth noise on noise-free or moderately noisy depth. A label's motion
    is the one of ``motions`` that fits it best; a label that turns is left alone. The label's
    points that do not face the slide (the drawers' sides) join the half of their nearest facing
    point; end points follow their nearest start point moved by the slide.
    """
    from recon.parts.selection import is_slide

    out = {s: labels[s].copy() for s in STATES}
    S, E = scene.clouds["start"], scene.clouds["end"]
    todo = list(range(1, K))
    while todo:
        k = todo.pop()
        sel = {s: out[s] == k for s in STATES}
        if min(int(sel[s].sum()) for s in STATES) < 2 * scene.min_size:
            continue
        m = max(motions, key=lambda c: scene.soft_fit(c, sel))
        if not is_slide(m):
            continue
        idx = np.nonzero(sel["start"])[0]
        face, length = slide_lengths(scene, m.T, S[idx])
        half = two_slides(scene, S[idx[face]], length[face])
        if half is None:
            continue
        _, nn = cKDTree(S[idx[face]]).query(S[idx])
        start_half = half[nn]
        eidx = np.nonzero(sel["end"])[0]
        _, enn = cKDTree(S[idx] + m.T).query(E[eidx])
        end_half = start_half[enn]
        if min(int((start_half == h).sum()) for h in (0, 1)) < scene.min_size or \
                min(int((end_half == h).sum()) for h in (0, 1)) < scene.min_size:
            continue
        out["start"][idx[start_half == 1]] = K
        out["end"][eidx[end_half == 1]] = K
        todo += [k, K]
        K += 1
    return out, K
