"""Multi-view mask consistency (GaussianArt supplementary section 10, after SA3D), made robust.

Input: per-view part masks whose ids mean nothing across views (a per-view segmenter's output),
sometimes merging two parts or splitting one. Output: labels consistent across views and states.

1. Per state, every mask of a view is lifted to 3D with the view's depth and projected into the
   ``k`` nearest views; the IoU of the re-projected mask with each target mask (over the pixels
   both views see) scores the pair, and the Hungarian algorithm matches the masks of neighbouring
   views, breadth first from an anchor view. Matches above an IoU threshold are the edges of a
   graph of masks; its connected components are the parts.
2. Robustness: the one-to-one matching keeps a merged mask from bridging two parts (it matches the
   larger); a component seen in too few views (a split-off piece) is not a part. Every pixel is
   then relabelled by a 3D vote over the parts' points, so views whose own masks merged or split
   parts still get the right labels.
3. The two states' parts are tied by lifted 2D feature matches between the states (and, for parts
   without matches, by 3D overlap where they did not move).
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from recon.parts.config import MaskConfig
from recon.parts.labels import PartLabels
from twin.capture import STATES, Capture, View
from twin.errors import CaptureError

DEFAULT = MaskConfig()


def _neighbours(views: list[View], k: int) -> list[list[int]]:
    c = np.array([v.camera.center for v in views])
    d = c - c.mean(0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    sim = d @ d.T
    np.fill_diagonal(sim, -np.inf)
    return [list(np.argsort(-sim[i])[:k]) for i in range(len(views))]


def depth_slack(depth: np.ndarray) -> np.ndarray:
    """(H,W) how much the depth changes across one pixel (m), from neighbours on the same surface."""
    d = depth.astype(np.float64)
    slack = np.zeros_like(d)
    for axis in (0, 1):
        for shift in (1, -1):
            nb = np.roll(d, shift, axis=axis)
            diff = np.abs(nb - d)
            same = (nb > 0) & (d > 0) & (diff < 0.05 * d)  # not across an occlusion edge
            slack = np.maximum(slack, np.where(same, diff, 0.0))
    return slack


def _project(points: np.ndarray, view: View, slack: np.ndarray | None = None, depth_tol: float = DEFAULT.depth_tol
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels (row, col) of the (N,3) ``points`` that ``view`` sees (its depth agrees within
    ``depth_tol`` m plus the depth change across one pixel there, so that a thin lid a few
    millimetres behind what occludes it is not read as the occluder), and the (N,) mask of those
    points."""
    uv, z = view.camera.project(points)
    H, W = view.depth.shape
    j, i = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    ok = (i >= 0) & (i < H) & (j >= 0) & (j < W) & (z > 0)
    slack = depth_slack(view.depth) if slack is None else slack
    ok[ok] &= np.abs(view.depth[i[ok], j[ok]] - z[ok]) < depth_tol + slack[i[ok], j[ok]]
    return i[ok], j[ok], ok


def iou_matrix(src: View, src_labels: np.ndarray, dst: View, dst_labels: np.ndarray,
               src_ids: list[int], dst_ids: list[int], depth_tol: float = DEFAULT.depth_tol) -> np.ndarray:
    """IoU of every source mask re-projected into ``dst`` against every ``dst`` mask, over co-visible pixels."""
    pts, pix = src.camera.backproject(src.depth, src_labels >= 0)
    lab = src_labels[pix[:, 0], pix[:, 1]]
    i, j, ok = _project(pts, dst, depth_tol=depth_tol)
    lab = lab[ok]
    covis = np.zeros(dst_labels.shape, bool)
    covis[i, j] = True
    S = np.zeros((len(src_ids), len(dst_ids)))
    for a, s in enumerate(src_ids):
        sel = lab == s
        reproj = np.zeros(dst_labels.shape, bool)
        reproj[i[sel], j[sel]] = True
        n_s = reproj.sum()
        if n_s == 0:
            continue
        for b, t in enumerate(dst_ids):
            tmask = (dst_labels == t) & covis
            inter = (reproj & tmask).sum()
            union = n_s + tmask.sum() - inter
            S[a, b] = inter / union if union else 0.0
    return S


def _mask_ids(labels: np.ndarray, min_pixels: int = DEFAULT.min_mask_pixels) -> list[int]:
    ids, counts = np.unique(labels[labels >= 0], return_counts=True)
    return [int(i) for i, c in zip(ids, counts) if c >= min_pixels]


def _min_views(n: int, cfg: MaskConfig) -> int:
    """Views of a state's ``n`` that must show a part."""
    return max(cfg.min_views, int(np.ceil(cfg.min_view_fraction * n)))


def state_parts(views: list[View], labels: list[np.ndarray], cfg: MaskConfig = DEFAULT) -> tuple[list[np.ndarray], int]:
    """Consistent labels for the views of one state and the number of parts found (the paper's
    Hungarian mask graph)."""
    n = len(views)
    ids = [_mask_ids(lab, cfg.min_mask_pixels) for lab in labels]
    node = {}
    for v in range(n):
        for s in ids[v]:
            node[(v, s)] = len(node)
    rows, cols = [], []
    nbrs = _neighbours(views, cfg.neighbours)
    # Breadth first from the anchor view (the one seeing the most labelled pixels).
    anchor = int(np.argmax([(lab >= 0).sum() for lab in labels]))
    seen_pairs = set()
    queue, visited = deque([anchor]), {anchor}
    while queue:
        a = queue.popleft()
        for b in nbrs[a]:
            key = (min(a, b), max(a, b))
            if key not in seen_pairs and ids[a] and ids[b]:
                seen_pairs.add(key)
                S = 0.5 * (iou_matrix(views[a], labels[a], views[b], labels[b], ids[a], ids[b], cfg.depth_tol)
                           + iou_matrix(views[b], labels[b], views[a], labels[a], ids[b], ids[a], cfg.depth_tol).T)
                ra, cb = linear_sum_assignment(-S)
                for x, y in zip(ra, cb):
                    if S[x, y] >= cfg.iou_edge:
                        rows.append(node[(a, ids[a][x])])
                        cols.append(node[(b, ids[b][y])])
            if b not in visited:
                visited.add(b)
                queue.append(b)
    # Views the BFS did not reach (isolated cameras) still join through their own nearest pairs.
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(node), len(node)))
    n_comp, comp = connected_components(graph, directed=False)
    views_per_comp = [set() for _ in range(n_comp)]
    for (v, s), k in node.items():
        views_per_comp[comp[k]].add(v)
    min_views = _min_views(n, cfg)
    comps = [c for c in range(n_comp) if len(views_per_comp[c]) >= min_views]
    if not comps:
        raise CaptureError(None, "the per-view masks could not be matched across views (no part is seen in "
                                 f"{min_views} views); check the masks' alignment with the depth")
    # 3D points of each component, from its member masks.
    points: dict[int, list[np.ndarray]] = {c: [] for c in comps}
    for v in range(n):
        pts, pix = views[v].camera.backproject(views[v].depth, labels[v] >= 0)
        m = labels[v][pix[:, 0], pix[:, 1]]
        for s in ids[v]:
            c = comp[node[(v, s)]]
            if c in points:
                points[c].append(pts[m == s][::2])
    points = {c: np.vstack(p) for c, p in points.items()}
    groups = merge_by_overlap(points, {c: views_per_comp[c] for c in comps}, cfg)
    pts_all = np.vstack([points[c] for g in groups for c in g])
    lab_all = np.concatenate([np.full(len(points[c]), k) for k, g in enumerate(groups) for c in g])
    return vote_labels(views, pts_all, lab_all, len(groups), cfg.vote_k), len(groups)


def merge_by_overlap(points: dict[int, np.ndarray], views_of: dict[int, set], cfg: MaskConfig = DEFAULT
                     ) -> list[list[int]]:
    """Group components that are one part: their points mostly coincide in 3D (``merge_fraction``
    of them within ``merge_distance``; a part whose views did not chain up, e.g. seen from two
    sides) and they never appear side by side in one view."""
    groups = [[c] for c in points]
    merged = True
    while merged:
        merged = False
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                va = set().union(*(views_of[c] for c in groups[a]))
                vb = set().union(*(views_of[c] for c in groups[b]))
                if len(va & vb) >= 2:
                    continue  # two masks of one view: two different parts
                pa = np.vstack([points[c] for c in groups[a]])
                pb = np.vstack([points[c] for c in groups[b]])
                small, large = (pa, pb) if len(pa) < len(pb) else (pb, pa)
                d, _ = cKDTree(large[::3]).query(small[::3], distance_upper_bound=cfg.merge_distance)
                if np.isfinite(d).mean() > cfg.merge_fraction:
                    groups[a] = groups[a] + groups[b]
                    del groups[b]
                    merged = True
                    break
            if merged:
                break
    return groups


def interior(lab: np.ndarray) -> np.ndarray:
    """The label image with pixels next to a different label (mask boundaries) set to -1.

    A point projected within a pixel of a boundary may land on either side; such readings would
    make two parts look alike.
    """
    from scipy.ndimage import maximum_filter, minimum_filter

    same = (maximum_filter(lab, size=3, mode="nearest") == lab) & (minimum_filter(lab, size=3, mode="nearest") == lab)
    return np.where(same, lab, -1)


def label_signatures(points: np.ndarray, views: list[View], labels: list[np.ndarray],
                     depth_tol: float = DEFAULT.depth_tol) -> np.ndarray:
    """(M, n_views) mask id each view gives each point (the mask at its projection, away from mask
    boundaries), -1 where the view does not see it."""
    L = np.full((len(points), len(views)), -1, np.int64)
    for w, (view, lab) in enumerate(zip(views, labels)):
        i, j, ok = _project(points, view, depth_tol=depth_tol)
        L[np.nonzero(ok)[0], w] = interior(lab)[i, j]
    return L


def drop_merged_masks(L: np.ndarray, src_view: np.ndarray, src_mask: np.ndarray, min_hits: int = DEFAULT.merged_min_hits,
                      second_share: float = DEFAULT.merged_second_share) -> list[tuple[int, int]]:
    """Remove, in place, the readings of masks that span several parts (a segmenter's merge).

    A clean mask, lifted and re-projected, lands in one mask of most other views; a merged one lands
    in two or more. Left in, a merged view says two parts are one wherever they meet (other views say
    nothing there: the boundary is too close to read), and bridges them.
    """
    merged = []
    for v, m in {(int(a), int(b)) for a, b in zip(src_view, src_mask)}:
        rows = L[(src_view == v) & (src_mask == m)]
        seconds = []
        for w in range(L.shape[1]):
            if w == v:
                continue
            ids = rows[:, w]
            ids = ids[ids >= 0]
            if len(ids) >= min_hits:
                counts = np.sort(np.bincount(ids))[::-1]
                seconds.append(counts[1] / len(ids) if len(counts) > 1 else 0.0)
        if len(seconds) >= 3 and np.median(seconds) >= second_share:
            merged.append((v, m))
    for v, m in merged:
        col = L[:, v]
        col[col == m] = -1
    return merged


def merge_unseen_together(comp: np.ndarray, a: np.ndarray, b: np.ndarray, L: np.ndarray, min_size: int,
                          min_views: int, min_edges: int = 5, min_points: int = 10) -> np.ndarray:
    """Join components that no view shows apart: the two faces of one door or lid, pieces of one part.

    A part's outside and inside meet only along its thin edge, which few views read, so the vote
    leaves them apart. Two different parts that touch are both in view somewhere (a drawer and the
    cabinet around it) and read as different masks there; two faces of one part never are, or read
    alike where they are. Components that do not touch are joined too when at least ``min_views``
    views read both and every one of them reads them as one mask: pieces of one part whose
    connecting surface the lifted points miss (a drawer's inside, a hand's width from its front)
    -- different parts would need every view to merge them.

    Args:
        comp: (M,) component of each point. a, b: the neighbour pairs (point indices).
        L: (M, n_views) mask id each view gives each point (-1: not read).
        min_size, min_views: only components of at least this many points, read in at least this
            many views, are joined (a small fragment read nowhere would chain a drawer to the base).
    Returns:
        (M,) component ids after merging, 0..K-1.
    """
    n_comp = int(comp.max()) + 1
    ca, cb = comp[a], comp[b]
    cross = ca != cb
    lo, hi = np.minimum(ca[cross], cb[cross]), np.maximum(ca[cross], cb[cross])
    pairs, counts = np.unique(lo * n_comp + hi, return_counts=True)
    # each component's majority mask per view (-1: fewer than min_points read there)
    n_views = L.shape[1]
    sizes = np.bincount(comp, minlength=n_comp)
    major = np.full((n_comp, n_views), -1)
    for c in np.nonzero(sizes >= min_size)[0]:
        rows = L[comp == c]
        for w in range(n_views):
            ids = rows[:, w]
            ids = ids[ids >= 0]
            if len(ids) >= min_points:
                major[c, w] = np.bincount(ids).argmax()
    join_a, join_b = [], []
    for key, cnt in zip(pairs, counts):
        c1, c2 = divmod(int(key), n_comp)
        if cnt < min_edges or min((major[c1] >= 0).sum(), (major[c2] >= 0).sum()) < min_views:
            continue
        both = (major[c1] >= 0) & (major[c2] >= 0)
        alike = both & (major[c1] == major[c2])
        if both.sum() - alike.sum() <= 1 and alike.sum() >= both.sum() - alike.sum():
            join_a.append(c1)
            join_b.append(c2)
    touching = set(int(k) for k, cnt in zip(pairs, counts) if cnt >= min_edges)
    read = np.nonzero((major >= 0).sum(1) >= min_views)[0]
    for i, c1 in enumerate(read):
        for c2 in read[i + 1:]:
            if int(c1) * n_comp + int(c2) in touching:
                continue
            both = (major[c1] >= 0) & (major[c2] >= 0)
            if both.sum() >= min_views and (major[c1][both] == major[c2][both]).all():
                join_a.append(int(c1))
                join_b.append(int(c2))
    joins = coo_matrix((np.ones(len(join_a)), (join_a, join_b)), shape=(n_comp, n_comp))
    return connected_components(joins, directed=False)[1][comp]


def _nearest_in_image(img: np.ndarray, known: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Value of ``img`` at the ``known`` (K,2) pixel nearest in the image to each ``query`` (Q,2) pixel."""
    _, idx = cKDTree(known).query(query)
    return img[known[idx, 0], known[idx, 1]]


def label_view(masks: np.ndarray, pix: np.ndarray, pix_part: np.ndarray, covered: np.ndarray,
               merged: set[int], n_parts: int, clean_share: float = DEFAULT.clean_mask) -> np.ndarray:
    """One view's consistent labels from its own masks and the 3D vote.

    Args:
        masks: (H,W) the view's own mask ids (-1: none). pix: (P,2) its labelled pixels (row, col).
        pix_part: (P,) the part the vote gives each pixel's 3D point. covered: (P,) whether a voted
            point lies near it (else its vote comes from a part far away).
        merged: ids of this view's masks found to span several parts.
    Returns:
        (H,W) int32 part ids, -1 where unlabelled.
    """
    res = np.full(masks.shape, -1, np.int32)
    ids = masks[pix[:, 0], pix[:, 1]]
    for mk in np.unique(ids):
        m = ids == mk
        mc = m & covered
        counts = np.bincount(pix_part[mc], minlength=n_parts)
        clean = int(mk) not in merged
        if not mc.any():
            # nothing of this mask is near a voted part: its nearest part is a guess either way
            res[pix[m, 0], pix[m, 1]] = pix_part[m]
        # a detected merge gets per-pixel labels even when one part fills 90 % of it (a small drawer
        # merged with the base)
        elif clean and counts.max() >= clean_share * mc.sum():
            res[pix[m, 0], pix[m, 1]] = int(counts.argmax())
        else:  # a mask spanning several parts: per-pixel 3D labels
            res[pix[m, 0], pix[m, 1]] = pix_part[m]
            far = m & ~covered
            if far.any():
                # Pixels far from every voted point (a drawer's floor, seen by too few views to link
                # up) would take a part a hand's width away: the mask's own majority is the better
                # guess for them, or in a merged mask its nearest covered pixel.
                res[pix[far, 0], pix[far, 1]] = (int(counts.argmax()) if clean else
                                                _nearest_in_image(res, pix[mc], pix[far]))
    return res


def state_parts_voting(views: list[View], labels: list[np.ndarray], seed: int = 0, cfg: MaskConfig = DEFAULT
                       ) -> tuple[list[np.ndarray], int]:
    """Consistent labels for one state by 3D co-assignment voting (robust to merged and split masks).

    Labelled pixels of every view are lifted to 3D with their depth; every point is projected into
    every view to read the mask that view gives it. Two neighbouring points belong to one part when,
    among the views that see both, most put them in the same mask; connected components of the
    neighbour graph are the parts. A view's mask then takes the part most of its pixels fall in
    (keeping the segmenter's pixel-exact outline), unless it spans several parts (a merged mask),
    whose pixels take the part of their nearest voted point instead.
    """
    rng = np.random.default_rng(seed)
    n = len(views)
    lifted = [v.camera.backproject(v.depth, lab >= 0) for v, lab in zip(views, labels)]
    P = np.vstack([p for p, _ in lifted])
    src_view = np.concatenate([np.full(len(p), k) for k, (p, _) in enumerate(lifted)])
    src_mask = np.concatenate([lab[pix[:, 0], pix[:, 1]] for (p, pix), lab in zip(lifted, labels)])
    sel = rng.choice(len(P), size=min(cfg.vote_points, len(P)), replace=False)
    pts, src_view, src_mask = P[sel], src_view[sel], src_mask[sel]
    L = label_signatures(pts, views, labels, cfg.depth_tol)
    merged = set(drop_merged_masks(L, src_view, src_mask, cfg.merged_min_hits, cfg.merged_second_share))
    nbr_dist, nbr = cKDTree(pts).query(pts, k=cfg.vote_neighbours + 1)
    a = np.repeat(np.arange(len(pts)), cfg.vote_neighbours)
    b = nbr[:, 1:].reshape(-1)
    La, Lb = L[a], L[b]
    both = (La >= 0) & (Lb >= 0)
    n_agree = (both & (La == Lb)).sum(1)
    n_disagree = (both & (La != Lb)).sum(1)
    # One part: the views seeing both points agree, clearly and more than once. A view that merged two
    # parts agrees across their boundary; the others there disagree, and one disagreement in
    # same_mask_vote's proportion is enough to cut the edge.
    min_agree = cfg.min_agree if n >= cfg.few_views else cfg.min_agree_few_views
    keep = (n_agree >= min_agree) & (n_agree >= cfg.same_mask_vote / (1 - cfg.same_mask_vote) * n_disagree)
    graph = coo_matrix((np.ones(keep.sum()), (a[keep], b[keep])), shape=(len(pts), len(pts)))
    n_comp, comp = connected_components(graph, directed=False)
    min_views = _min_views(n, cfg)
    min_size = max(cfg.min_part_points, int(cfg.min_part_fraction * len(pts)))
    comp = merge_unseen_together(comp, a, b, L, min_size, min_views)
    n_comp = int(comp.max()) + 1
    sizes = np.bincount(comp, minlength=n_comp)
    seen = np.zeros((n_comp, n), bool)
    for w in range(n):
        seen[comp[L[:, w] >= 0], w] = True
    big = [c for c in range(n_comp) if seen[c].sum() >= min_views and sizes[c] >= min_size]
    if not big:
        raise CaptureError(None, "the per-view masks could not be tied across views; check their alignment with the depth")
    lut = np.full(n_comp, -1)
    lut[big] = np.arange(len(big))
    part = lut[comp]
    good = part >= 0
    tree = cKDTree(pts[good])
    good_part = part[good]
    cover = cfg.cover_spacings * float(np.median(nbr_dist[:, 1]))  # the points' median spacing
    out = []
    for w, ((p, pix), lab) in enumerate(zip(lifted, labels)):
        pix_part, covered = np.zeros(0, int), np.zeros(0, bool)
        if len(p):
            dist, nn = tree.query(p, k=min(cfg.vote_k, len(good_part)))
            votes = good_part[np.atleast_2d(nn)]
            pix_part = np.stack([(votes == k).sum(1) for k in range(len(big))], 1).argmax(1)
            covered = np.atleast_2d(dist)[:, 0] <= cover
        out.append(label_view(lab, pix, pix_part, covered, {mk for v, mk in merged if v == w}, len(big),
                              cfg.clean_mask))
    return out, len(big)


def vote_labels(views: list[View], points: np.ndarray, point_labels: np.ndarray, n_parts: int,
                vote_k: int = DEFAULT.vote_k) -> list[np.ndarray]:
    """Relabel every object pixel with the majority label of its ``vote_k`` nearest labelled 3D points."""
    tree = cKDTree(points)
    out = []
    for v in views:
        lab = np.full(v.depth.shape, -1, np.int32)
        pts, pix = v.points(v.mask)
        if len(pts):
            _, idx = tree.query(pts, k=min(vote_k, len(points)))
            votes = point_labels[np.atleast_2d(idx)]
            counts = np.stack([(votes == k).sum(1) for k in range(n_parts)], 1)
            lab[pix[:, 0], pix[:, 1]] = counts.argmax(1)
        out.append(lab)
    return out


def labelled_points(views: list[View], labels: list[np.ndarray], stride: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """World points (M,3) of every labelled pixel (every ``stride``-th) and their labels (M,)."""
    pts, labs = [], []
    for v, lab in zip(views, labels):
        p, pix = v.points(lab >= 0)
        pts.append(p[::stride])
        labs.append(lab[pix[::stride, 0], pix[::stride, 1]])
    return np.vstack(pts), np.concatenate(labs)


def tie_states(capture: Capture, per_state: dict[str, list[np.ndarray]], counts: dict[str, int],
               cfg: MaskConfig = DEFAULT) -> dict[str, np.ndarray]:
    """A map from each state's part ids to shared ids, by lifted feature matches between the states."""
    from recon.correspondence import match_states
    from recon.data import train_views

    a, b = train_views(capture, "start", per_state["start"]), train_views(capture, "end", per_state["end"])
    m = match_states(a, b, k=3)
    C = np.zeros((counts["start"], counts["end"]))
    ok = (m.label_p >= 0) & (m.label_q >= 0)
    np.add.at(C, (m.label_p[ok], m.label_q[ok]), 1)
    # Parts that did not move overlap in 3D: count that evidence too (it ties the static base).
    pts_s, lab_s = labelled_points(capture.train("start"), per_state["start"])
    pts_e, lab_e = labelled_points(capture.train("end"), per_state["end"])
    d, idx = cKDTree(pts_e).query(pts_s, distance_upper_bound=cfg.tie_distance)
    near = np.isfinite(d)
    O = np.zeros_like(C)
    np.add.at(O, (lab_s[near], lab_e[idx[near]]), 1)
    score = C / max(C.sum(), 1) + cfg.tie_overlap_weight * O / max(O.sum(), 1)
    ra, cb = linear_sum_assignment(-score)
    start_map = np.arange(counts["start"])
    end_map = np.full(counts["end"], -1)
    end_map[cb] = ra
    extra = [k for k in range(counts["end"]) if end_map[k] < 0]
    for n, k in enumerate(extra):  # parts only one state shows get ids of their own
        end_map[k] = counts["start"] + n
    return {"start": start_map, "end": end_map}


def absorb_one_state_fragments(capture: Capture, labels: dict[str, list[np.ndarray]],
                               fragment: float = DEFAULT.one_state_fragment) -> tuple[dict[str, list[np.ndarray]], int]:
    """Join small parts that only one state shows (fewer pixels than ``fragment`` x the smallest
    part both states show) to the part of their nearest 3D neighbours, and renumber the ids
    0..K-1. Every real part exists in both states; a small one-state part is a fragment that the
    vote kept apart (a split mask). Returns the labels and how many parts were joined."""
    pixels = {s: np.bincount(np.concatenate([lab[lab >= 0] for lab in labels[s]]).astype(int)) for s in STATES}
    n = max(len(pixels[s]) for s in STATES)
    px = {s: np.pad(pixels[s], (0, n - len(pixels[s]))) for s in STATES}
    both = [k for k in range(n) if px["start"][k] > 0 and px["end"][k] > 0]
    if not both:
        return labels, 0
    smallest = min(min(px["start"][k], px["end"][k]) for k in both)
    absorbed = 0
    out = {s: [lab.copy() for lab in labels[s]] for s in STATES}
    for s in STATES:
        frag = [k for k in range(n) if px[s][k] > 0 and k not in both and px[s][k] < fragment * smallest]
        if not frag:
            continue
        pts, lab = labelled_points(capture.train(s), out[s], stride=1)
        keep = ~np.isin(lab, frag)
        if not keep.any():
            continue
        tree = cKDTree(pts[keep])
        for k in frag:
            mine = lab == k
            if not mine.any():
                continue
            _, nn = tree.query(pts[mine], k=1)
            target = int(np.bincount(lab[keep][nn]).argmax())
            for img in out[s]:
                img[img == k] = target
            absorbed += 1
    ids = sorted({int(v) for s in STATES for img in out[s] for v in np.unique(img) if v >= 0})
    lut = np.full(n, -1, np.int32)
    lut[ids] = np.arange(len(ids))
    return {s: [np.where(img >= 0, lut[np.clip(img, 0, None)], -1).astype(np.int32) for img in out[s]]
            for s in STATES}, absorbed


def consistent_labels(capture: Capture, masks: dict[str, list[np.ndarray]], source: str = "consistency",
                      method: str = "voting", cfg: MaskConfig = DEFAULT) -> PartLabels:
    """Labels consistent across views and states from per-view masks ``masks[state][i]`` (H,W) int, -1 = none.

    ``method``: ``voting`` (3D co-assignment, the default) or ``graph`` (the paper's Hungarian mask graph).
    """
    per_state, counts = {}, {}
    grouping = state_parts_voting if method == "voting" else state_parts
    for s in STATES:
        per_state[s], counts[s] = grouping(capture.train(s), masks[s], cfg=cfg)
    maps = tie_states(capture, per_state, counts, cfg)
    labels = {s: [np.where(lab >= 0, maps[s][np.clip(lab, 0, None)], -1).astype(np.int32) for lab in per_state[s]]
              for s in STATES}
    labels, absorbed = absorb_one_state_fragments(capture, labels, cfg.one_state_fragment)
    n = int(max(lab.max() for s in STATES for lab in labels[s]) + 1)
    notes = [f"{absorbed} small part(s) seen in one state only were joined to their neighbours"] if absorbed else []
    if counts["start"] != counts["end"]:
        notes.append(f"the states show different part counts ({counts['start']} vs {counts['end']})")
    return PartLabels(labels=labels, n_parts=n, source=source, notes=notes)


def read_user_masks(capture: Capture, folder: Path) -> dict[str, list[np.ndarray]]:
    """A user's per-view masks: ``folder/{state}/{train}/NAME.npy`` (int, -1 background) or ``.png`` (8/16-bit ids, 0 background)."""
    from twin.imageio import read_png

    folder = Path(folder)
    out = {}
    for s in STATES:
        out[s] = []
        for v in capture.train(s):
            base = folder / s / "train"
            npy, png = base / f"{v.name}.npy", base / f"{v.name}.png"
            if npy.exists():
                lab = np.load(npy, allow_pickle=False).astype(np.int32)
            elif png.exists():
                img = read_png(png, CaptureError)
                if img.ndim == 3:
                    img = img[..., 0]
                lab = img.astype(np.int32) - 1
            else:
                raise CaptureError(npy, f"missing mask for view {s}/train/{v.name} (expected .npy or .png)")
            if lab.shape != v.depth.shape:
                raise CaptureError(npy if npy.exists() else png, f"mask shape {lab.shape} does not match the image "
                                                                 f"{v.depth.shape}")
            lab[~v.mask] = -1
            out[s].append(lab)
    return out
