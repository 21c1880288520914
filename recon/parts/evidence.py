"""What the two states' depth says about a rigid motion: the first stage of mask-free discovery.

Each state's depth is fused into a point cloud (start S, end E; one world frame). Under a motion a
point is *consistent* (its point-to-plane distance to the other state's surface is within the fit
tolerance), *contradicted* (carried where the other state's views see through: background, or
depth beyond it) or *unknown* (carried out of their sight). :class:`Scene` holds both clouds, their
neighbour graphs and the scales every threshold is relative to:

* ``spacing``: the fused cloud's median point spacing (the pixel footprint, thinned);
* ``tol``: the free-space tolerance, ``MotionConfig.tol_spacings`` spacings or
  ``tol_extent`` of the object's extent;
* ``fit_tol``: how far points that did not move lie from the other state's surface -- the depth
  noise, measured on the capture (``fit_tol_p90`` x their 90th percentile, between ``min_fit_tol``
  and ``tol``);
* ``match_tol``: a lifted feature match's gate, ``match_pixels`` pixel footprints;
* ``gap``: how far apart two pieces of one label are separate parts, ``split_spacings`` spacings
  or ``split_gap``, the latter at most ``split_gap_extent`` of the extent.

It caches each motion's evidence (fit and contradiction, per state), which every later stage asks
for many times.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import minimum_filter
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from recon.motion_init import PartMotion
from recon.parts.config import MotionConfig
from twin.capture import STATES, View

OTHER = {"start": "end", "end": "start"}
IDENTITY = PartMotion(np.eye(3), np.zeros(3), 1.0, 0.0, 0)


def fuse(views: list[View], rng: np.random.Generator, max_points: int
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
    """(M,) counts of ``views`` that see the (M,3) ``points`` in place (depth within ``tol`` m), and
    that see through them (background at the point's pixel, or depth beyond it).

    Depth sees through a point only where every pixel around the one it projects to (3x3) sees
    further: a face seen at a grazing angle spans centimetres of depth within one pixel, and its
    own pixel's depth would see through half of it. ``windows``: :func:`depth_windows` of
    ``views``, if already computed.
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


def seen_through(same: np.ndarray, through: np.ndarray, min_views: int = MotionConfig.seen_through) -> np.ndarray:
    """(M,) flags from :func:`free_space_votes`' counts: at least ``min_views`` views see through a
    point (free space or background), and more than see it."""
    return (through >= min_views) & (through > same)


def clusters(points: np.ndarray, radius: float, min_size: int, chroma: np.ndarray | None = None,
             colour_tol: float = np.inf) -> list[np.ndarray]:
    """Index arrays of the groups of the (N,3) ``points`` connected by steps under ``radius`` (m),
    largest first, of at least ``min_size``; with (N,3) ``chroma``, neighbours whose chromaticity
    differs by over ``colour_tol`` are not linked."""
    if len(points) == 0:
        return []
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    if chroma is not None:
        pairs = pairs[np.linalg.norm(chroma[pairs[:, 0]] - chroma[pairs[:, 1]], axis=1) <= colour_tol]
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points), len(points)))
    n, comp = connected_components(g, directed=False)
    sizes = np.bincount(comp, minlength=n)
    return [np.nonzero(comp == c)[0] for c in np.argsort(-sizes) if sizes[c] >= min_size]


def normals(points: np.ndarray, nbr: np.ndarray) -> np.ndarray:
    """(M, 3) unit normals (sign arbitrary) from the (M, k) nearest neighbours' covariance."""
    local = points[nbr] - points[nbr].mean(1, keepdims=True)
    return np.linalg.eigh(np.einsum("mki,mkj->mij", local, local))[1][:, :, 0]


def edge_lengths(nbr: np.ndarray, dist: np.ndarray, normals: np.ndarray, colour_edge: np.ndarray,
                 cfg: MotionConfig = MotionConfig()) -> np.ndarray:
    """(M, k) lengths of the neighbour graph's edges for region growing (``nbr``/``dist`` (M, k+1)
    from a kNN query, self first), stretched where the edge leaves its surface or its colour
    (``colour_edge`` (M, k) flags).

    An edge across a crease (normals apart), a gap (much longer than the local spacing) or a colour
    edge costs more than its length: a part then grows along its own faces before it jumps to a
    face of another part that happens to touch it (a drawer's side wall where it leaves the
    cabinet, or the inside of the next drawer, which every drawer's slide fits alike).
    """
    d = dist[:, 1:]
    bend = 1.0 - np.abs(np.einsum("mi,mki->mk", normals, normals[nbr[:, 1:]]))
    spacing = np.median(d[:, 0])
    return (np.maximum(d, 1e-6) * (1.0 + cfg.crease * bend) * (1.0 + (d / spacing) ** 2)
            * (1.0 + cfg.colour_edge * colour_edge))


def inverse(m: PartMotion) -> PartMotion:
    return PartMotion(m.R.T, -m.R.T @ m.T, m.fitness, m.rmse, m.n_matches)


def as_matrix(m: PartMotion) -> np.ndarray:
    """(4,4) homogeneous transform of ``m``."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = m.R, m.T
    return T


class Scene:
    """Both states' fused clouds with their trees and neighbour graphs, the scales (module
    docstring) and each motion's evidence, computed once."""

    def __init__(self, clouds: dict[str, np.ndarray], rgb: dict[str, np.ndarray], views: dict[str, list[View]],
                 tol: float, match_tol: float, extent: float, min_size: int, matches,
                 moved: dict[str, np.ndarray] | None = None, eyes: dict[str, np.ndarray] | None = None,
                 cfg: MotionConfig | None = None):
        """``clouds``/``rgb``: per state (M_s,3) points (m) and RGB in [0, 1]; ``tol`` (m): the
        free-space tolerance; ``match_tol`` (m): the matches' gate; ``extent`` (m): the object's
        size; ``min_size``: a part's worth of points; ``matches``: lifted feature matches start ->
        end (:class:`recon.correspondence.Matches`).
        ``moved``: per state (M_s,) flags where the identity is contradicted, if already known
        (:meth:`contradicted` of IDENTITY, which then needs no free-space pass of its own).
        ``eyes``: per state (M_s,3) centre of the camera each point was seen from, which orients the
        normals outward; without them normals are unoriented and a point may land on either side
        of a surface."""
        self.cfg = cfg = cfg or MotionConfig()
        self.views = views
        self.windows = {s: depth_windows(views[s]) for s in STATES}
        self._evidence: dict[tuple, tuple] = {}
        if moved is not None:
            self._evidence[("contra", id(IDENTITY))] = (IDENTITY, moved)
        self.clouds, self.tol, self.match_tol, self.extent, self.min_size = clouds, tol, match_tol, extent, min_size
        self.trees = {s: cKDTree(clouds[s]) for s in STATES}
        knn = {s: self.trees[s].query(clouds[s], k=cfg.neighbours + 1) for s in STATES}
        self.nbr = {s: knn[s][1][:, 1:] for s in STATES}
        self.normals = {s: normals(clouds[s], knn[s][1]) for s in STATES}
        # Outward normals where the camera saw the face well enough to tell its side (zero where
        # it did not: a grazing view's sign is a coin toss), for the facing test of landing().
        # Without eyes every side is unknown: zero normals never fail the test.
        self.facing = {s: np.zeros_like(clouds[s]) for s in STATES}
        if eyes is not None:
            for s in STATES:
                view = eyes[s] - clouds[s]
                cos = np.einsum("mi,mi->m", self.normals[s], view) / np.maximum(np.linalg.norm(view, axis=1), 1e-9)
                self.facing[s] = self.normals[s] * (np.sign(cos) * (np.abs(cos) > cfg.grazing_cos))[:, None]
        # Texture relative to its neighbourhood: shading changes with a face's orientation, the
        # ratio does not.
        grey = {s: rgb[s].mean(1) for s in STATES}
        self.texture = {s: grey[s] / np.maximum(grey[s][knn[s][1]].mean(1), 1e-3) for s in STATES}
        self.spacing = {s: float(np.median(knn[s][0][:, 1])) for s in STATES}
        # Pieces of one label further apart than this are separate parts: a sampling hole reaches
        # a few point spacings; past that, a gap of ``split_gap``, or of ``split_gap_extent`` of
        # the object's size on an object so small that split_gap spans much of it (a USB stick).
        self.gap = max(cfg.split_spacings * self.spacing["start"], min(cfg.split_gap, cfg.split_gap_extent * extent))
        # Colour edges: chromaticity steps far above the sensor's noise between neighbours (most
        # neighbours lie on one part, so the steps' 90th percentile measures that noise).
        self.chroma = {s: chromaticity(rgb[s]) for s in STATES}
        step = {s: np.linalg.norm(self.chroma[s][:, None] - self.chroma[s][self.nbr[s]], axis=2) for s in STATES}
        self.colour_tol = np.inf
        if cfg.colour:
            self.colour_tol = max(cfg.min_colour_step, cfg.colour_p90 * float(np.percentile(np.concatenate(
                [step[s].ravel() for s in STATES]), 90)))
        self.nbr_dist = {s: edge_lengths(knn[s][1], knn[s][0], self.normals[s], step[s] > self.colour_tol, cfg)
                         for s in STATES}
        # How far a point that did not move lies from the other state's surface: the noise floor.
        self.fit_tol = tol
        static = self.fit(IDENTITY)["start"][0]
        near = static < tol
        if near.sum() >= min_size:
            self.fit_tol = float(np.clip(cfg.fit_tol_p90 * np.percentile(static[near], 90), cfg.min_fit_tol, tol))
        self.matches = matches
        self.voxel = max(extent * cfg.icp_voxel_extent, cfg.min_icp_voxel)

    def fit(self, m: PartMotion) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per state, (M_s,) cost (m, capped: point-to-plane distance to the other state's surface),
        (M_s,) index of the nearest other-state point and (M_s,) texture mismatch there (mean over
        the point's neighbours of the relative grey difference) of motion ``m`` (start points moved
        forward onto the end state, end points moved back)."""
        key = ("fit", id(m))
        if key not in self._evidence:
            out = {}
            for s, mot in (("start", m), ("end", inverse(m))):
                o = OTHER[s]
                cost, idx = self.landing(o, self.clouds[s] @ mot.R.T + mot.T)
                texture = np.abs(self.texture[s] - self.texture[o][idx])[self.nbr[s]].mean(1)
                out[s] = (cost, idx, texture)
            self._evidence[key] = (m, out)  # the motion is kept so that its id is not reused
        return self._evidence[key][1]

    def landing(self, o: str, x: np.ndarray, n: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(N,) cost (m, capped at ``cost_cap`` tol) of the (N,3) points ``x`` against state ``o``'s
        surface and (N,) the index of the point of ``o`` each lands on.

        Given (N,3) outward normals ``n`` (:attr:`facing`, moved with the points; zero: side
        unknown), a point lands only on a surface that faces its way (normals within
        ``facing_deg``): a slab shifted by its thickness puts its front face on the plane of its
        back face, which point-to-plane distances alone cannot tell from the slab's turn. A point
        whose nearest neighbour faces the other way takes the cheapest of its ``facing_k`` nearest
        that faces its way (by a thin part's edge the nearest may lie on the other face). Only the
        polish of a turn (:func:`recon.parts.turns.polish_turn`) asks for this; see there.
        """
        cfg = self.cfg
        cap = cfg.cost_cap * self.tol
        d, idx = self.trees[o].query(x, distance_upper_bound=cap)
        cost, idx = self._plane_cost(o, x, d, idx)
        if n is not None:
            back = np.nonzero(np.einsum("mi,mi->m", n, self.facing[o][idx]) < cfg.facing_cos)[0]
            if len(back):
                dk, ik = self.trees[o].query(x[back], k=cfg.facing_k, distance_upper_bound=cap)
                ck, ik = self._plane_cost(o, np.repeat(x[back], cfg.facing_k, 0), dk.ravel(), ik.ravel())
                ck, ik = ck.reshape(dk.shape), ik.reshape(dk.shape)
                facing = np.einsum("mi,mki->mk", n[back], self.facing[o][ik]) >= cfg.facing_cos
                ck = np.where(facing, ck, cap)
                j = ck.argmin(1)
                rows = np.arange(len(back))
                cost[back], idx[back] = ck[rows, j], ik[rows, j]
        return cost, idx

    def _plane_cost(self, o: str, x: np.ndarray, d: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,) cost (m, capped) of the (N,3) points ``x`` against their (N,) nearest points ``idx``
        of state ``o`` at (N,) distances ``d`` (inf: none within the cap), and the indices clipped
        to valid ones."""
        cap = self.cfg.cost_cap * self.tol
        idx = np.minimum(idx, len(self.clouds[o]) - 1)
        # Point-to-plane: the sampling of the other state's surface does not count as error,
        # except beyond its edge (a nearest point further than the sampling allows).
        plane = np.abs(np.einsum("mi,mi->m", x - self.clouds[o][idx], self.normals[o][idx]))
        cost = np.maximum(plane, d - self.cfg.edge_spacings * self.spacing[o])
        return np.where(np.isfinite(d), np.minimum(cost, cap), cap), idx

    def contradicted(self, m: PartMotion) -> dict[str, np.ndarray]:
        """Per state (M_s,) flags: ``m`` carries the point where the other state's views see through."""
        key = ("contra", id(m))
        if key not in self._evidence:
            out = {}
            for s, mot in (("start", m), ("end", inverse(m))):
                moved = self.clouds[s] @ mot.R.T + mot.T
                votes = free_space_votes(moved, self.views[OTHER[s]], self.tol, self.windows[OTHER[s]])
                out[s] = seen_through(*votes, self.cfg.seen_through)
            self._evidence[key] = (m, out)
        return self._evidence[key][1]

    def costs(self, models: list[PartMotion]) -> dict[str, np.ndarray]:
        """(M_s, K) costs per state."""
        return {s: np.stack([self.fit(m)[s][0] for m in models], 1) for s in STATES}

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

    def point_fit(self, m: PartMotion, s: str) -> np.ndarray:
        """(M_s,) soft fit of state ``s``'s points under ``m``: 1 - (cost / fit_tol)^2, 0 beyond
        fit_tol. A precise motion scores higher than a blurred one that is still within tolerance."""
        return self.soft(self.fit(m)[s][0])

    def soft(self, cost: np.ndarray) -> np.ndarray:
        """(N,) soft fit of (N,) costs (m)."""
        return np.clip(1.0 - (cost / self.fit_tol) ** 2, 0.0, None)

    def soft_fit(self, m: PartMotion, sel: dict[str, np.ndarray]) -> float:
        """Sum over both states of :meth:`point_fit` over the points ``sel`` (per state (M_s,) flags)."""
        return float(sum(self.point_fit(m, s)[sel[s]].sum() for s in STATES))

    def around(self, sel: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Per state (M_s,) flags: the points ``sel`` and the moved points (the identity is
        contradicted there) within :attr:`gap` of them."""
        moved = self.contradicted(IDENTITY)
        out = {}
        for s in STATES:
            near = np.zeros(len(sel[s]), bool)
            if sel[s].any():
                d, _ = cKDTree(self.clouds[s][sel[s]]).query(self.clouds[s], distance_upper_bound=self.gap)
                near = np.isfinite(d)
            out[s] = sel[s] | (near & moved[s])
        return out
