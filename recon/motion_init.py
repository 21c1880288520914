"""Motion initialisation that survives large motions: register each part's points between the states.

The paper's stated failure case is a large motion (fully open to fully closed): starting every
motion base at the identity leaves the optimiser far from the answer. Here each part's motion from
the canonical state to the other state is estimated before training: a RANSAC rigid fit on the
part's lifted feature matches, refined by point-to-plane ICP between the part's back-projected
depth in the two states (several starts when the matches are too few). A symmetric part also fits
its mirror motions (a door slab turned the other way about its own centre line); those are tried
and decided between by the evidence :class:`TieBreak` lists (docs/heldout.md). The static part is
the one whose motion is closest to the identity.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from recon.correspondence import Matches
from recon.data import TrainView, backproject
from twin.deps import open3d
from twin.geometry import geodesic_angle, make_transform, screw_from_motion


@dataclass
class PartMotion:
    """Estimated rigid motion of one part, canonical -> other state: ``x' = R x + T``.

    Attributes:
        fitness: fraction of the part's canonical points with a match within the ICP distance.
        rmse: ICP inlier RMSE (m).
        n_matches: feature matches of this part used by RANSAC.
        translation_fitness, translation_rmse: the same for the best pure translation (the
            prismatic test: a translation explains a prismatic part as well as a rigid motion).
    """

    R: np.ndarray
    T: np.ndarray
    fitness: float
    rmse: float
    n_matches: int
    translation_fitness: float = float("nan")
    translation_rmse: float = float("nan")
    translation_T: np.ndarray | None = None  # (3,) the best pure translation

    @property
    def translation_explains(self) -> bool:
        """A pure translation fits the part's points about as well as the rigid motion does."""
        if not np.isfinite(self.translation_fitness):
            return True
        return self.translation_fitness >= 0.9 * self.fitness and self.translation_rmse <= 1.5 * self.rmse + 1e-4

    @property
    def angle_deg(self) -> float:
        return turn_deg(self.R)


def kabsch(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation and translation with ``q ~ R p + t`` (proper rotation)."""
    cp, cq = p.mean(0), q.mean(0)
    H = (p - cp).T @ (q - cq)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cq - R @ cp


def ransac_rigid(p: np.ndarray, q: np.ndarray, threshold: float, iters: int = 500,
                 rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RANSAC rigid fit; returns R, t and the inlier mask (refit on all inliers)."""
    rng = rng or np.random.default_rng(0)
    best = np.zeros(len(p), bool)
    for _ in range(iters):
        idx = rng.choice(len(p), 3, replace=False)
        R, t = kabsch(p[idx], q[idx])
        inl = np.linalg.norm(p @ R.T + t - q, axis=1) < threshold
        if inl.sum() > best.sum():
            best = inl
    if best.sum() < 3:
        return np.eye(3), np.zeros(3), best
    R, t = kabsch(p[best], q[best])
    inl = np.linalg.norm(p @ R.T + t - q, axis=1) < threshold
    if inl.sum() >= 3:
        R, t = kabsch(p[inl], q[inl])
        best = inl
    return R, t, best


def part_clouds(views: dict[str, list[TrainView]], part: int, max_points: int = 30000,
                rng: np.random.Generator | None = None) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Back-projected points (M,3) of one part in each state (subsampled), and their colours (M,3)."""
    rng = rng or np.random.default_rng(0)
    out, cols = {}, {}
    for state, vs in views.items():
        pts, col = [], []
        for v in vs:
            p, pix = backproject(v, v.labels == part)
            pts.append(p)
            col.append(v.rgb.cpu().numpy()[pix[:, 0], pix[:, 1]])
        allp = np.vstack(pts) if pts else np.zeros((0, 3))
        allc = np.vstack(col) if col else np.zeros((0, 3))
        if len(allp) > max_points:
            sel = rng.choice(len(allp), max_points, replace=False)
            allp, allc = allp[sel], allc[sel]
        out[state], cols[state] = allp, allc
    return out, cols


# An ICP run off its part loses most of its fit (0.15 -> 1 on fit_cost's 0-1 scale); one that ends
# a hair worse by the voxel grid's count is still a registration, and both directions of a
# symmetric registration must be kept alike.
ICP_WORSE_BY = 0.05


class IcpClouds:
    """Two point clouds made ready for registration once: ``src`` (A,3) and ``dst`` (B,3) (m)
    voxel-downsampled to ``voxel`` (m), ``dst``'s normals estimated. The motion hypotheses of a part
    (dozens of starts against the same clouds) share one instead of redoing this per start.

    Attributes: a, b: the open3d clouds; points_a (A',3), points_b (B',3), normals_b (B',3) as arrays;
    tree: a KD-tree of points_b (made when first used)."""

    def __init__(self, src: np.ndarray, dst: np.ndarray, voxel: float):
        o3d = open3d()
        self.a = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src)).voxel_down_sample(voxel)
        self.b = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(dst)).voxel_down_sample(voxel)
        self.b.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=voxel * 4, max_nn=30))
        self.points_a, self.points_b = np.asarray(self.a.points), np.asarray(self.b.points)
        self.normals_b = np.asarray(self.b.normals)

    @cached_property
    def tree(self) -> cKDTree:
        return cKDTree(self.points_b)

    def fitness(self, T: np.ndarray, max_dist: float) -> tuple[float, float]:
        """Fraction of the downsampled ``src`` moved by the (4,4) ``T`` within ``max_dist`` (m) of the
        downsampled ``dst``, and their RMSE (m) (:func:`_inliers`)."""
        return _inliers(self.tree, self.points_a @ T[:3, :3].T + T[:3, 3], max_dist)

    def icp(self, init: np.ndarray, max_dist: float, iterations: int = 60) -> tuple[np.ndarray, float, float]:
        """Point-to-plane ICP from the (4,4) ``init`` in three rounds of shrinking correspondence distance
        (4, 2, 1 x ``max_dist``, m), each until fitness and RMSE change by less than 1e-8 (relative) or
        ``iterations``; (T, fitness, inlier RMSE) at ``max_dist``. A registration that ends fitting clearly
        worse than it started (:func:`fit_cost` up by more than :data:`ICP_WORSE_BY`) returns ``init``:
        on a part of a few dozen points the plane normals are too few to hold point-to-plane steps,
        which then run off the part."""
        reg = open3d().pipelines.registration
        crit = reg.ICPConvergenceCriteria(relative_fitness=1e-8, relative_rmse=1e-8, max_iteration=iterations)
        result = init
        for d in (max_dist * 4, max_dist * 2, max_dist):
            r = reg.registration_icp(self.a, self.b, d, result, reg.TransformationEstimationPointToPlane(), crit)
            result = r.transformation
        final = reg.evaluate_registration(self.a, self.b, max_dist, result)
        fit, rmse = float(final.fitness), float(final.inlier_rmse)
        start_fit, start_rmse = self.fitness(init, max_dist)
        if fit_cost(fit, rmse, max_dist) > fit_cost(start_fit, start_rmse, max_dist) + ICP_WORSE_BY:
            return np.array(init, dtype=np.float64), start_fit, start_rmse
        return np.asarray(result), fit, rmse


def icp(src: np.ndarray, dst: np.ndarray, init: np.ndarray, max_dist: float, voxel: float, iterations: int = 60):
    """Point-to-plane ICP of ``src`` onto ``dst`` from ``init`` (:meth:`IcpClouds.icp`); (T, fitness, inlier RMSE)."""
    return IcpClouds(src, dst, voxel).icp(init, max_dist, iterations)


@dataclass(frozen=True)
class TieBreak:
    """When several rigid motions fit a part's geometry equally well, and what decides between them.

    A box-like part -- a door slab, a lid, a drawer -- maps onto itself under half a turn about its
    principal axes, so its true motion and that motion after such a flip (the *mirror*: a door turned
    by 180 - a degrees about its own centre line instead of a degrees about its hinge) fit the end
    state's points alike. The evidence that breaks the symmetry, strongest first:

    1. the lifted feature matches of the part: a motion that agrees with clearly fewer of them
       (``match_margin`` fewer and at most half as many as the best, each within ``match_gate`` x
       object extent, at least 1 cm) is dropped, even where it fits the geometry better, within
       ``evidence_band`` (the views see a symmetric part's two ends unequally, so its flips fit
       differently; the same band holds for 2. and 3.);
    2. free space: the part's path from one state to the other, sampled at ``sweep_steps`` poses
       along the motion's screw, must run where the capture saw empty space (:class:`FreeSpace`);
       a turn with a larger fraction of its path never seen empty -- inside another part, as a
       mirror door that swings half of itself into the cabinet -- than the best turn's by more than
       ``sweep_margin`` is dropped (turns are compared with turns: a drawer's slide runs into the
       cabinet's hidden cavity by design);
    3. attachment: a part turns about a hinge that sits on the object -- the line of a turn spans the
       part and runs along another part's surface (:func:`hinge_reach`: its median distance over
       the part's swing radius). A turn whose line runs further off than the nearest one's by more
       than ``attach_margin`` is dropped (a turn under ``min_turn_deg`` has no line to place and
       counts as attached);
    4. colours, then the smallest motion (:func:`pick_motion`).

    How well a motion fits the geometry is its :func:`fit_cost` (truncated least squares: a motion
    that fits more points loosely does not beat one that fits most of them tightly).

    Attributes:
        mirrors: also try each part's mirror motions (:func:`half_turns` of the best fit).
        cost, cost_relative: two ICP results tie when their costs differ by at most ``cost`` plus
            ``cost_relative`` of the best's: sampling moves the cost by far less.
        evidence_band: the evidence (1. to 3.) chooses among the results whose cost is within this
            of the best's.
    """

    mirrors: bool = True
    cost: float = 0.02
    cost_relative: float = 0.25
    match_gate: float = 0.01
    match_margin: int = 3
    evidence_band: float = 0.2
    sweep_steps: int = 5
    sweep_margin: float = 0.15
    attach_margin: float = 0.1
    min_turn_deg: float = 10.0

    def match_gate_m(self, extent: float) -> float:
        """The match gate (m) for an object ``extent`` (m) across: ``match_gate`` x extent, at least 1 cm."""
        return max(0.01, self.match_gate * extent)


def turn_deg(T: np.ndarray) -> float:
    """How far the rotation of a (4,4) or (3,3) rigid motion turns (deg)."""
    return float(np.degrees(geodesic_angle(T[:3, :3], np.eye(3))))


def fit_cost(fitness: float, rmse: float, gate: float) -> float:
    """Truncated least-squares cost of an ICP result, in [0, 1]: the mean over the part's points of
    min(d, gate)^2 / gate^2, from its fitness (fraction within ``gate``, m) and inlier RMSE (m)."""
    if not np.isfinite(rmse):
        return 1.0
    return float((1.0 - fitness) + fitness * min(rmse / gate, 1.0) ** 2)


def half_turns(points: np.ndarray) -> list[np.ndarray]:
    """The (4,4) half turns about the (N,3) points' three principal axes through their centroid: the
    motions that map a box-like part onto itself."""
    c = points.mean(0)
    axes = np.linalg.svd(points[:: max(1, len(points) // 5000)] - c, full_matrices=False)[2]
    out = []
    for ax in axes:
        F = np.eye(4)
        F[:3, :3] = Rotation.from_rotvec(np.pi * ax / np.linalg.norm(ax)).as_matrix()
        F[:3, 3] = c - F[:3, :3] @ c
        out.append(F)
    return out


def match_support(T: np.ndarray, matches: Matches | None, gate: float) -> int:
    """How many lifted matches (canonical ``p`` -> other ``q``) the (4,4) motion ``T`` moves to within ``gate`` (m)."""
    if matches is None or not len(matches):
        return 0
    return int((np.linalg.norm(matches.p @ T[:3, :3].T + T[:3, 3] - matches.q, axis=1) < gate).sum())


def hinge_reach(T: np.ndarray, part: np.ndarray, others: np.ndarray, min_turn_deg: float) -> float:
    """How far off the object the line is that a (4,4) motion ``T`` turns the (N,3) ``part`` points
    about: its median distance, where it spans the part, to the (K,3) ``others`` points (the other
    parts, same state), over the part's swing radius (:func:`twin.geometry.hinge_line_reach`): ~0
    for a hinge along the part's edge by the body, ~1 for a line through the part's middle away from
    it (or across the part, by the body at one end only); 0 for a turn under ``min_turn_deg``."""
    from twin.geometry import hinge_line_reach

    if turn_deg(T) < min_turn_deg or len(others) == 0:
        return 0.0
    p, u = hinge_axis(T[:3, :3], T[:3, 3])
    reach, radius = hinge_line_reach(p, u, part, others, along="median")
    return reach / max(radius, 1e-9)


class FreeSpace:
    """Where the capture saw empty space: in front of a view's measured depth by more than ``margin``
    (m), or over its background (outside the object mask), in any of the ``views``."""

    def __init__(self, views: list[TrainView], margin: float):
        self.cams = [v.camera for v in views]
        self.depth = [v.depth.cpu().numpy() for v in views]
        self.mask = [v.mask.cpu().numpy() for v in views]
        self.margin = float(margin)

    @classmethod
    def of(cls, views: list[TrainView], extent: float) -> "FreeSpace":
        """The free space of ``views`` with the margin of an object ``extent`` (m) across (:func:`free_space_margin`)."""
        return cls(views, free_space_margin(extent))

    def seen_free(self, x: np.ndarray) -> np.ndarray:
        """(N,) bool: the (N,3) world points (m) that some view saw as empty."""
        free = np.zeros(len(x), bool)
        for cam, depth, mask in zip(self.cams, self.depth, self.mask):
            uv, z = cam.project(x)
            col, row = np.floor(uv[:, 0]), np.floor(uv[:, 1])
            ok = (z > 0) & (col >= 0) & (col < cam.width) & (row >= 0) & (row < cam.height)
            r, c = row[ok].astype(np.int64), col[ok].astype(np.int64)
            d = depth[r, c]
            free[np.nonzero(ok)[0]] |= ~mask[r, c] | ((d > 0) & (z[ok] < d - self.margin))
        return free


def free_space_margin(extent: float) -> float:
    """How far (m) in front of measured depth a point must be to count as seen empty: four of the
    registration's voxels (extent / 200, at least 3 mm), past the depth's quantisation and a
    surface's thickness in the samples."""
    return 4 * max(extent / 200.0, 0.003)


def motion_path(T: np.ndarray, steps: int) -> list[np.ndarray]:
    """(4,4) poses at ``steps`` evenly spaced fractions strictly between the identity and the rigid
    motion ``T``, along its screw (the turn and the slide along the axis grow together)."""
    from twin.geometry import rotation_about_axis, screw_from_motion

    d, o, angle, along = screw_from_motion(T)
    out = []
    for f in np.arange(1, steps + 1) / (steps + 1):
        R = rotation_about_axis(d, f * angle) if angle > 1e-9 else np.eye(3)
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = R, o - R @ o + f * along * d
        out.append(M)
    return out


def unseen_path(T: np.ndarray, part: np.ndarray, space: FreeSpace, steps: int, max_points: int = 1500) -> float:
    """Fraction of the (N,3) ``part`` points' positions along the motion ``T`` (:func:`motion_path`)
    that no view saw empty (0 when the path is all where the capture saw nothing)."""
    pts = part[:: max(1, len(part) // max_points)]
    swept = np.vstack([pts @ M[:3, :3].T + M[:3, 3] for M in motion_path(T, steps)])
    return float(1.0 - space.seen_free(swept).mean())


def estimate_part_motion(clouds: dict[str, np.ndarray], canonical: str, other: str, matches: Matches | None,
                         extent: float, rng: np.random.Generator | None = None,
                         colours: dict[str, np.ndarray] | None = None, tie: TieBreak = TieBreak(),
                         others: np.ndarray | None = None, space: FreeSpace | None = None) -> PartMotion:
    """Rigid motion of one part from the canonical to the other state.

    Args:
        clouds: the part's points per state; matches: lifted matches canonical -> other that fall
            on this part in both states (may be empty); extent: object size (m) for thresholds.
        colours: the points' colours per state; others: (K,3) the other parts' points in the
            canonical state (m); space: where the capture saw empty space. The best ICP result and
            its half turns (:func:`half_turns`: the mirror motions of a symmetric part) are all tried
            and :func:`pick_motion` chooses: the best fit to the geometry, unless the evidence of
            :class:`TieBreak` overrules it within its band.
    """
    rng = rng or np.random.default_rng(0)
    src, dst = clouds[canonical], clouds[other]
    voxel = max(extent / 200.0, 0.003)
    max_dist = voxel * 2
    inits = []
    n_m = 0 if matches is None else len(matches)
    n_inliers = 0
    if n_m >= 6:
        R, t, inl = ransac_rigid(matches.p, matches.q, threshold=max(0.01, extent * 0.01), rng=rng)
        n_inliers = int(inl.sum())
        if inl.sum() >= 6:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            inits.append(T)
    if len(src) < 10 or len(dst) < 10:
        T = inits[0] if inits else np.eye(4)
        return PartMotion(T[:3, :3], T[:3, 3], 0.0, float("inf"), n_m)
    # Without enough matches (or with few, which may all be wrong): centroid alignment under rotations
    # about the part's principal axes and the world's vertical, every 30 degrees, and the identity.
    if not inits or n_inliers < 15:
        c = src - src.mean(0)
        axes = list(np.linalg.svd(c[:: max(1, len(c) // 5000)], full_matrices=False)[2]) + [np.array([0.0, 0.0, 1.0])]
        for ax in axes:
            for ang in np.radians(np.arange(30, 360, 30)):
                T = np.eye(4)
                R = Rotation.from_rotvec(ax / np.linalg.norm(ax) * ang).as_matrix()
                T[:3, :3] = R
                T[:3, 3] = dst.mean(0) - R @ src.mean(0)
                inits.append(T)
        T = np.eye(4)
        T[:3, 3] = dst.mean(0) - src.mean(0)
        inits += [T, np.eye(4)]
    if len(inits) > 3:
        # Many starts: a coarse pass for all, then the full-resolution pass for the best few.
        rough = IcpClouds(src, dst, 2 * voxel)
        coarse = [(rough.icp(T0, 2 * max_dist, iterations=20), T0) for T0 in inits]
        coarse.sort(key=lambda r: fit_cost(r[0][1], r[0][2], 2 * max_dist))
        inits = [r[0][0] for r in coarse[:4]]
    fine = IcpClouds(src, dst, voxel)
    results = [fine.icp(T0, max_dist) for T0 in inits]
    if tie.mirrors:
        # The half turns of the best fit, and of the best again while a half turn fits better: the
        # mirror of a poor fit can be the better fit, and the true motion is then its own half turn.
        tried: list[np.ndarray] = []
        for _ in range(3):
            best = min(results, key=lambda r: fit_cost(r[1], r[2], max_dist))[0]
            if any(np.allclose(best, T, atol=1e-9) for T in tried):
                break
            tried.append(best)
            results += [fine.icp(best @ F, max_dist) for F in half_turns(src)]
    T, fit, rmse = pick_motion(results, src, dst, colours, canonical, other, max_dist, tie, matches, others,
                               tie.match_gate_m(extent), space)
    t_fit, t_rmse, t_best = translation_fit(src, dst, T[:3, 3] + T[:3, :3] @ src.mean(0) - src.mean(0),
                                             max_dist, voxel)
    return PartMotion(T[:3, :3].copy(), T[:3, 3].copy(), fit, rmse, n_m, t_fit, t_rmse, t_best)


def pick_motion(results, src, dst, colours, canonical, other, max_dist, tie: TieBreak = TieBreak(),
                matches: Matches | None = None, others: np.ndarray | None = None, gate: float = 0.01,
                space: FreeSpace | None = None):
    """Best ICP result ``(T, fitness, rmse)`` (``max_dist``: the ICP's gate, m): the best fit to the
    geometry (lowest :func:`fit_cost`); the evidence (matches, free space, attachment) may overrule
    it within the evidence band; among the results that then tie with the best fit left, texture,
    then the smallest motion (:class:`TieBreak`)."""
    def cost(r):
        return fit_cost(r[1], r[2], max_dist)

    best = min(results, key=cost)
    if cost(best) >= 1.0:  # no result fits a single point: the geometry says nothing, keep the smallest motion
        return min(results, key=lambda r: geodesic_angle(r[0][:3, :3], np.eye(3)))
    band = [r for r in results if cost(r) <= cost(best) + tie.evidence_band]
    if len(band) > 1 and matches is not None and len(matches):
        support = [match_support(r[0], matches, gate) for r in band]
        top = max(support)
        band = [r for r, n in zip(band, support) if not (n <= top - tie.match_margin and n <= top / 2)]
    turning = [r for r in band if turn_deg(r[0]) >= tie.min_turn_deg]
    if len(turning) > 1 and space is not None:
        # Turns against turns only: a slide runs into the cabinet's hidden cavity by design.
        unseen = {id(r): unseen_path(r[0], src, space, tie.sweep_steps) for r in turning}
        least = min(unseen.values())
        band = [r for r in band if unseen.get(id(r), least) <= least + tie.sweep_margin]
    if len(band) > 1 and others is not None and len(others):
        reach = [hinge_reach(r[0], src, others, tie.min_turn_deg) for r in band]
        band = [r for r, d in zip(band, reach) if d <= min(reach) + tie.attach_margin]
    best = min(band, key=cost)
    near = [r for r in band if cost(r) <= cost(best) * (1 + tie.cost_relative) + tie.cost]
    if len(near) == 1:
        return near[0]
    if colours is not None and len(colours.get(canonical, [])) == len(src):
        tree = cKDTree(dst)
        scored = []
        for T, fit, rmse in near:
            d, idx = tree.query(src @ T[:3, :3].T + T[:3, 3], distance_upper_bound=max_dist, workers=-1)
            ok = np.isfinite(d)
            err = np.abs(colours[canonical][ok] - colours[other][idx[ok]]).mean() if ok.any() else np.inf
            scored.append((err, (T, fit, rmse)))
        best_err = min(e for e, _ in scored)
        near = [r for e, r in scored if e <= best_err * 1.1 + 1e-4]
    return min(near, key=lambda r: geodesic_angle(r[0][:3, :3], np.eye(3)))


def _shrinking(max_dist: float, iters: int) -> list[float]:
    """Correspondence distances (m) of ``iters`` ICP steps: a third each at 4, 2 and 1 x ``max_dist``."""
    return [max_dist * 4] * (iters // 3) + [max_dist * 2] * (iters // 3) + [max_dist] * (iters // 3)


def _inliers(tree, x: np.ndarray, max_dist: float) -> tuple[float, float]:
    """Fraction of the (N,3) points ``x`` within ``max_dist`` (m) of ``tree``'s points, and their RMSE (m)."""
    dist, _ = tree.query(x, distance_upper_bound=max_dist, workers=-1)
    ok = np.isfinite(dist)
    return float(ok.mean()), (float(np.sqrt(np.mean(dist[ok] ** 2))) if ok.any() else float("inf"))


def translation_fit(src: np.ndarray, dst: np.ndarray, t0: np.ndarray, max_dist: float, voxel: float,
                     iters: int = 30) -> tuple[float, float, np.ndarray]:
    """Point-to-plane ICP with the rotation held at the identity: fitness, inlier RMSE, the translation.

    Each step solves the 3x3 normal equations of sum ((p + t - q) . n_q)^2 over the nearest pairs,
    which constrains motion along flat faces as well as across them.
    """
    c = IcpClouds(src, dst, voxel)
    a, b, nb, tree = c.points_a, c.points_b, c.normals_b, c.tree
    t = np.asarray(t0, float).copy()
    for d in _shrinking(max_dist, iters):
        dist, idx = tree.query(a + t, distance_upper_bound=d, workers=-1)
        ok = np.isfinite(dist)
        if ok.sum() < 6:
            break
        n = nb[idx[ok]]
        r = np.einsum("ij,ij->i", b[idx[ok]] - (a[ok] + t), n)  # signed point-to-plane residuals
        A = n.T @ n + 1e-9 * np.eye(3)
        t = t + np.linalg.solve(A, n.T @ r)
    return (*_inliers(tree, a + t, max_dist), t)


def hinge_axis(R: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (3,) point nearest the origin on the screw axis of ``x' = R x + T`` (m), and its (3,)
    unit direction. ``R`` must turn by a visible angle (the point is ill-posed near the identity)."""
    u, p, _, _ = screw_from_motion(make_transform(R, T))
    return p, u


def hinge_fit(src: np.ndarray, dst: np.ndarray, R0: np.ndarray, T0: np.ndarray, max_dist: float, voxel: float,
              iters: int = 30) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Point-to-plane ICP of the (N,3) ``src`` onto the (N',3) ``dst`` points restricted to turns
    about a line, ``x' = R (x - p) + p``, from the rigid motion (R0, T0) (which need not be one).

    A free rigid fit of a door or a lid also shifts it along its axis by the noise of the axis's
    direction (centimetres, for a hinge 20 cm from the origin); removing that shift afterwards moves
    the part by as much. Here the line's direction and position and the angle are fitted together,
    so no shift arises. Each Gauss-Newton step linearises a left rotation increment w and a move dp
    of the line's point: n_i . d x_i = ((R (a_i - p)) x n_i) . w + ((I - R)^T n_i) . dp, solved by
    least squares (dp along the axis changes nothing; lstsq takes the minimum-norm step).

    Returns: R (3,3), T (3,), the fraction of the downsampled ``src`` within ``max_dist`` (m) of
    ``dst`` and their RMSE (m).
    """
    c = IcpClouds(src, dst, voxel)
    a, b, nb, tree = c.points_a, c.points_b, c.normals_b, c.tree
    p, _ = hinge_axis(R0, T0)
    R = R0.copy()
    for d in _shrinking(max_dist, iters):
        arm = (a - p) @ R.T
        dist, idx = tree.query(arm + p, distance_upper_bound=d, workers=-1)
        ok = np.isfinite(dist)
        if ok.sum() < 6:
            break
        n = nb[idx[ok]]
        r = np.einsum("ij,ij->i", b[idx[ok]] - (arm[ok] + p), n)
        J = np.hstack([np.cross(arm[ok], n), n @ (np.eye(3) - R)])
        step = np.linalg.lstsq(J, r, rcond=None)[0]
        R = Rotation.from_rotvec(step[:3]).as_matrix() @ R
        p = p + step[3:]
    T = p - R @ p
    return (R, T, *_inliers(tree, a @ R.T + T, max_dist))


def choose_static(motions: list[PartMotion], extent: float, pixel_counts: np.ndarray) -> int:
    """The static part: the motion closest to the identity (rotation in rad + translation / extent).

    Ties (several parts that did not move) go to the part seen in the most pixels.
    """
    scores = np.array([geodesic_angle(m.R, np.eye(3)) + np.linalg.norm(m.T) / extent for m in motions])
    still = np.nonzero(scores <= scores.min() + 0.01)[0]
    return int(still[np.argmax(pixel_counts[still])])
