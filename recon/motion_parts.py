"""Parts found from the two states alone, with no masks: what moved, and how.

Multi-model rigid fitting over both states' fused depth, the part count decided by the data:

1. Each state's depth is fused into a point cloud (start S, end E; same world frame). Under a
   motion a point is *consistent* (point-to-plane distance to the other state's surface within a
   tolerance calibrated on the static points), *contradicted* (carried where the other state's
   views see through) or *unknown* (carried out of their sight).
2. Candidate motions: the identity (the static base), sequential RANSAC on lifted SIFT matches
   S -> E, and ICP of small patches of moved points; a fit that turns by under SLIDE_DEG is redone
   as a pure translation, one that turns by more is refitted as a turn about a line (a joint
   slides or turns about a line; it does not screw).
3. A greedy cover over the candidates' soft fits chooses the motions; then, repeatedly, every
   point is labelled by region growing (:func:`_grow`, seeds shared between the states), each
   motion is refitted on its labelled points where that raises their soft fit (ICP alone settles
   between two drawers whose points share a label), a slide is also tried along a neighbouring
   slide's direction (a drawer's front alone leaves its sideways component free), a turn is
   polished on its soft fit, and once the fits settle the motion whose own points lose least when
   another motion carries them is dropped while that loss (counted beyond NEED_MARGIN per point)
   is under half a part's worth. Motions that move no point of the object apart by the tolerance
   are one. No angle threshold merges motions: two doors on one hinge opening 38.9 and 37.1
   degrees stay two parts, because at their far edges the other door's motion misses by
   centimetres.
4. Moved points nothing explains yet are clustered and each cluster registered on its own; new
   motions go back to 3.
5. A piece of a label (points apart by more than SPLIT_GAP, or across a colour edge) that another
   motion fits clearly better takes that motion's label; other pieces of one motion's label
   become separate parts (drawers opening by the same amount); points no region reached (seen in
   one state only) take the nearest reached point's label; the labels are rendered back into every
   view.

Colour enters twice, as chromaticity (shading scales a face's RGB, it does not change its
chromaticity): region growing pays dearly to cross a colour edge, and a colour edge splits one
motion's label. Parts that share a colour, touch and move alike (two identical drawers opened by
the same amount) stay one part: nothing in two RGB-D states tells them apart; open them by
different amounts.

Parts that did not move between the states cannot be told apart from the base; the note in the
returned labels says so.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import minimum_filter
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from recon.labels import PartLabels
from recon.motion_init import (PartMotion, icp, translation_fit, estimate_part_motion, hinge_axis, hinge_fit,
                               ransac_rigid)
from twin.capture import STATES, Capture, View
from twin.errors import CaptureError

MIN_CLUSTER_FRACTION = 0.01  # of a state's points: fewer explained points than this is not a part
MIN_CLUSTER_POINTS = 60
MAX_POINTS = 60000
MATCH_PIXELS = 1.5  # lifted matches agree with a motion within this many pixel footprints
MATCH_VOTES = 3  # lifted matches in a motion's region that back another motion and none back it: it goes
FIT_TOL_P90 = 2.0  # a point fits a motion within this many times the static points' 90th-percentile residual
MIN_FIT_TOL = 0.003  # m
SPLIT_GAP = 0.02  # m: pieces of one motion's points further apart than this are separate parts
SLIDE_DEG = 5.0  # a refit turning by less than this is redone as a pure translation
MAX_PITCH = 0.1  # of the object's extent: a turn shifting further along its axis is no joint's
NEED_MARGIN = 0.1  # of a point's soft fit: smaller losses are one part's fits differing in precision
POLISH_EVALS = 400  # Nelder-Mead evaluations of a turn's soft fit (each a nearest-neighbour query of its points)
POLISH_POINTS = 4000  # per state: a turn's soft fit is polished on at most this many of its points
RIDGE_STEPS = 60  # a turn's line is scanned along its part's flat ridge in slides of 1/this of its width
POLISH_GAIN = 0.05  # of a part's worth of points: a polished turn that gains less soft fit is not taken
FACING_DEG = 120.0  # a point whose normal is further than this from its landing point's lands on the surface's back
FACING_COS = float(np.cos(np.radians(FACING_DEG)))
FACING_K = 8  # nearest points searched for one that faces a point's way
GRAZING_COS = 0.25  # a face seen at a smaller cosine than this to its normal has no side for the facing test
SNAP_DEG = 20.0  # a slide within this of another slide's direction is also tried along that direction
TEXTURE_SCALE = 0.02  # region growing: a step costs (1 + (mismatch / this)^2) times its length
CREASE = 10.0  # region growing: an edge across a 90-degree crease costs 1 + CREASE times its length
COLOUR_EDGE = 1e6  # region growing: an edge across a colour edge costs 1 + COLOUR_EDGE times its length
COLOUR_P90 = 5.0  # a colour edge: chromaticity steps over this many times the 90th percentile of all steps
MIN_COLOUR_STEP = 0.02  # chromaticity (r, g, b) / (r + g + b); sensor noise alone stays well under this
CROSS_CHECKS = 2  # relabelling rounds in which each state's labels constrain the other's
ROUNDS = 12  # label-and-refit-or-drop rounds per motion selection
PASSES = 3  # outer passes adding motions for moved points nothing explains
OTHER = {"start": "end", "end": "start"}


def _fuse(views: list[View], rng: np.random.Generator, max_points: int
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple]]:
    """(M,3) world points of every view's object pixels (subsampled to ``max_points``), their (M,3)
    RGB in [0, 1], (M,3) the centre of the camera that saw each, and each view's lifted (points, pixels)."""
    lifted = [v.points(v.mask) for v in views]
    P = np.vstack([p for p, _ in lifted])
    C = np.vstack([v.rgb[pix[:, 0], pix[:, 1]] for v, (_, pix) in zip(views, lifted)]).astype(np.float64)
    E = np.vstack([np.broadcast_to(v.camera.center, p.shape) for v, (p, _) in zip(views, lifted)])
    if len(P) > max_points:
        sel = rng.choice(len(P), max_points, replace=False)
        P, C, E = P[sel], C[sel], E[sel]
    return P, C, E, lifted


def chromaticity(rgb: np.ndarray) -> np.ndarray:
    """(M,3) chromaticity (r, g, b) / (r + g + b) of (M,3) RGB: shading scales all three channels
    alike, so a face keeps its chromaticity where its brightness changes."""
    return rgb / np.maximum(rgb.sum(1, keepdims=True), 1e-3)


def depth_windows(views: list[View]) -> list[np.ndarray]:
    """Per view, (H,W) the nearest object depth (m) in each pixel's 3x3 window (inf where there is
    none): what :func:`free_space_votes` compares with."""
    return [minimum_filter(np.where(v.mask & (v.depth > 0), v.depth, np.inf), size=3, mode="nearest")
            for v in views]


def free_space_votes(points: np.ndarray, views: list[View], tol: float,
                     windows: list[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(M,) counts of views of the other state that see ``points`` in place, and that see through them
    (background at the point's pixel, or depth beyond it).

    Depth sees through a point only where every pixel around the one it projects to (3x3) sees
    further: a face seen at a grazing angle spans centimetres of depth within a pixel (table 5p
    s2: the underside of the drawers' cabinet, seen from below at a slant, had 47 % and 77 % of
    its points "seen through" by the other state's views, so they were taken for moving and
    joined the drawers' labels; every static point was seen through by 4 views on average in
    storage 4p s1, by none with the window). ``windows``: :func:`depth_windows` of ``views``, if
    already computed.
    """
    windows = windows if windows is not None else depth_windows(views)
    same = np.zeros(len(points), np.int32)
    through = np.zeros(len(points), np.int32)
    for v, near in zip(views, windows):
        uv, z = v.camera.project(points)
        H, W = v.depth.shape
        j, i = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
        inside = (i >= 0) & (i < H) & (j >= 0) & (j < W) & (z > 0)
        idx = np.nonzero(inside)[0]
        i, j, z = i[idx], j[idx], z[idx]
        d = v.depth[i, j]
        same[idx[(d > 0) & (np.abs(d - z) < tol)]] += 1
        w = near[i, j]
        through[idx[~v.mask[i, j] | (np.isfinite(w) & (w > z + tol))]] += 1
    return same, through


def _clusters(points: np.ndarray, radius: float, min_size: int, chroma: np.ndarray | None = None,
              colour_tol: float = np.inf) -> list[np.ndarray]:
    """Index arrays of the spatially connected groups of ``points`` (largest first, >= min_size);
    with (N,3) ``chroma``, neighbours whose chromaticity differs by over ``colour_tol`` are not linked."""
    if len(points) == 0:
        return []
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    if chroma is not None:
        pairs = pairs[np.linalg.norm(chroma[pairs[:, 0]] - chroma[pairs[:, 1]], axis=1) <= colour_tol]
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points), len(points)))
    n, comp = connected_components(g, directed=False)
    sizes = np.bincount(comp, minlength=n)
    return [np.nonzero(comp == c)[0] for c in np.argsort(-sizes) if sizes[c] >= min_size]


def _contradicted(same: np.ndarray, through: np.ndarray) -> np.ndarray:
    """The other state's views see through a point (free space or background) more than they see it."""
    return (through >= 2) & (through > same)


def _seeds(cost: np.ndarray, contra: np.ndarray, land: np.ndarray, contra_other: np.ndarray, nbr: np.ndarray,
           tol: float) -> np.ndarray:
    """(M, K) seeds: points consistent with one motion and contradicted under every other, here or
    where that motion carries them in the other state; most of whose neighbours ``nbr`` (M, k)
    agree.

    Under motion k a point is *consistent* (cost < ``tol``: it lands on the other state's
    surface), *contradicted* (it lands where the other state's views see through) or *unknown*
    (it lands out of their sight). ``land`` (M, K) is the index of the other state's point each
    motion carries a point onto and ``contra_other`` (M_o, K) the other state's contradictions: if
    motion k is the point's, the point it lands on is the same piece of surface seen in the other
    state, and a motion contradicted there is ruled out too. Of three drawers on one axis, the
    middle one's front moved by the shorter slide lands behind its end pose, hidden, and only its
    end pose moved back by that slide lands in free space (storage 5p s2: no seed, so its region
    went to its neighbours).
    """
    M, K = cost.shape
    cons = cost < tol
    best = cost.argmin(1)
    rows = np.arange(M)
    against = contra | contra_other[land[rows, best]]
    against[rows, best] = False
    unique = cons[rows, best] & (cons.sum(1) == 1) & (against.sum(1) == K - 1) & ~contra[rows, best]
    seed = unique & ((unique[nbr] & (best[nbr] == best[:, None])).mean(1) >= 0.5)
    out = np.zeros((M, K), bool)
    out[np.nonzero(seed)[0], best[seed]] = True
    return out


def _normals(points: np.ndarray, nbr: np.ndarray) -> np.ndarray:
    """(M, 3) unit normals (sign arbitrary) from the (M, k) nearest neighbours' covariance."""
    local = points[nbr] - points[nbr].mean(1, keepdims=True)
    return np.linalg.eigh(np.einsum("mki,mkj->mij", local, local))[1][:, :, 0]


def _edge_weights(nbr: np.ndarray, dist: np.ndarray, normals: np.ndarray, colour_edge: np.ndarray) -> np.ndarray:
    """(M, k) lengths of the neighbour graph's edges for region growing (``nbr``/``dist`` (M, k+1)
    from a kNN query, self first), stretched where the edge leaves its surface or its colour
    (``colour_edge`` (M, k) flags).

    An edge across a crease (normals apart), a gap (much longer than the local spacing) or a colour
    edge costs more than its length: a part then grows along its own faces before it jumps to a
    face of another part that happens to touch, e.g. a drawer's side wall where it leaves the
    cabinet, or the inside of the next drawer, which the slide of each drawer fits alike.
    """
    d = dist[:, 1:]
    bend = 1.0 - np.abs(np.einsum("mi,mki->mk", normals, normals[nbr[:, 1:]]))
    spacing = np.median(d[:, 0])
    return (np.maximum(d, 1e-6) * (1.0 + CREASE * bend) * (1.0 + (d / spacing) ** 2)
            * (1.0 + COLOUR_EDGE * colour_edge))


def _grow(cost: np.ndarray, contra: np.ndarray, seeds: np.ndarray, nbr: np.ndarray,
          dist: np.ndarray, texture: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M,) labels and (M,) reached flags by region growing from (M, K) ``seeds``.

    Every motion grows from its seeds over the neighbour graph (``nbr`` (M, k) indices, ``dist``
    (M, k) metres) through points it does not contradict, and a point takes the motion that
    reaches it first. Without this, a face that two motions both explain (the bottom of a drawer
    sliding along itself) goes to whichever fits its points a millimetre better. A step costs more
    where the motion carries the texture onto a different texture (``texture`` (M, K) mismatch):
    the geometry of a drawer's bottom fits every drawer's slide, its texture only its own.
    Points no seed reaches keep their cheapest motion, unreached.
    """
    M, K = cost.shape
    rows = np.repeat(np.arange(M), nbr.shape[1])
    cols, w = nbr.ravel(), np.maximum(dist.ravel(), 1e-6)
    reach = np.full((M, K), np.inf)
    for k in range(K):
        src = np.nonzero(seeds[:, k])[0]
        if len(src) == 0:
            continue
        on = ~contra[rows, k] & ~contra[cols, k]
        wk = w * (1.0 + ((texture[rows, k] + texture[cols, k]) / (2 * TEXTURE_SCALE)) ** 2)
        g = coo_matrix((wk[on], (rows[on], cols[on])), shape=(M, M)).tocsr()
        reach[:, k] = dijkstra(g, directed=False, indices=src, min_only=True)
    labels = reach.argmin(1)
    reached = np.isfinite(reach.min(1))
    labels[~reached] = cost.argmin(1)[~reached]
    return labels, reached


def _inverse(m: PartMotion) -> PartMotion:
    return PartMotion(m.R.T, -m.R.T @ m.T, m.fitness, m.rmse, m.n_matches)


def _as_matrix(m: PartMotion) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = m.R, m.T
    return T


IDENTITY = PartMotion(np.eye(3), np.zeros(3), 1.0, 0.0, 0)


def _hinged(m: PartMotion, max_pitch: float) -> PartMotion:
    """``m`` as a turn about a fixed line if it turns by over SLIDE_DEG and shifts by over
    ``max_pitch`` (m) along its rotation axis: that shift removed (a revolute joint does not screw).

    A rigid fit may carry one door onto its identical neighbour above it, a 26-degree turn with a
    30-cm shift along the hinge (storage 7p s0: each of two stacked doors' points fitted, 78 and
    58 %, by the motion that carries it onto the other door's end pose). Without the shift such a
    fit carries nothing onto anything. Smaller shifts are left alone: they are the noise of the
    fitted axis's direction, which a hinge line 20 cm off the origin turns into centimetres (a
    laptop lid's 41.5-degree fits shift by up to 2.6 cm along their axes; removing that moves the
    lid by as much).
    """
    if m.angle_deg <= SLIDE_DEG:
        return m
    axis = hinge_axis(m.R, m.T)[1]
    if abs(m.T @ axis) <= max_pitch:
        return m
    return PartMotion(m.R, m.T - (m.T @ axis) * axis, m.fitness, m.rmse, m.n_matches)


class _Scene:
    """Both states' fused clouds with their trees and neighbour graphs, and the thresholds."""

    def __init__(self, clouds: dict[str, np.ndarray], rgb: dict[str, np.ndarray], views: dict[str, list[View]],
                 tol: float, match_tol: float, extent: float, min_size: int, matches,
                 moved: dict[str, np.ndarray] | None = None, eyes: dict[str, np.ndarray] | None = None):
        """``moved``: per state (M_s,) flags where the identity is contradicted, if already known
        (:meth:`contradicted` of IDENTITY, which then needs no free-space pass of its own).
        ``eyes``: per state (M_s,3) centre of the camera each point was seen from, which orients the
        normals outward; without them normals are unoriented and a point may land on either side
        of a surface."""
        self.views = views
        self.windows = {s: depth_windows(views[s]) for s in STATES}
        self._evidence: dict[tuple, tuple] = {}
        if moved is not None:
            self._evidence[("contra", id(IDENTITY))] = (IDENTITY, moved)
        self.clouds, self.tol, self.match_tol, self.extent, self.min_size = clouds, tol, match_tol, extent, min_size
        self.trees = {s: cKDTree(clouds[s]) for s in STATES}
        knn = {s: self.trees[s].query(clouds[s], k=9) for s in STATES}
        self.nbr = {s: knn[s][1][:, 1:] for s in STATES}
        self.normals = {s: _normals(clouds[s], knn[s][1]) for s in STATES}
        # Outward normals where the camera saw the face well enough to tell its side (zero where
        # it did not: a grazing view's sign is a coin toss), for the facing test of _landing.
        # Without eyes every side is unknown: zero normals never fail the test.
        self.facing = {s: np.zeros_like(clouds[s]) for s in STATES}
        if eyes is not None:
            for s in STATES:
                view = eyes[s] - clouds[s]
                cos = np.einsum("mi,mi->m", self.normals[s], view) / np.maximum(np.linalg.norm(view, axis=1), 1e-9)
                self.facing[s] = self.normals[s] * (np.sign(cos) * (np.abs(cos) > GRAZING_COS))[:, None]
        # Texture relative to its neighbourhood: shading changes with a face's orientation, the
        # ratio does not.
        grey = {s: rgb[s].mean(1) for s in STATES}
        self.texture = {s: grey[s] / np.maximum(grey[s][knn[s][1]].mean(1), 1e-3) for s in STATES}
        self.spacing = {s: float(np.median(knn[s][0][:, 1])) for s in STATES}
        # Colour edges: chromaticity steps far above the sensor's noise between neighbours (most
        # neighbours lie on one part, so the steps' 90th percentile measures that noise).
        self.chroma = {s: chromaticity(rgb[s]) for s in STATES}
        step = {s: np.linalg.norm(self.chroma[s][:, None] - self.chroma[s][self.nbr[s]], axis=2) for s in STATES}
        self.colour_tol = max(MIN_COLOUR_STEP, COLOUR_P90 * float(np.percentile(np.concatenate(
            [step[s].ravel() for s in STATES]), 90)))
        self.nbr_dist = {s: _edge_weights(knn[s][1], knn[s][0], self.normals[s], step[s] > self.colour_tol)
                         for s in STATES}
        # How far a point that did not move lies from the other state's surface: the noise floor.
        self.fit_tol = tol
        static = self.fit(IDENTITY)["start"][0]
        near = static < tol
        if near.sum() >= min_size:
            self.fit_tol = float(np.clip(FIT_TOL_P90 * np.percentile(static[near], 90), MIN_FIT_TOL, tol))
        self.matches = matches
        self.voxel = max(extent / 200.0, 0.003)

    def fit(self, m: PartMotion) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per state, (M_s,) cost (m, capped: point-to-plane distance to the other state's surface),
        (M_s,) index of the nearest other-state point and (M_s,) texture mismatch there (mean over
        the point's neighbours of the relative grey difference) of motion ``m`` (start points moved
        forward onto the end state, end points moved back)."""
        key = ("fit", id(m))
        if key not in self._evidence:
            out = {}
            for s, mot in (("start", m), ("end", _inverse(m))):
                o = OTHER[s]
                cost, idx = self._landing(o, self.clouds[s] @ mot.R.T + mot.T)
                texture = np.abs(self.texture[s] - self.texture[o][idx])[self.nbr[s]].mean(1)
                out[s] = (cost, idx, texture)
            self._evidence[key] = (m, out)  # the motion is kept so that its id is not reused
        return self._evidence[key][1]

    def _landing(self, o: str, x: np.ndarray, n: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(N,) cost (m, capped at 3 tol) of the (N,3) points ``x`` against state ``o``'s surface and
        (N,) the index of the point of ``o`` each lands on.

        Given (N,3) outward normals ``n`` (:attr:`facing`, moved with the points; zero: side
        unknown), a point lands only on a surface that faces its way (normals within FACING_DEG):
        a door slab shifted by its thickness puts its front face on the plane of its back face,
        which point-to-plane distances alone cannot tell from the door's turn (storage 6p s1: a
        turn 4.6 cm off the hinge line fitted as well as the true one). A point whose nearest
        neighbour faces the other way takes the cheapest of its FACING_K nearest that faces its
        way: by a thin part's edge the nearest may lie on the other face. Only the polish of a
        turn (:meth:`polish_turn`) asks for this; see there.
        """
        cap = 3 * self.tol
        d, idx = self.trees[o].query(x, distance_upper_bound=cap)
        cost, idx = self._plane_cost(o, x, d, idx)
        if n is not None:
            back = np.nonzero(np.einsum("mi,mi->m", n, self.facing[o][idx]) < FACING_COS)[0]
            if len(back):
                dk, ik = self.trees[o].query(x[back], k=FACING_K, distance_upper_bound=cap)
                ck, ik = self._plane_cost(o, np.repeat(x[back], FACING_K, 0), dk.ravel(), ik.ravel())
                ck, ik = ck.reshape(dk.shape), ik.reshape(dk.shape)
                facing = np.einsum("mi,mki->mk", n[back], self.facing[o][ik]) >= FACING_COS
                ck = np.where(facing, ck, cap)
                j = ck.argmin(1)
                rows = np.arange(len(back))
                cost[back], idx[back] = ck[rows, j], ik[rows, j]
        return cost, idx

    def _plane_cost(self, o: str, x: np.ndarray, d: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,) cost (m, capped at 3 tol) of the (N,3) points ``x`` against their (N,) nearest points
        ``idx`` of state ``o`` at (N,) distances ``d`` (inf: none within the cap), and the indices
        clipped to valid ones."""
        cap = 3 * self.tol
        idx = np.minimum(idx, len(self.clouds[o]) - 1)
        # Point-to-plane: the sampling of the other state's surface does not count as error,
        # except beyond its edge (a nearest point further than the sampling allows).
        plane = np.abs(np.einsum("mi,mi->m", x - self.clouds[o][idx], self.normals[o][idx]))
        cost = np.maximum(plane, d - 2 * self.spacing[o])
        return np.where(np.isfinite(d), np.minimum(cost, cap), cap), idx

    def contradicted(self, m: PartMotion) -> dict[str, np.ndarray]:
        """Per state (M_s,) flags: ``m`` carries the point where the other state's views see through."""
        key = ("contra", id(m))
        if key not in self._evidence:
            out = {}
            for s, mot in (("start", m), ("end", _inverse(m))):
                moved = self.clouds[s] @ mot.R.T + mot.T
                out[s] = _contradicted(*free_space_votes(moved, self.views[OTHER[s]], self.tol, self.windows[OTHER[s]]))
            self._evidence[key] = (m, out)
        return self._evidence[key][1]

    def costs(self, models: list[PartMotion]) -> dict[str, np.ndarray]:
        """(M_s, K) costs per state."""
        return {s: np.stack([self.fit(m)[s][0] for m in models], 1) for s in STATES}

    def _label(self, models: list[PartMotion]) -> tuple[dict, dict, dict]:
        """Per state, (M_s, K) costs, (M_s,) labels and (M_s,) reached flags.

        Seeds are shared between the states: a point consistent with motion k whose landing point
        in the other state is a seed of k is a seed too. That is what gives a cabinet's top face,
        which a drawer's slide maps onto itself, to the base: in the state where the drawer is
        further in, the face's front strip moved outward lands in free space.
        """
        cost = self.costs(models)
        contra = {s: np.stack([self.contradicted(m)[s] for m in models], 1) for s in STATES}
        land = {s: np.stack([self.fit(m)[s][1] for m in models], 1) for s in STATES}
        texture = {s: np.stack([self.fit(m)[s][2] for m in models], 1) for s in STATES}
        cons = {s: cost[s] < self.fit_tol for s in STATES}
        lab, reached, prev = {}, {}, None
        for _ in range(1 + CROSS_CHECKS):
            block = dict(contra)
            if prev is not None:
                # A motion may not carry a point onto a point the other state gives to another motion.
                K = len(models)
                block = {s: contra[s] | (cons[s] & (prev[OTHER[s]][land[s]] != np.arange(K)[None, :]))
                         for s in STATES}
            own = {s: _seeds(cost[s], block[s], land[s], block[OTHER[s]], self.nbr[s], self.fit_tol) for s in STATES}
            for s in STATES:
                seeds = own[s].copy()
                for k in range(len(models)):
                    seeds[:, k] |= cons[s][:, k] & own[OTHER[s]][land[s][:, k], k]
                seeds[seeds.sum(1) > 1] = False
                lab[s], reached[s] = _grow(cost[s], block[s], seeds, self.nbr[s], self.nbr_dist[s], texture[s])
            prev = {s: lab[s].copy() for s in STATES}
        return cost, lab, reached

    def assign(self, models: list[PartMotion]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Per state, (M_s, K) costs and (M_s,) labels."""
        cost, lab, _ = self._label(models)
        return cost, lab

    def final_labels(self, models: list[PartMotion]) -> dict[str, np.ndarray]:
        """Per state (M_s,) labels; points no motion's region reaches take the nearest reached point's."""
        _, lab, reached = self._label(models)
        for s in STATES:
            if reached[s].any() and (~reached[s]).any():
                _, nn = cKDTree(self.clouds[s][reached[s]]).query(self.clouds[s][~reached[s]])
                lab[s][~reached[s]] = lab[s][reached[s]][nn]
        return lab

    def match_support(self, m: PartMotion, near: np.ndarray) -> int:
        """Lifted matches starting near the start points ``near`` (N,3) that ``m`` carries to their partner."""
        return self.match_supports([m], near)[0]

    def match_supports(self, models: list[PartMotion], near: np.ndarray) -> list[int]:
        """:meth:`match_support` of each of ``models`` in one region (its matches found once)."""
        if len(self.matches) == 0 or len(near) == 0:
            return [0] * len(models)
        on = np.isfinite(cKDTree(near).query(self.matches.p, distance_upper_bound=self.tol)[0])
        p, q = self.matches.p[on], self.matches.q[on]
        return [int((np.linalg.norm(p @ m.R.T + m.T - q, axis=1) < self.match_tol).sum()) for m in models]

    def refit(self, m: PartMotion, start_pts: np.ndarray, end_pts: np.ndarray) -> PartMotion:
        """ICP of the (N,3) start points onto the (N',3) end points from ``m``.

        A fit that turns by under SLIDE_DEG is redone as a pure translation: a part slides or it
        turns by a visible angle. A drawer's few points (its front, and long faces that slide along
        themselves) leave a rigid fit free to tilt by a degree or two, and on points of two drawers
        that slide different lengths a small turn fits both at once, a blur that is neither. A
        turn is refitted as a turn about a line (:func:`hinge_fit`): joints do not screw.
        """
        if len(start_pts) < 10 or len(end_pts) < 10:
            return m
        T, fit, rmse = icp(start_pts, end_pts, _as_matrix(m), 2 * self.voxel, self.voxel)
        rigid = PartMotion(T[:3, :3].copy(), T[:3, 3].copy(), fit, rmse, m.n_matches)
        if rigid.angle_deg > SLIDE_DEG:
            R, t, fit, rmse = hinge_fit(start_pts, end_pts, rigid.R, rigid.T, 2 * self.voxel, self.voxel)
            return PartMotion(R, t, fit, rmse, m.n_matches)
        c = start_pts.mean(0)
        t_fit, t_rmse, t = translation_fit(start_pts, end_pts, m.R @ c + m.T - c, 2 * self.voxel, self.voxel)
        return PartMotion(np.eye(3), t, t_fit, t_rmse, m.n_matches)

    def point_fit(self, m: PartMotion, s: str) -> np.ndarray:
        """(M_s,) soft fit of state ``s``'s points under ``m``: 1 - (cost / fit_tol)^2, 0 beyond
        fit_tol. A precise motion scores higher than a blurred one that is still within tolerance."""
        return self._soft(self.fit(m)[s][0])

    def _soft(self, cost: np.ndarray) -> np.ndarray:
        return np.clip(1.0 - (cost / self.fit_tol) ** 2, 0.0, None)

    def polish_turn(self, m: PartMotion, sel: dict[str, np.ndarray]) -> PartMotion:
        """The turn ``m`` moved to the turn about a line of the largest :meth:`soft_fit` on the
        points ``sel`` (per state (M_s,) flags) nearby, by Nelder-Mead over the rotation (3) and the
        line's position (2), from steps of a degree and a centimetre.

        ICP on a flat door settles degrees off: its face fits any turn that keeps the face's plane,
        and point-to-plane distances do not see the door's edges overhang. The soft fit does (a
        point beyond the other state's edge costs its distance), so its maximum is the door's turn
        (storage 5p s1: ICP 33.7 deg with the axis 4 deg from vertical even on the door's own
        points, soft fit 0.37 per point; this 31.06 deg, true 31.02, soft fit 0.69).

        Here, and only here, a point lands only on a face that faces its way (:meth:`_landing`):
        the soft fit of a door slab also peaks where the turn shifts it by its own thickness (front
        face on the back face's plane; storage 6p s1, hinge 4.6 cm off), and the polish, which
        decides where the hinge line lies, must not settle there. Everywhere else the evidence
        stays unoriented: with the test in every fit the selection took another path on storage
        7p s1 (three drawers under one slide, a door lost), although the true motions' fits
        changed by under 0.3 %.
        """
        # Every k-th point, at most POLISH_POINTS per state: the sum scaled back estimates the
        # soft fit of all of them at a fraction of the cost.
        idx = {s: np.nonzero(sel[s])[0] for s in STATES}
        if min(len(idx[s]) for s in STATES) < 10:
            return m
        step = {s: max(1, -(-len(idx[s]) // POLISH_POINTS)) for s in STATES}
        pts = {s: self.clouds[s][idx[s][:: step[s]]] for s in STATES}
        nrm = {s: self.facing[s][idx[s][:: step[s]]] for s in STATES}
        p0, u = hinge_axis(m.R, m.T)
        e1 = np.cross(u, np.eye(3)[int(np.argmin(np.abs(u)))])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        rv0 = Rotation.from_matrix(m.R).as_rotvec()

        def motion(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            R = Rotation.from_rotvec(rv0 + x[:3]).as_matrix()
            p = p0 + x[3] * e1 + x[4] * e2
            return R, p - R @ p

        def fits(x: np.ndarray) -> dict[str, np.ndarray]:
            """Per state the sampled points' soft fits under the turn moved by ``x``."""
            R, T = motion(x)
            forward = self._landing("end", pts["start"] @ R.T + T, nrm["start"] @ R.T)[0]
            back = self._landing("start", (pts["end"] - T) @ R, nrm["end"] @ R)[0]
            return {"start": self._soft(forward), "end": self._soft(back)}

        def loss(x: np.ndarray, fit: dict[str, np.ndarray] | None = None) -> float:
            fit = fits(x) if fit is None else fit
            return -float(sum(step[s] * fit[s].sum() for s in STATES))

        given = fits(np.zeros(5))
        before = -loss(np.zeros(5), given)
        x = self._ridge_scan(loss, before, pts["start"], given["start"], m.R, u, e1, e2)
        # A restart with a quarter of the steps: one Nelder-Mead run stalls on the flat ridge of a
        # door's face short of the optimum (5 mm at its far edge, where a restart gets to 1 mm).
        for scale, evals in ((1.0, POLISH_EVALS), (0.25, POLISH_EVALS // 2)):
            steps = scale * np.r_[np.full(3, np.radians(1.0)), np.full(2, 0.01)]
            res = minimize(loss, x, method="Nelder-Mead", options={
                "initial_simplex": np.vstack([x, x + np.diag(steps)]), "maxfev": evals, "xatol": 1e-4,
                "fatol": 0.5})
            x = res.x
        if -res.fun - before < POLISH_GAIN * self.min_size:
            return m
        R, T = motion(x)
        return PartMotion(R, T, m.fitness, m.rmse, m.n_matches)

    def _ridge_scan(self, loss, before: float, pts: np.ndarray, fits: np.ndarray, R: np.ndarray,
                    u: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
        """(5,) start of :meth:`polish_turn`'s search: the best of ``loss`` over hinge lines moved
        along the flat ridge of the turn's part, zero if none beats the line it has.

        Moving a turn's line by dp shifts what it carries by (I - R) dp. Along one direction of dp
        that shift lies in the part's own plane, across its width: a door slides along itself,
        which only its edges see. A local search from a line found centimetres out along that
        ridge climbs it a few points of soft fit at a time over dips, and stalls (storage 7p s0: a
        door's line 9 cm out, sliding it 3.1 cm; the soft fit on its label and the moved points
        around it 2295 there, 2457 at the true line, dips of 2277 between), so the line is first
        scanned along the ridge,
        sliding the part by up to a third of its width either way (that door: polished to 3 mm
        from the true line, IoU 0.88 -> 0.92).
        ``before``: the soft fit at the line given (-``loss`` at zero);
        ``pts``: (N,3) the part's start points (m); ``fits``: (N,) their soft fit under the turn,
        which weighs the part's width direction (the points given may take in a strip of a
        neighbour: storage 7p s0's door with a strip of drawers in it came out 49 deg off); ``R``: the
        turn; ``u``: its axis; ``e1``, ``e2``: the unit vectors ``loss``'s last two entries move the
        line along.
        """
        if fits.sum() <= 0:
            return np.zeros(5)
        w = fits / fits.sum()
        c = pts - w @ pts
        c -= np.outer(c @ u, u)
        width_dir = np.linalg.svd(c * np.sqrt(w)[:, None], full_matrices=False)[2][0]
        along = (c @ width_dir)[fits > 0]
        width = float(np.percentile(along, 95) - np.percentile(along, 5))
        basis = np.stack([e1, e2], 1)
        # Per metre of slide along the part's width in the end state, the line's move in (e1, e2).
        per_metre = np.linalg.solve(np.eye(2) - basis.T @ R @ basis, basis.T @ (R @ width_dir))
        step = max(self.spacing["start"], width / RIDGE_STEPS)
        slides = np.arange(-width / 3, width / 3 + step / 2, step)
        cands = [np.zeros(5)] + [np.r_[0.0, 0.0, 0.0, t * per_metre] for t in slides]
        scores = [-before] + [loss(x) for x in cands[1:]]
        return cands[int(np.argmin(scores))]

    def soft_fit(self, m: PartMotion, sel: dict[str, np.ndarray]) -> float:
        """Sum over both states of :meth:`point_fit` over the points ``sel`` (per state (M_s,) flags)."""
        return float(sum(self.point_fit(m, s)[sel[s]].sum() for s in STATES))

    def around(self, sel: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Per state (M_s,) flags: the points ``sel`` and the moved points (the identity is
        contradicted there) within SPLIT_GAP of them."""
        moved = self.contradicted(IDENTITY)
        out = {}
        for s in STATES:
            near = np.zeros(len(sel[s]), bool)
            if sel[s].any():
                d, _ = cKDTree(self.clouds[s][sel[s]]).query(self.clouds[s], distance_upper_bound=SPLIT_GAP)
                near = np.isfinite(d)
            out[s] = sel[s] | (near & moved[s])
        return out

    def refit_labelled(self, m: PartMotion, sel: dict[str, np.ndarray]) -> PartMotion:
        """``m`` refitted on the points ``sel`` (per state (M_s,) flags) it is given, or kept.

        ICP minimises squared residuals, so on a label that holds two parts (two drawers on one
        axis, 1 cm apart in their slides) it settles between them, or tilts to fit both: then
        neither part fits it any more. Of ``m`` and its refit, the one with the largest
        :meth:`soft_fit` on the labelled points wins; the exact motion of the part that holds most
        of them beats a blur of two. A turn is then polished (:meth:`polish_turn`) on the labelled
        points and the moved points around them (:meth:`around`): a door's label may hold only the
        part of it that the turn already fits.
        """
        new = self.refit(m, self.clouds["start"][sel["start"]], self.clouds["end"][sel["end"]])
        if 0.0 < m.angle_deg <= SLIDE_DEG:  # a blur or a tilted slide: not a motion to keep
            return new
        best = max([m, new], key=lambda c: self.soft_fit(c, sel))
        return self.polish_turn(best, self.around(sel)) if best.angle_deg > SLIDE_DEG else best


def _needed(scene: _Scene, models: list[PartMotion], lab: dict[str, np.ndarray]) -> np.ndarray:
    """(K,) how much fit each motion's own labelled points (``lab`` per state (M_s,) labels) lose,
    in the state where they lose less, when the best other motion carries them instead.

    Two motions a twentieth of a degree apart found for one door each keep hundreds of points that
    only they fit within the tolerance (points near its edge), yet either carries the other's
    points as well: nothing is lost. Two doors on one hinge line 2 degrees apart lose their far
    edges' fit; two drawers on one axis 6 mm apart lose their fronts'. A point's loss counts only
    beyond NEED_MARGIN: two fits of one laptop lid 0.1 degree apart differ by 0.02 in soft fit on
    average, which over its 19 000 points is a part's worth (312) though no point is lost.
    """
    K = len(models)
    out = np.full(K, np.inf)
    if K == 1:
        return out
    fit = {s: np.stack([scene.point_fit(m, s) for m in models], 1) for s in STATES}
    for k in range(K):
        for s in STATES:
            own = fit[s][lab[s] == k]
            gap = own[:, [k]] - np.delete(own, k, axis=1)
            gap = np.sign(gap) * np.clip(np.abs(gap) - NEED_MARGIN, 0.0, None)
            out[k] = min(out[k], gap.sum(0).min())
    return out


def _cover(scene: _Scene, cands: list[PartMotion]) -> list[PartMotion]:
    """Greedy cover: from the identity, add the candidate that adds the most fit no chosen motion
    gives (counted in the state where it adds less), while that is a part's worth of points.

    A point's fit under a motion is 1 - (cost / tol)^2 (0 beyond tol), so a precise motion beats a
    blurred one: one motion halfway between two drawers' fits both drawers within tol, but each
    drawer's own motion still adds what the blur misses. Cheap (nearest-neighbour costs only), so it
    sifts dozens of candidates; near-duplicates of a chosen motion add nothing. Among candidates
    within 10 % of the best gain the one the lifted matches back most is taken (a symmetric part's
    flip fits its points as well as its motion).
    """
    cands = [_hinged(m, MAX_PITCH * scene.extent) for m in cands]
    fit = {s: np.stack([scene.point_fit(m, s) for m in cands], 1) for s in STATES}
    chosen = [0]
    have = {s: fit[s][:, 0].copy() for s in STATES}
    while True:
        gain = np.min([np.clip(fit[s] - have[s][:, None], 0.0, None).sum(0) for s in STATES], axis=0)
        gain[chosen] = -1
        if gain.max() < scene.min_size:
            return [cands[k] for k in chosen]
        near = np.nonzero(gain >= 0.9 * gain.max())[0]
        k = int(near[0])
        if len(near) > 1:
            pts = scene.clouds["start"]
            k = int(max(near, key=lambda k: scene.match_support(cands[k], pts[fit["start"][:, k] > have["start"]])))
        chosen.append(k)
        for s in STATES:
            have[s] = np.maximum(have[s], fit[s][:, k])


def _outvoted(scene: _Scene, models: list[PartMotion], lab: dict[str, np.ndarray]) -> int | None:
    """The moving motion no lifted match inside its own labelled start region (``lab``: per state
    (M_s,) labels) backs while MATCH_VOTES there back one other motion (the most such) that also
    fits the region (half its soft fit there, or more), or None.

    A part's flip about its symmetry plane, or a motion that fits a door's far edge where the
    door's own motion is a millimetre off, can fit a region's geometry; the region's texture,
    followed by the matches, still moves with the true motion, which fits that geometry too. A
    motion that does not fit the region is no alternative: a door with no matches of its own
    whose region took in a strip of the drawer beside it (8 matches there, of the drawer's
    slide, which fits a tenth of the door) keeps its turn.
    """
    worst, most = None, MATCH_VOTES - 1
    for k in range(1, len(models)):
        support = scene.match_supports(models, scene.clouds["start"][lab["start"] == k])
        if support[k] > 0:
            continue
        own = {s: lab[s] == k for s in STATES}
        fit = scene.soft_fit(models[k], own)
        other = max((c for j, c in enumerate(support)
                     if j != k and c > most and scene.soft_fit(models[j], own) >= 0.5 * fit), default=0)
        if other > most:
            worst, most = k, other
    return worst


def _distinct(scene: _Scene, models: list[PartMotion]) -> list[PartMotion]:
    """``models`` without those that move no point of the object more than fit_tol away from
    where an earlier one moves it.

    Two such motions fit the same points, so neither has a seed (a point only it fits) and both
    lose their regions to the other motions' growth; the split after the selection still parts
    two drawers that share one motion.
    """
    pts = scene.clouds["start"]
    keep: list[PartMotion] = []
    for m in models:
        if not any(np.linalg.norm(pts @ (m.R - k.R).T + (m.T - k.T), axis=1).max() < scene.fit_tol for k in keep):
            keep.append(m)
    return keep


def _is_slide(m: PartMotion) -> bool:
    return bool(np.array_equal(m.R, np.eye(3)) and np.linalg.norm(m.T) > 0)


def _parallel(scene: _Scene, m: PartMotion, others: list[PartMotion], sel: dict[str, np.ndarray]) -> PartMotion:
    """Slide ``m`` or its length along the direction of another slide of ``others`` within
    SNAP_DEG of it, whichever has the largest soft fit on :meth:`_Scene.around` the points ``sel``
    (per state (M_s,) flags: its label).

    Drawers of one cabinet slide along one axis, and a drawer whose label holds little more than
    its front (its sides slide along themselves, so every slide fits them and another drawer's
    region may take them) leaves its slide's sideways component to chance: table 4p s2 found a
    13.5-cm slide 4.5 degrees off the 12.8-cm slide of the drawer beside it, 1 cm sideways, so that
    its own sides no longer fitted it. The sides around the front tell the directions apart; a
    drawer that really slides at an angle to its neighbour keeps its own direction.
    """
    if not _is_slide(m):
        return m
    cands = [m]
    for o in others:
        if not _is_slide(o):
            continue
        d = o.T / np.linalg.norm(o.T)
        if 1e-3 < np.arccos(np.clip(m.T @ d / np.linalg.norm(m.T), -1.0, 1.0)) < np.radians(SNAP_DEG):
            cands.append(PartMotion(np.eye(3), (m.T @ d) * d, m.fitness, m.rmse, m.n_matches))
    if len(cands) == 1:
        return m
    region = scene.around(sel)
    return max(cands, key=lambda c: scene.soft_fit(c, region))


def _select(scene: _Scene, models: list[PartMotion]) -> list[PartMotion]:
    """Refit every motion on its labelled points until they settle; then drop, one at a time, the
    motion whose points need it least (:func:`_needed`) while that is under half a part's worth,
    or else one that the matches in its region outvote (:func:`_outvoted`); until nothing changes.

    Refits come first: a rough motion (a drawer's slide registered as a 1-degree turn) is judged
    on what it fits once refitted, not before.
    """
    for _ in range(ROUNDS):
        models = _distinct(scene, models)
        _, lab = scene.assign(models)
        own = [{s: lab[s] == k for s in STATES} for k in range(len(models))]
        refit = [models[0]] + [_parallel(scene, scene.refit_labelled(m, own[k]), models[:k] + models[k + 1:], own[k])
                               for k, m in enumerate(models[1:], 1)]
        if max(np.abs(_as_matrix(a) - _as_matrix(b)).max() for a, b in zip(models, refit)) >= 1e-4:
            models = refit
            continue
        need = _needed(scene, models, lab)
        need[0] = np.inf  # the identity stays
        if need.min() < scene.min_size / 2:
            models = [m for i, m in enumerate(models) if i != int(need.argmin())]
            continue
        out = _outvoted(scene, models, lab)
        if out is None:
            break
        models = [m for i, m in enumerate(models) if i != out]
    return models


def _ransac_candidates(scene: _Scene, rng: np.random.Generator, max_models: int) -> list[PartMotion]:
    """Sequential RANSAC over the lifted matches: each model's inliers removed before the next."""
    out = []
    p, q = scene.matches.p, scene.matches.q
    while len(p) >= 5 and len(out) < max_models:
        R, t, inl = ransac_rigid(p, q, threshold=0.6 * scene.match_tol, rng=rng)
        if inl.sum() < 5:
            break
        out.append(_polish(scene, PartMotion(R, t, 0.0, 0.0, int(inl.sum())), p[inl]))
        p, q = p[~inl], q[~inl]
    return out


def _residual_candidates(scene: _Scene, models: list[PartMotion], moved: dict[str, np.ndarray],
                         rng: np.random.Generator, max_models: int) -> list[PartMotion]:
    """Motions of clusters of moved points that no current motion explains (not linked across colour
    edges), registered on their own and refitted (:meth:`_Scene.refit`: a slide or a hinge's turn)."""
    cost = scene.costs(models)
    out = []
    for s in STATES:
        lost = moved[s] & (cost[s].min(1) >= scene.fit_tol)
        unexplained = cost[OTHER[s]].min(1) >= scene.fit_tol
        target = scene.clouds[OTHER[s]][unexplained]
        if len(target) < scene.min_size:
            continue
        pts = scene.clouds[s][lost]
        # Not linked across colour edges: drawers side by side that touch are one cluster
        # otherwise, and one registration of them all is a blur of their slides.
        for cl in _clusters(pts, 2.5 * scene.tol, scene.min_size, scene.chroma[s][lost], scene.colour_tol)[:max_models]:
            sub = None
            if len(scene.matches) and s == "start":
                on = np.isfinite(cKDTree(pts[cl]).query(scene.matches.p, distance_upper_bound=scene.tol)[0])
                sub = scene.matches.subset(on)
            m = scene.refit(estimate_part_motion({s: pts[cl], OTHER[s]: target}, s, OTHER[s], sub, scene.extent, rng),
                            pts[cl], target)
            m = m if s == "start" else _inverse(m)
            if m.angle_deg > SLIDE_DEG:
                # A door registered on its own cluster settles degrees off as often as not (storage
                # 7p s1: 31.6 deg fitting 41 % of the door, true 29.9); the selection would polish
                # it only once chosen, and the cover does not choose it.
                sel = {s: np.zeros(len(scene.clouds[s]), bool), OTHER[s]: unexplained}
                sel[s][np.nonzero(lost)[0][cl]] = True
                m = scene.polish_turn(m, sel)
            out.append(m)
    return out


def _pieces(scene: _Scene, m: PartMotion, labels: dict[str, np.ndarray], k: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pieces of label ``k`` (motion ``m``): (N,) start and (N',) end point indices with the
    label, and for each the (N,) / (N',) index of its piece.

    A piece is a connected component of the start points with the label (edges shorter than
    SPLIT_GAP, since sampling holes in one part's surface at 128 px reach a centimetre, and not
    across a colour edge). End points follow the piece whose start points, moved by ``m``, lie
    nearest.
    """
    idx = np.nonzero(labels["start"] == k)[0]
    eidx = np.nonzero(labels["end"] == k)[0]
    owner = np.zeros(len(idx), np.int64)
    if len(idx) == 0 or len(eidx) == 0:
        return idx, eidx, owner, np.zeros(len(eidx), np.int64)
    S = scene.clouds["start"]
    pieces = _clusters(S[idx], max(SPLIT_GAP, 4 * scene.spacing["start"]), 1,
                       scene.chroma["start"][idx], scene.colour_tol)
    for i, piece in enumerate(pieces):
        owner[piece] = i
    _, nn = cKDTree(S[idx] @ m.R.T + m.T).query(scene.clouds["end"][eidx])
    return idx, eidx, owner, owner[nn]


def reassign_pieces(scene: _Scene, models: list[PartMotion], labels: dict[str, np.ndarray]
                    ) -> dict[str, np.ndarray]:
    """Per state (M_s,) labels where each piece (:func:`_pieces`) of a moving label that another
    motion fits clearly better (a quarter more soft fit, and a quarter of a part's worth) takes
    that motion's label.

    Region growing hands a point to the motion that reaches it first, not to the one that fits it:
    a drawer whose own motion has few seeds (its faces slide along themselves, so other slides fit
    them too) is grown into from its neighbour's region, across the colour edge between them
    (table 4p s2: half of a drawer sliding 13.5 cm labelled with its neighbour's 12.8-cm slide,
    which fits under 40 % of it). The piece is then a part of its own to the split, which cannot
    refit its slide from faces that slide along themselves.
    """
    out = {s: labels[s].copy() for s in STATES}
    fit = {s: np.stack([scene.point_fit(m, s) for m in models], 1) for s in STATES}
    for k in range(1, len(models)):
        idx, eidx, owner, e_owner = _pieces(scene, models[k], labels, k)
        for i in range(owner.max() + 1 if len(idx) else 0):
            got = fit["start"][idx[owner == i]].sum(0) + fit["end"][eidx[e_owner == i]].sum(0)
            j = int(got.argmax())
            if j != k and got[j] >= 1.25 * got[k] + scene.min_size / 4:
                out["start"][idx[owner == i]] = j
                out["end"][eidx[e_owner == i]] = j
    return out


def split_disconnected(scene: _Scene, models: list[PartMotion], labels: dict[str, np.ndarray],
                       moved: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
    """Per state (M_s,) labels with every moving label split into its separate pieces
    (:func:`_pieces`), and the number of labels.

    Two drawers on one axis that open by nearly the same amount (116.8 and 120.5 mm, or 127 and
    128 mm) have one motion within the sensor's noise; they are two parts where their surfaces do
    not touch or where the colour changes between them. A piece becomes a part of its own if it
    holds a part's worth of points in both states and half a part's worth of them, in one state,
    is seen to have ``moved`` (per state (M_s,) flags: the identity is contradicted there; a piece
    of the base that the label grew into is not); the other pieces join the part piece
    they lie nearest.
    """
    out = {s: labels[s].copy() for s in STATES}
    n = len(models)
    for k in range(1, len(models)):
        if (labels["start"] == k).sum() < 2 * scene.min_size:
            continue
        idx, eidx, owner, e_owner = _pieces(scene, models[k], labels, k)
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
        # Every other piece joins the part piece it lies nearest (most of its points' nearest),
        # not the largest: the fragments of a drawer's sides (storage 7p s1: hundreds of pieces
        # of a few to 70 points) belong to that drawer.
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


def _patch_candidates(scene: _Scene, inits: list[PartMotion], moved: dict[str, np.ndarray]) -> list[PartMotion]:
    """Motions of small patches of moved points (cubes of about a twelfth of the object), each
    registered by ICP from the initial motion that fits it best (where one fits a third of it).

    Matches alone blur parts that move alike (two drawers on one axis opening 9.4 and 8.2 cm give
    one RANSAC model in between): a patch lies on one part, so its own fit separates them.
    """
    out = []
    cell = max(0.06, scene.extent / 12)
    for s in STATES:
        idx = np.nonzero(moved[s])[0]
        if len(idx) < scene.min_size / 4:
            continue
        _, patch = np.unique(np.floor(scene.clouds[s][idx] / cell).astype(np.int64), axis=0, return_inverse=True)
        patch = patch.reshape(-1)
        fits = np.stack([scene.fit(m)[s][0][idx] < scene.fit_tol for m in inits], 1)
        for c in np.nonzero(np.bincount(patch) >= scene.min_size / 4)[0]:
            mine = idx[patch == c]
            share = fits[patch == c].mean(0)
            if share.max() < 0.3:  # left to the residual pass, registered as whole clusters
                continue
            best = inits[int(share.argmax())]
            m = scene.refit(best if s == "start" else _inverse(best), scene.clouds[s][mine], scene.clouds[OTHER[s]])
            out.append(m if s == "start" else _inverse(m))
    return out


def _polish(scene: _Scene, m: PartMotion, near: np.ndarray) -> PartMotion:
    """A match-fitted motion refined by ICP on the start points within 3 cm of ``near`` (N,3)."""
    if len(near) == 0:
        return m
    d, _ = cKDTree(near).query(scene.clouds["start"], distance_upper_bound=0.03)
    src = scene.clouds["start"][np.isfinite(d)]
    return scene.refit(m, src, scene.clouds["end"]) if len(src) >= scene.min_size / 4 else m


def find_motions(scene: _Scene, moved: dict[str, np.ndarray], rng: np.random.Generator,
                 max_parts: int = 24) -> list[PartMotion]:
    """The identity (the static base) and the rigid motions of the moving parts, start -> end."""
    cands = [IDENTITY] + _ransac_candidates(scene, rng, 3 * max_parts)
    models = _select(scene, _cover(scene, cands + _patch_candidates(scene, cands, moved)))
    for _ in range(PASSES):
        extra = _residual_candidates(scene, models, moved, rng, max_parts)
        if not extra:
            break
        grown = _select(scene, _cover(scene, models + extra))
        if len(grown) < len(models):
            break
        # The same count can still be better motions: the selection saw the old ones beside the
        # new (fridge 3p s2: a door's 26.8-deg blur replaced by its own 25.0-deg motion).
        grew = len(grown) > len(models)
        models = grown
        if not grew:
            break
    return models[: max_parts + 1]


def discover_parts(capture: Capture, seed: int = 0) -> PartLabels:
    """Part labels for a capture without masks, found from the motion between the two states."""
    from recon.correspondence import match_states
    from recon.data import train_views

    rng = np.random.default_rng(seed)
    clouds, rgb, eyes, lifted = {}, {}, {}, {}
    for s in STATES:
        clouds[s], rgb[s], eyes[s], lifted[s] = _fuse(capture.train(s), rng, MAX_POINTS)
    allp = np.vstack([clouds[s] for s in STATES])
    extent = float(np.linalg.norm(np.percentile(allp, 99, 0) - np.percentile(allp, 1, 0)))
    spacing = float(np.median(cKDTree(clouds["start"]).query(clouds["start"][:2000], k=2)[0][:, 1]))
    tol = max(3 * spacing, 0.004 * extent)
    # A lifted feature match is only as good as one pixel's footprint (1-1.5 cm at 128 px), far
    # coarser than the fused cloud's spacing: thresholds on matches use this.
    footprint = float(np.median([np.median(v.depth[v.mask & (v.depth > 0)]) / v.camera.K[0, 0]
                                 for s in STATES for v in capture.train(s) if (v.mask & (v.depth > 0)).any()]))
    match_tol = max(tol, MATCH_PIXELS * footprint)
    moved = {s: _contradicted(*free_space_votes(clouds[s], capture.train(OTHER[s]), tol)) for s in STATES}
    min_size = max(MIN_CLUSTER_POINTS, int(MIN_CLUSTER_FRACTION * min(len(clouds[s]) for s in STATES)))
    if max(int(moved[s].sum()) for s in STATES) < min_size:
        raise CaptureError(capture.root, "no part moved between the two states (the object is one rigid part); "
                                         "twin needs a moving part, or give --masks")
    matches = match_states(train_views(capture, "start"), train_views(capture, "end"), k=3)
    scene = _Scene(clouds, rgb, {s: capture.train(s) for s in STATES}, tol, match_tol, extent, min_size, matches,
                   moved, eyes)
    motions = find_motions(scene, moved, rng)
    if len(motions) == 1:
        raise CaptureError(capture.root, "no moving region could be registered between the two states; give --masks")
    grown = reassign_pieces(scene, motions, scene.final_labels(motions))
    labels_pts, K = split_disconnected(scene, motions, grown, moved)
    if K > len(motions):
        # A split piece may be a part whose own motion the cover missed (a door 4 deg from its
        # neighbour on one hinge line, both under one blurred motion): each piece is refitted on
        # its own points and the motions chosen again; pieces that really move alike refit to
        # one motion, which the selection merges, and the split then parts them again.
        pieces = [motions[0]]
        for k in range(1, K):
            sel = {s: labels_pts[s] == k for s in STATES}
            src = motions[int(np.bincount(grown["start"][sel["start"]]).argmax())]
            pieces.append(scene.refit_labelled(src, sel))
        motions = _select(scene, pieces)
        labels_pts, K = split_disconnected(scene, motions, reassign_pieces(scene, motions, scene.final_labels(motions)),
                                           moved)
    out = {}
    for s in STATES:
        tree = scene.trees[s]
        views = []
        for v, (p, pix) in zip(capture.train(s), lifted[s]):
            img = np.full(v.depth.shape, -1, np.int32)
            if len(p):
                _, nn = tree.query(p, k=5)
                votes = labels_pts[s][nn]
                img[pix[:, 0], pix[:, 1]] = np.stack([(votes == k).sum(1) for k in range(K)], 1).argmax(1)
            views.append(img)
        out[s] = views
    notes = ["parts found from the motion between the two states (no masks); parts that did not move "
             "cannot be told apart from the static base"]
    return PartLabels(labels=out, n_parts=K, source="motion", static=0, notes=notes)
