"""Two recordings, two frames: register the end state's recording to the start state's on the static part.

A phone or a hand-held RGB-D camera records each state separately, and each recording has its own
world frame (wherever tracking started). Before anything compares the two states, the end
recording's cameras are moved into the start recording's frame by one rigid transform, found on the
surface the two recordings share: the static part. The moved parts are outliers to it.

1. Each state's training depth is fused into one cloud: object pixels on smooth patches only (depth
   edges, where flying pixels sit, are left out; :func:`recon.poses.depth_view`), with the normals
   of the depth maps and the pixels' colours.
2. Global hypotheses: FPFH features of the clouds voxelised at ``recordings_voxel`` x the object's
   extent, matched by RANSAC (open3d), ``recordings_hypotheses`` seeded runs; plus the identity (two
   recordings that share a frame after all); then the best one after half a turn about each of the
   start cloud's principal axes (``recordings_half_turns``): a symmetric static part fits itself so,
   and RANSAC may propose only the turned fit.
3. Each hypothesis is refined by robust point-to-plane ICP (Tukey loss), coarse to fine, and scored
   by its agreeing overlap (:class:`Overlap`): the share of the end cloud within a gate of the start
   cloud -- ``recordings_inlier`` x extent, or ``recordings_noise_gate`` x the clouds' surface
   thickness (:func:`surface_noise`) where depth noise and pose error make them thicker -- whose
   colour agrees with its pair's within ``recordings_colour_tol`` (after one gain per channel, which
   absorbs an exposure / white-balance change between the recordings): the static part's share of
   the surface, plus any part that did not move far. An ICP step that drops it more than
   ``recordings_drift`` below its best is not taken: walls that leave a direction free let the
   moved parts' points walk the fit along it.
4. The hypothesis with the largest agreeing overlap is kept. Geometry alone cannot tell a symmetric
   static part's fits apart (a plain box's half turns), nor a fit that lays a moved lid on the
   body's face; the texture can. On an object of one colour it reduces to the geometric overlap.
5. An overlap below ``recordings_min_overlap`` is refused (:class:`RegistrationError`): no rigid
   transform puts a good part of one recording on the other, so the recordings do not show the same
   object, or the moved parts make up most of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.capture import STATES, Capture, View
from twin.deps import open3d
from twin.errors import TwinError
from twin.geometry import furthest_move
from recon.poses import box_extent, correction_size, corrected, registration_view, world_samples


class RegistrationError(TwinError):
    """The end recording could not be registered to the start recording."""


@dataclass
class Cloud:
    """One state's fused training depth, in its recording's frame.

    Attributes:
        points: (N,3) m; normals: (N,3) unit, facing the cameras; colours: (N,3) in [0, 1].
    """

    points: np.ndarray
    normals: np.ndarray
    colours: np.ndarray


def state_cloud(views: list[View], cfg, rng: np.random.Generator, label: int | None = None) -> Cloud:
    """The training views' smooth-patch depth pixels, each view sampled to ``register_points``; with
    ``label``, that part's pixels only (the views' ``labels``)."""
    P, N, C = [], [], []
    for v in views:
        dv = registration_view(v, cfg, rng, keep=None if label is None else v.labels == label)
        if not len(dv.samples):
            continue
        p, n = world_samples(dv, dv.c2w)
        P.append(p), N.append(n), C.append(v.rgb[dv.samples[:, 0], dv.samples[:, 1]])
    if not P:
        return Cloud(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    return Cloud(np.vstack(P), np.vstack(N), np.vstack(C).astype(np.float64))


def _o3d_cloud(cloud: Cloud, voxel: float):
    o3d = open3d()
    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(cloud.points)
    pc.normals = o3d.utility.Vector3dVector(cloud.normals)
    pc.colors = o3d.utility.Vector3dVector(np.clip(cloud.colours, 0, 1))
    pc = pc.voxel_down_sample(voxel)
    pc.normalize_normals()
    return pc


def _fpfh(pc, voxel: float):
    o3d = open3d()
    return o3d.pipelines.registration.compute_fpfh_feature(
        pc, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))


def global_hypotheses(src, dst, voxel: float, count: int, seed: int) -> list[np.ndarray]:
    """(4,4) transforms taking ``src`` (the end cloud) onto ``dst``: the identity and ``count`` seeded
    FPFH + RANSAC runs on clouds voxelised at ``voxel`` (m)."""
    o3d = open3d()
    reg = o3d.pipelines.registration
    fs, fd = _fpfh(src, voxel), _fpfh(dst, voxel)
    out = [np.eye(4)]
    for k in range(count):
        o3d.utility.random.seed(int(seed) * 1000 + k)
        r = reg.registration_ransac_based_on_feature_matching(
            src, dst, fs, fd, True, 1.5 * voxel, reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel)],
            reg.RANSACConvergenceCriteria(100000, 0.999))
        out.append(np.asarray(r.transformation).copy())
    return out


def refine(stages: list[tuple], T: np.ndarray, judge, margin: float, chunk: int = 5, chunks: int = 8) -> np.ndarray:
    """Robust point-to-plane ICP from ``T`` (4,4) through ``stages``, coarse to fine: each a (src,
    dst, gate) of open3d clouds and a pairing gate (m); the Tukey scale is half the gate, so a moved
    part beyond it does not pull.

    ``judge(T)`` -> the fit's score (:class:`Overlap`). Each stage's ICP runs ``chunk`` iterations at
    a time, at most ``chunks`` times, and stops before a step that puts the score more than
    ``margin`` below the best the stage had, or once a chunk moves no point of ``src`` by a
    hundredth of the gate. Walls that leave a direction free (an open box's sides)
    let the moved parts' points within the gate walk the fit along it, centimetres off, while the
    score falls; a fit made finer moves it a little either way (a moved part's points near the static
    part's come and go), so the margin lets that pass."""
    o3d = open3d()
    reg = o3d.pipelines.registration
    for src, dst, g in stages:
        best = judge(T)  # per stage: a finer gate's true fit may score a little below a coarser one's
        lo, hi = np.asarray(src.points).min(0), np.asarray(src.points).max(0)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        est = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=g / 2))
        crit = reg.ICPConvergenceCriteria(max_iteration=chunk)
        for _ in range(chunks):
            Tn = np.asarray(reg.registration_icp(src, dst, g, T, est, crit).transformation)
            now = judge(Tn)
            if now < best - margin:
                break
            moved = furthest_move(Tn, T, corners)  # for a rigid change, the box's corners move furthest
            T, best = Tn, max(best, now)
            if moved < 0.01 * g:  # the chunk moved no point by a hundredth of the gate: converged
                break
    return T.copy()


class Overlap:
    """The end cloud ``src`` against the start cloud ``dst`` (open3d clouds), a point paired with its
    nearest within ``gate`` m; the start cloud's tree is built once for every transform judged.

    A pair *agrees* where its colours, after one least-squares gain per channel over all pairs (an
    exposure / white-balance change between the recordings), differ by less than ``colour_tol`` in
    every channel (0-1 scale). Geometry alone cannot tell a symmetric static part's fits apart, nor
    a fit that lays a moved lid on the body's face; the texture can. A one-colour object agrees
    everywhere it overlaps, and geometry decides alone."""

    def __init__(self, src, dst, gate: float, colour_tol: float):
        from scipy.spatial import cKDTree

        self.points, self.colours = np.asarray(src.points), np.asarray(src.colors)
        self.dst_colours, self.gate, self.colour_tol = np.asarray(dst.colors), gate, colour_tol
        self.tree = cKDTree(np.asarray(dst.points))

    def score(self, T: np.ndarray) -> tuple[float, float, float]:
        """After the (4,4) ``T``: the overlap (share of ``src`` points paired), the agreeing overlap
        (share paired and agreeing in colour) and the pairs' mean colour difference."""
        d, j = self.tree.query(self.points @ T[:3, :3].T + T[:3, 3], distance_upper_bound=self.gate)
        near = np.isfinite(d)
        n = max(len(self.points), 1)
        if near.sum() < 10:
            return near.sum() / n, 0.0, 1.0
        a, b = self.colours[near], self.dst_colours[j[near]]
        gain = (a * b).sum(0) / np.maximum((a * a).sum(0), 1e-9)
        diff = np.abs(a * gain - b)
        return near.sum() / n, (diff.max(1) < self.colour_tol).sum() / n, float(diff.mean())

    def __call__(self, T: np.ndarray) -> float:
        """The agreeing overlap after ``T``: what a fit and an ICP step are judged by."""
        return self.score(T)[1]


def surface_noise(pc) -> float:
    """Std (m) of an open3d cloud's surface thickness: the median distance of its points to the plane of
    their 10 nearest neighbours (x 1.48, a robust std). Depth noise and pose error thicken a fused
    surface; this measures it from one recording alone, whatever the other shows."""
    from scipy.spatial import cKDTree

    P = np.asarray(pc.points)
    if len(P) < 20:
        return 0.0
    _, idx = cKDTree(P).query(P, k=10)
    Q = P[idx] - P[idx].mean(1, keepdims=True)
    lam = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", Q, Q) / 10)[:, 0]
    return float(1.4826 * np.median(np.sqrt(np.maximum(lam, 0.0))))


def largest_part(views: list[View]) -> int | None:
    """The part label seen in the most pixels of ``views`` (all of them labelled), else None."""
    if not views or any(v.labels is None for v in views):
        return None
    counts = np.bincount(np.concatenate([v.labels[v.labels >= 0].ravel() for v in views]))
    return int(np.argmax(counts)) if counts.sum() else None


def register_recordings(start: list[View], end: list[View], cfg, seed: int = 0, part_ids: bool = False) -> dict:
    """The world-side transform (4,4) taking the end recording's frame onto the start recording's.

    ``part_ids``: the views' labels name the same part alike in every view of both recordings (a
    capture's own labels, taken as they are): the recordings are then registered on the part seen
    in the most pixels alone (:func:`largest_part`), which the reconstruction then finds static.
    Where half of an object moved (a stapler's arm, a door in its frame), the whole surface fits as
    well on the moved half as on the still one, and fits between the two as well as either.

    ``cfg``: a :class:`recon.config.ReconConfig` (``recordings_*`` and ``register_points`` fields).
    Returns ``{"correction", "overlap", "agreeing_overlap", "colour_error", "rotation_deg", "translation_mm",
    "hypotheses", "runner_up", "gate_mm", "part"}`` where ``runner_up`` is the best fit more than 5 deg
    or 5 % of the extent away (its overlap), the measure of how ambiguous the geometry alone was, and
    ``part`` the label registered on (None: the whole object). Raises
    :class:`RegistrationError` when no hypothesis overlaps ``recordings_min_overlap``.
    """
    rng = np.random.default_rng([seed, 25])
    label = largest_part(start + end) if part_ids else None
    a, b = state_cloud(start, cfg, rng, label), state_cloud(end, cfg, rng, label)
    if label is not None and min(len(a.points), len(b.points)) < cfg.recordings_min_points:  # too little of it seen
        label = None
        a, b = state_cloud(start, cfg, rng), state_cloud(end, cfg, rng)
    if min(len(a.points), len(b.points)) < cfg.recordings_min_points:
        raise RegistrationError("the end recording cannot be registered to the start recording: too little "
                                f"smooth depth on the object ({len(a.points)} / {len(b.points)} points; at least "
                                f"{cfg.recordings_min_points} each)")
    extent = box_extent(a.points)[0]
    coarse = cfg.recordings_voxel * extent
    fine = cfg.recordings_fine_voxel * extent
    sa, sb = _o3d_cloud(a, coarse), _o3d_cloud(b, coarse)
    fa, fb = _o3d_cloud(a, fine), _o3d_cloud(b, fine)
    noise = max(surface_noise(fa), surface_noise(fb))
    gate = max(cfg.recordings_inlier * extent, cfg.recordings_noise_gate * noise)
    overlap = Overlap(fb, fa, gate, cfg.recordings_colour_tol)

    def fitted(T: np.ndarray) -> tuple[np.ndarray, float, float, float]:
        stages = [(sb, sa, 3 * coarse), (sb, sa, 1.5 * coarse), (fb, fa, 3 * gate), (fb, fa, gate)]
        T = refine(stages, T, overlap, cfg.recordings_drift)
        return (T, *overlap.score(T))

    fits = [fitted(T) for T in global_hypotheses(sb, sa, coarse, cfg.recordings_hypotheses, seed)]
    # a symmetric static part (a plain box) fits itself half a turn about its principal axes: RANSAC
    # may propose only one of those fits, so the best one's half turns are tried too, for colour to decide
    best = max(fits, key=lambda f: f[2])[0]
    fits += [fitted(F @ best) for F in half_turns_of(a.points)] if cfg.recordings_half_turns else []
    T, share, agreeing, colour = max(fits, key=lambda f: f[2])
    centre = np.median(a.points, 0)
    others = [f[1] for f in fits if _apart(f[0], T, centre, extent)]  # geometric overlap: the ambiguity
    ang, mm = correction_size(T, centre)
    out = {"correction": T, "overlap": share, "agreeing_overlap": agreeing, "colour_error": colour,
           "rotation_deg": ang, "translation_mm": mm, "hypotheses": len(fits),
           "runner_up": max(others) if others else 0.0, "gate_mm": 1000 * gate, "part": label}
    if share < cfg.recordings_min_overlap:
        raise RegistrationError(
            f"the end recording cannot be registered to the start recording: the best rigid fit puts only "
            f"{100 * share:.0f} % of its surface on the start's (at least {100 * cfg.recordings_min_overlap:.0f} % "
            "expected: the static part). Check that both recordings show the same object, cropped to it, with "
            "the static part in view; or record both states in one session (one frame)")
    return out


def half_turns_of(points: np.ndarray) -> list[np.ndarray]:
    """The three (4,4) half turns of world space about the principal axes of the (N,3) ``points``
    (m) through their centroid: the turns that map a box-like cloud onto itself."""
    centre = points.mean(0)
    _, axes = np.linalg.eigh(np.cov((points - centre).T))
    out = []
    for u in axes.T:
        F = np.eye(4)
        F[:3, :3] = 2.0 * np.outer(u, u) - np.eye(3)  # half a turn about u
        F[:3, 3] = centre - F[:3, :3] @ centre
        out.append(F)
    return out


def _apart(T1: np.ndarray, T2: np.ndarray, centre: np.ndarray, extent: float) -> bool:
    ang, mm = correction_size(T1 @ np.linalg.inv(T2), centre)
    return ang > 5.0 or mm > 50.0 * extent


def registered_capture(capture: Capture, cfg, seed: int = 0, part_ids: bool = False) -> tuple[Capture, dict]:
    """The capture with every end-state view (train and test) moved into the start recording's frame,
    and what :func:`register_recordings` found (``part_ids`` as there). A capture whose states share a
    frame comes back as is."""
    if capture.state_frames == "shared":
        return capture, {}
    found = register_recordings(capture.train(STATES[0]), capture.train(STATES[1]), cfg, seed, part_ids)
    views = {s: dict(capture.views[s]) for s in capture.views}
    views[STATES[1]] = {split: [corrected(v, found["correction"]) for v in vs]
                        for split, vs in capture.views[STATES[1]].items()}
    return Capture(views=views, root=capture.root, meta=capture.meta, state_frames="shared"), found
