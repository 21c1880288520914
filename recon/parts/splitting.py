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
from recon.parts.evidence import OTHER, Scene, clusters
from twin.capture import STATES


def pieces(scene: Scene, m: PartMotion, labels: dict[str, np.ndarray], k: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pieces of label ``k`` (motion ``m``; ``labels`` per state (M_s,)): (N,) start and (N',)
    end point indices with the label, and for each the (N,) / (N',) index of its piece.

    A piece is a connected component of the start points with the label, linked by steps under
    the scene's ``gap`` (:class:`~recon.parts.evidence.Scene`) and not across a colour edge. End
    points follow the piece whose start points, moved by ``m``, lie nearest.
    """
    idx = np.nonzero(labels["start"] == k)[0]
    eidx = np.nonzero(labels["end"] == k)[0]
    owner = np.zeros(len(idx), np.int64)
    if len(idx) == 0 or len(eidx) == 0:
        return idx, eidx, owner, np.zeros(len(eidx), np.int64)
    S = scene.clouds["start"]
    groups = clusters(S[idx], scene.gap, 1, scene.chroma["start"][idx], scene.colour_tol)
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


def slide_lengths(scene: Scene, s: str, T: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(N,) for each of state ``s``'s points ``idx`` (N,) the slide length along the slide ``T``
    (3,) (m, start -> end) that puts it exactly on the other state's surface, nan where the point
    does not face the slide.

    A face across the slide direction d (a drawer's front, its back wall) fixes how far it slid: a
    start point p lands on the end surface's plane (point q, normal n) after a slide of
    (q - p).n / (n.d) along d; an end point, moved back, likewise. Faces along the slide fix
    nothing (any slide keeps them on their plane); a point faces the slide only if its own normal
    and its landing point's both do (a side or top face that lands beside a front edge gives a
    length that is noise), and a face that lands more than the free-space tolerance off ``T``'s
    own length has landed on another face (the base's front beside a drawer).
    """
    sign = 1.0 if s == "start" else -1.0
    o = OTHER[s]
    d = T / np.linalg.norm(T)
    pts = scene.clouds[s][idx]
    _, q = scene.trees[o].query(pts + sign * T)
    n = scene.normals[o][q]
    c = n @ d
    cos = np.cos(np.radians(scene.cfg.slide_face_deg))
    face = (np.abs(c) >= cos) & (np.abs(scene.normals[s][idx] @ d) >= cos)
    length = np.full(len(idx), np.nan)
    length[face] = sign * np.einsum("mi,mi->m", scene.clouds[o][q[face]] - pts[face], n[face]) / c[face]
    length[np.abs(length - np.linalg.norm(T)) >= scene.tol] = np.nan
    return length


def smoothed(pts: np.ndarray, length: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(N,) the median of the (N,) ``length`` over each of the (N,3) ``pts``' ``k`` nearest, and
    the (N, k) indices of those nearest."""
    _, nn = cKDTree(pts).query(pts, k=min(k, len(pts)))
    return np.median(length[nn], axis=1), nn


def grow_halves(scene: Scene, s: str, idx: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """(N,) 0/1 half of each of state ``s``'s points ``idx`` (N,): the half of the (N,) ``seed``
    (0/1, -1 for no seed) nearest along the surface (the neighbour graph within ``idx``, its
    edges stretched across creases); a point the graph does not reach takes its nearest seed's.

    A drawer's sides and bottom do not face its slide; they belong to the front they are joined
    to, which the nearest face point in space is not always (the neighbouring drawer's front may
    lie closer to a side's front edge than the side's own far end does to its front).
    """
    from recon.parts.growing import grow

    # Region growing over the whole neighbour graph, every point outside the label ruled out for
    # both halves (no edge reaches it) and no texture term.
    M = len(scene.clouds[s])
    outside = np.ones((M, 2), bool)
    outside[idx] = False
    seeds = np.zeros((M, 2), bool)
    seeds[idx[seed == 0], 0] = True
    seeds[idx[seed == 1], 1] = True
    lab, reached = grow(np.zeros((M, 2)), outside, seeds, scene.nbr[s], scene.nbr_dist[s], np.zeros((M, 2)))
    half, lost = lab[idx], ~reached[idx]
    if lost.any():
        seeded = np.nonzero(seed >= 0)[0]
        _, nn = cKDTree(scene.clouds[s][idx[seeded]]).query(scene.clouds[s][idx[lost]])
        half[lost] = seed[seeded[nn]]
    return half


def two_slides(scene: Scene, pts: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(N,) 0/1 halves of the (N,3) points ``pts`` with (N,) slide lengths ``length`` (m) (all
    finite: faces across the slide) that slid by clearly different lengths, and (2,) each half's
    median length (m); or None.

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
    smooth, nn = smoothed(pts, length, cfg.slide_smooth_k)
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
    return half, med


def dividing_plane(pts: np.ndarray, half: np.ndarray, d: np.ndarray, share: float
                   ) -> tuple[np.ndarray, float] | None:
    """(3,) normal and offset (m) of the plane along the slide direction ``d`` (3,) that parts the
    (N,3) points ``pts`` by their (N,) 0/1 ``half`` (the side where normal.p > offset is half 1),
    or None if no such plane puts ``share`` of them on their own side.

    Drawers sliding along one direction lie side by side or one above another: the boundary
    between two of them is a plane that holds the slide direction. The plane's normal is the
    halves' linear discriminant across d, its offset the cut along it that misplaces fewest.
    """
    x = pts - np.outer(pts @ d, d)
    mu = [x[half == h].mean(0) for h in (0, 1)]
    cov = sum(np.cov((x[half == h] - mu[h]).T) for h in (0, 1)) + np.outer(d, d)  # d: no spread, kept invertible
    w = np.linalg.solve(cov, mu[1] - mu[0])
    w -= (w @ d) * d
    w /= np.linalg.norm(w)
    proj = x @ w
    order = np.argsort(proj)
    ones = np.r_[0, np.cumsum(half[order])]
    # placing the cut after i points: the half-1 points before it and the half-0 points after it are misplaced
    wrong = ones + (len(proj) - np.arange(len(proj) + 1)) - (ones[-1] - ones)
    i = int(wrong.argmin())
    if wrong[i] > (1.0 - share) * len(proj):
        return None
    cut = proj[order[i - 1]] if i == len(proj) else (proj[order[i]] if i == 0 else 0.5 * (proj[order[i - 1]] + proj[order[i]]))
    return w, float(cut)


def split_slides(scene: Scene, motions: list[PartMotion], labels: dict[str, np.ndarray], K: int
                 ) -> tuple[dict[str, np.ndarray], int]:
    """Per state (M_s,) labels with every sliding label that holds parts sliding by clearly
    different lengths cut into them (:func:`two_slides` on the start state's faces, again on each
    half), and the number of labels.

    Two drawers of one colour side by side, pulled out a couple of millimetres apart, share one
    motion within the fit tolerance, touch (no gap parts them) and have no colour edge between
    them; but each drawer's front is one plane, and the two planes lie apart by the difference of
    the slides, far above the depth noise on noise-free or moderately noisy depth. A label's motion
    is the one of ``motions`` that fits it best; a label that turns is left alone. The label's
    points in both states take the side of the plane along the slide that parts the faces' halves
    (:func:`dividing_plane`); where no plane parts them, the end state's faces take the half whose
    median length is nearer theirs and in each state the other points join the half they are
    joined to along the surface (:func:`grow_halves`).
    """
    from recon.parts.selection import is_slide

    cfg = scene.cfg
    out = {s: labels[s].copy() for s in STATES}
    todo = list(range(1, K))
    while todo:
        k = todo.pop()
        sel = {s: out[s] == k for s in STATES}
        if min(int(sel[s].sum()) for s in STATES) < 2 * scene.min_size:
            continue
        m = max(motions, key=lambda c: scene.soft_fit(c, sel))
        if not is_slide(m):
            continue
        idx = {s: np.nonzero(sel[s])[0] for s in STATES}
        length = {s: slide_lengths(scene, s, m.T, idx[s]) for s in STATES}
        face = {s: np.isfinite(length[s]) for s in STATES}
        if face["end"].sum() < cfg.slide_smooth_k:
            continue
        cut = two_slides(scene, scene.clouds["start"][idx["start"][face["start"]]], length["start"][face["start"]])
        if cut is None:
            continue
        seed = {s: np.full(len(idx[s]), -1) for s in STATES}
        seed["start"][face["start"]] = cut[0]
        end_smooth, _ = smoothed(scene.clouds["end"][idx["end"][face["end"]]], length["end"][face["end"]],
                                 cfg.slide_smooth_k)
        seed["end"][face["end"]] = np.abs(end_smooth[:, None] - cut[1][None, :]).argmin(1)
        if (seed["end"] == 0).sum() == 0 or (seed["end"] == 1).sum() == 0:
            continue
        plane = dividing_plane(scene.clouds["start"][idx["start"][face["start"]]], cut[0], m.T / np.linalg.norm(m.T),
                               cfg.slide_split_plane)
        if plane is not None:
            half = {s: (scene.clouds[s][idx[s]] @ plane[0] > plane[1]).astype(np.int64) for s in STATES}
        else:
            half = {s: grow_halves(scene, s, idx[s], seed[s]) for s in STATES}
        if min(int((half[s] == h).sum()) for s in STATES for h in (0, 1)) < scene.min_size:
            continue
        for s in STATES:
            out[s][idx[s][half[s] == 1]] = K
        todo += [k, K]
        K += 1
    return out, K
