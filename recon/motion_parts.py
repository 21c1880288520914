"""Parts found from the two states alone, with no masks: what moved, and how.

1. Each state's depth is fused into a point cloud. A point of one state is *static* where the other
   state's views see a surface at the same place, and *moved* where they see through it (free
   space, or background) -- the free-space test needs no matching at all.
2. Moved points are grouped into spatially connected clusters; each cluster's rigid motion to the
   other state is found by RANSAC on its lifted SIFT matches and refined by ICP (several starts when
   matches are few). Clusters with the same motion are one part.
3. Every point takes the label whose motion explains it best (nearest surface of the other state
   after moving), smoothed over its neighbours; the labels are rendered back into every view.

Parts that did not move between the states cannot be told apart from the base; the note in the
returned labels says so.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from recon.labels import PartLabels
from recon.motion_init import PartMotion, estimate_part_motion
from twin.capture import STATES, Capture, View
from twin.errors import CaptureError
from twin.geometry import geodesic_angle

MIN_CLUSTER_FRACTION = 0.01  # of a state's points: smaller moved clusters are noise
MIN_CLUSTER_POINTS = 60
SAME_MOTION_DEG = 3.0  # two clusters moving alike (rotation within this, translation within 2 voxels) are one part
SMOOTH_ITERS = 3
MAX_POINTS = 60000
MATCH_PIXELS = 1.5  # lifted matches agree with a motion within this many pixel footprints


def _fuse(views: list[View], rng: np.random.Generator, max_points: int) -> tuple[np.ndarray, list[tuple]]:
    lifted = [v.points(v.mask) for v in views]
    P = np.vstack([p for p, _ in lifted])
    if len(P) > max_points:
        P = P[rng.choice(len(P), max_points, replace=False)]
    return P, lifted


def free_space_votes(points: np.ndarray, views: list[View], tol: float) -> tuple[np.ndarray, np.ndarray]:
    """(M,) counts of views of the other state that see ``points`` in place, and that see through them."""
    same = np.zeros(len(points), np.int32)
    through = np.zeros(len(points), np.int32)
    for v in views:
        uv, z = v.camera.project(points)
        H, W = v.depth.shape
        j, i = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
        inside = (i >= 0) & (i < H) & (j >= 0) & (j < W) & (z > 0)
        idx = np.nonzero(inside)[0]
        d = v.depth[i[idx], j[idx]]
        bg = ~v.mask[i[idx], j[idx]]
        same[idx[(d > 0) & (np.abs(d - z[idx]) < tol)]] += 1
        through[idx[bg | ((d > 0) & (d > z[idx] + tol))]] += 1
    return same, through


def _clusters(points: np.ndarray, radius: float, min_size: int) -> list[np.ndarray]:
    if len(points) == 0:
        return []
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points), len(points)))
    n, comp = connected_components(g, directed=False)
    sizes = np.bincount(comp, minlength=n)
    return [np.nonzero(comp == c)[0] for c in np.argsort(-sizes) if sizes[c] >= min_size]


def _explain(points: np.ndarray, target: cKDTree, motions: list[PartMotion], cap: float) -> np.ndarray:
    """(M, K) distance from each point, moved by each motion, to the other state's surface (clipped)."""
    cost = np.empty((len(points), len(motions)))
    for k, m in enumerate(motions):
        d, _ = target.query(points @ m.R.T + m.T, distance_upper_bound=cap)
        cost[:, k] = np.minimum(d, cap)
    return cost


def _smooth(labels: np.ndarray, cost: np.ndarray, nbr: np.ndarray, iters: int) -> np.ndarray:
    """Iterated conditional modes: each point takes the label minimising its cost plus neighbour disagreement."""
    K = cost.shape[1]
    scale = np.median(cost.min(1)) + 1e-9
    for _ in range(iters):
        votes = np.stack([(labels[nbr] == k).mean(1) for k in range(K)], 1)
        labels = np.argmin(cost / (scale * 4) - votes, axis=1)
    return labels


def discover_parts(capture: Capture, seed: int = 0) -> PartLabels:
    """Part labels for a capture without masks, found from the motion between the two states."""
    from recon.correspondence import match_states
    from recon.data import TrainView

    rng = np.random.default_rng(seed)
    clouds, lifted = {}, {}
    for s in STATES:
        clouds[s], lifted[s] = _fuse(capture.train(s), rng, MAX_POINTS)
    allp = np.vstack([clouds[s] for s in STATES])
    extent = float(np.linalg.norm(np.percentile(allp, 99, 0) - np.percentile(allp, 1, 0)))
    spacing = float(np.median(cKDTree(clouds["start"]).query(clouds["start"][:2000], k=2)[0][:, 1]))
    tol = max(3 * spacing, 0.004 * extent)
    # A lifted feature match is only as good as one pixel's footprint (1-1.5 cm at 128 px), far
    # coarser than the fused cloud's spacing: thresholds on matches use this.
    footprint = float(np.median([np.median(v.depth[v.mask & (v.depth > 0)]) / v.camera.K[0, 0]
                                 for s in STATES for v in capture.train(s) if (v.mask & (v.depth > 0)).any()]))
    match_tol = max(tol, MATCH_PIXELS * footprint)
    other = {"start": "end", "end": "start"}
    moved = {}
    for s in STATES:
        same, through = free_space_votes(clouds[s], capture.train(other[s]), tol)
        moved[s] = (through >= 2) & (through > same)
    n_moved = {s: int(moved[s].sum()) for s in STATES}
    if min(n_moved.values()) < MIN_CLUSTER_POINTS:
        raise CaptureError(capture.root, "no part moved between the two states (the object is one rigid part); "
                                         "twin needs a moving part, or give --masks")

    # Lifted matches between the states help find each cluster's motion.
    def tv(state):
        out = []
        for i, v in enumerate(capture.train(state)):
            t = lambda a, dt=torch.float32: torch.as_tensor(np.ascontiguousarray(a), dtype=dt)
            out.append(TrainView(state, i, t(v.rgb), t(v.mask, torch.bool), t(v.depth),
                                 t(np.where(v.mask, 0, -1), torch.int64), t(v.camera.w2c), t(v.camera.K), v.camera))
        return out

    matches = match_states(tv("start"), tv("end"), k=3)
    start_tree = cKDTree(clouds["start"])
    end_tree = cKDTree(clouds["end"])
    min_size = max(MIN_CLUSTER_POINTS, int(MIN_CLUSTER_FRACTION * len(clouds["start"])))
    moved_start, moved_end = clouds["start"][moved["start"]], clouds["end"][moved["end"]]
    motions = find_motions(moved_start, moved_end, matches, tol, extent, min_size, rng, match_tol=match_tol)
    if len(motions) == 1:
        raise CaptureError(capture.root, "no moving region could be registered between the two states; give --masks")
    # Label every start point by the motion explaining it, smoothed; end points by the inverse motions.
    labels_pts = {}
    for s, tree_other, mots in (("start", end_tree, motions),
                                ("end", start_tree, [_inverse(m) for m in motions])):
        P = clouds[s]
        cost = _explain(P, tree_other, mots, cap=10 * tol)
        _, nbr = cKDTree(P).query(P, k=9)
        lab = _smooth(cost.argmin(1), cost, nbr[:, 1:], SMOOTH_ITERS)
        labels_pts[s] = lab
    # Drop motions that ended with too few points in either state (they explained nothing of their own).
    keep = [k for k in range(len(motions)) if k == 0 or
            min((labels_pts[s] == k).sum() for s in STATES) >= min_size]
    remap = {k: i for i, k in enumerate(keep)}
    out = {}
    for s in STATES:
        lab = np.array([remap.get(k, 0) for k in labels_pts[s]])
        tree = cKDTree(clouds[s])
        views = []
        for v, (p, pix) in zip(capture.train(s), lifted[s]):
            img = np.full(v.depth.shape, -1, np.int32)
            if len(p):
                _, nn = tree.query(p, k=5)
                votes = lab[nn]
                img[pix[:, 0], pix[:, 1]] = np.stack([(votes == k).sum(1) for k in range(len(keep))], 1).argmax(1)
            views.append(img)
        out[s] = views
    notes = ["parts found from the motion between the two states (no masks); parts that did not move "
             "cannot be told apart from the static base"]
    return PartLabels(labels=out, n_parts=len(keep), source="motion", static=0, notes=notes)


def _same_motion(a: PartMotion, b: PartMotion, at: np.ndarray, tol: float) -> bool:
    return (geodesic_angle(a.R, b.R) < np.radians(SAME_MOTION_DEG)
            and np.linalg.norm(a.R @ at + a.T - (b.R @ at + b.T)) < 2 * tol)


def find_motions(moved_start: np.ndarray, moved_end: np.ndarray, matches, tol: float, extent: float,
                 min_size: int, rng: np.random.Generator, max_parts: int = 24, rounds: int = 4,
                 match_tol: float | None = None) -> list[PartMotion]:
    """The identity (the static base) and the rigid motions of the moved regions, start -> end.

    Multi-model fitting: candidate motions come from sequential RANSAC on the lifted matches that
    start on moved points, and from registering small spatial clusters of moved points; then each
    moved point is assigned to the candidate that moves it closest to the other state's surface
    (smoothed over neighbours), every candidate is refitted by ICP on its points, candidates left
    with too few points are dropped and alike ones merged, for a few rounds. ``tol`` (m) bounds
    point-to-surface distances, ``match_tol`` (m, default ``tol``) those of lifted matches.
    """
    match_tol = tol if match_tol is None else match_tol
    from recon.motion_init import _icp, ransac_rigid

    identity = PartMotion(np.eye(3), np.zeros(3), 1.0, 0.0, 0)
    cands: list[PartMotion] = []
    p = q = np.zeros((0, 3))
    if len(matches):
        on_moved = np.isfinite(cKDTree(moved_start).query(matches.p, distance_upper_bound=tol)[0])
        p, q = matches.p[on_moved], matches.q[on_moved]
    mp_, mq_ = p.copy(), q.copy()
    while len(p) >= 5 and len(cands) < 3 * max_parts:
        R, t, inl = ransac_rigid(p, q, threshold=0.6 * match_tol, rng=rng)
        if inl.sum() < 5:
            break
        cands.append(PartMotion(R, t, 0.0, 0.0, int(inl.sum())))
        p, q = p[~inl], q[~inl]

    def support(m: PartMotion) -> int:
        """Matches on moved points that the motion carries to their partner (the check symmetric
        parts need: a box flipped by 180 degrees fits the other state's points, not the matches)."""
        return int((np.linalg.norm(mp_ @ m.R.T + m.T - mq_, axis=1) < match_tol).sum()) if len(mp_) else 0

    if not cands:  # no usable matches: register the moved regions on their own
        for cl in _clusters(moved_start, 2.5 * tol, min_size)[:max_parts]:
            cands.append(estimate_part_motion({"start": moved_start[cl], "end": moved_end}, "start", "end", None,
                                              extent, rng))
    if not cands:
        return [identity]
    end_tree = cKDTree(moved_end)
    _, nbr = cKDTree(moved_start).query(moved_start, k=9)
    voxel = max(extent / 200.0, 0.003)
    models = cands
    for _ in range(rounds):
        cost = _explain(moved_start, end_tree, models, cap=3 * tol)
        lab = _smooth(cost.argmin(1), cost, nbr[:, 1:], SMOOTH_ITERS)
        refit = []
        for k, m in enumerate(models):
            pts = moved_start[lab == k]
            if len(pts) < min_size:
                continue
            T0 = np.eye(4)
            T0[:3, :3], T0[:3, 3] = m.R, m.T
            T, fit, rmse = _icp(pts, moved_end, T0, 2 * voxel, voxel)
            nm = PartMotion(T[:3, :3].copy(), T[:3, 3].copy(), fit, rmse, m.n_matches)
            if not any(_same_motion(nm, o, pts.mean(0), tol) for o in refit):
                refit.append(nm)
        if not refit:
            return [identity]
        models = refit
    cost = _explain(moved_start, end_tree, models, cap=3 * tol)
    lab = _smooth(cost.argmin(1), cost, nbr[:, 1:], SMOOTH_ITERS)
    need = 3 if len(mp_) else 0
    final = [m for k, m in enumerate(models)
             if (lab == k).sum() >= min_size and m.fitness >= 0.3 and support(m) >= need]
    return [identity] + [m for m in final if not _same_motion(m, identity, moved_start.mean(0), tol)][:max_parts]


def _inverse(m: PartMotion) -> PartMotion:
    return PartMotion(m.R.T, -m.R.T @ m.T, m.fitness, m.rmse, m.n_matches)

