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
   recordings that share a frame after all).
3. Each hypothesis is refined by robust point-to-plane ICP (Tukey loss), coarse to fine, and scored by
   its overlap: the share of the end cloud within a gate of the start cloud -- ``recordings_inlier`` x
   extent, or ``recordings_noise_gate`` x the clouds' surface thickness (:func:`surface_noise`) where
   depth noise and pose error make them thicker -- (the static part's share of the surface, plus any
   part that did not move far).
4. Geometry decides; colour breaks near ties: among the hypotheses whose overlap is within
   ``recordings_tie`` of the best, the one whose paired points agree best in colour (after one gain per
   channel, which absorbs an exposure / white-balance change between the recordings) is kept. A
   symmetric static part (a plain box) gives several geometric fits; its texture does not.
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


def state_cloud(views: list[View], cfg, rng: np.random.Generator) -> Cloud:
    """The training views' smooth-patch depth pixels, each view sampled to ``register_points``."""
    P, N, C = [], [], []
    for v in views:
        dv = registration_view(v, cfg, rng)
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


def refine(src, dst, T: np.ndarray, gates: list[float]) -> np.ndarray:
    """Robust point-to-plane ICP from ``T``, once per pairing gate in ``gates`` (m, coarse to fine);
    the Tukey scale is half the gate, so a moved part beyond it does not pull."""
    o3d = open3d()
    reg = o3d.pipelines.registration
    for g in gates:
        est = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=g / 2))
        T = np.asarray(reg.registration_icp(src, dst, g, T, est, reg.ICPConvergenceCriteria(max_iteration=40)).transformation)
    return T.copy()


def score(src, dst, T: np.ndarray, gate: float) -> tuple[float, float]:
    """Overlap (share of ``src`` points within ``gate`` m of ``dst`` after ``T``) and the paired points'
    colour disagreement (mean abs difference after a least-squares gain per channel)."""
    o3d = open3d()
    res = o3d.pipelines.registration.evaluate_registration(src, dst, gate, T)
    pairs = np.asarray(res.correspondence_set)
    if len(pairs) < 10:
        return float(res.fitness), 1.0
    a = np.asarray(src.colors)[pairs[:, 0]]
    b = np.asarray(dst.colors)[pairs[:, 1]]
    gain = (a * b).sum(0) / np.maximum((a * a).sum(0), 1e-9)
    return float(res.fitness), float(np.abs(a * gain - b).mean())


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


def register_recordings(start: list[View], end: list[View], cfg, seed: int = 0) -> dict:
    """The world-side transform (4,4) taking the end recording's frame onto the start recording's.

    ``cfg``: a :class:`recon.config.ReconConfig` (``recordings_*`` and ``register_points`` fields).
    Returns ``{"correction", "overlap", "colour_error", "rotation_deg", "translation_mm",
    "hypotheses", "runner_up"}`` where ``runner_up`` is the best fit more than 5 deg or 5 % of the
    extent away (its overlap), the measure of how ambiguous the geometry alone was. Raises
    :class:`RegistrationError` when no hypothesis overlaps ``recordings_min_overlap``.
    """
    rng = np.random.default_rng([seed, 25])
    a, b = state_cloud(start, cfg, rng), state_cloud(end, cfg, rng)
    if min(len(a.points), len(b.points)) < 500:
        raise RegistrationError("the end recording cannot be registered to the start recording: too little "
                                f"smooth depth on the object ({len(a.points)} / {len(b.points)} points; at least 500 each)")
    extent = box_extent(a.points)[0]
    coarse = cfg.recordings_voxel * extent
    fine = cfg.recordings_fine_voxel * extent
    sa, sb = _o3d_cloud(a, coarse), _o3d_cloud(b, coarse)
    fa, fb = _o3d_cloud(a, fine), _o3d_cloud(b, fine)
    noise = max(surface_noise(fa), surface_noise(fb))
    gate = max(cfg.recordings_inlier * extent, cfg.recordings_noise_gate * noise)
    fits = []
    for T in global_hypotheses(sb, sa, coarse, cfg.recordings_hypotheses, seed):
        T = refine(sb, sa, T, [3 * coarse, 1.5 * coarse])
        T = refine(fb, fa, T, [3 * gate, gate])
        fits.append((T, *score(fb, fa, T, gate)))
    best_overlap = max(f[1] for f in fits)
    near = [f for f in fits if f[1] >= best_overlap - cfg.recordings_tie]
    T, overlap, colour = min(near, key=lambda f: f[2])
    centre = np.median(a.points, 0)
    others = [f[1] for f in fits if _apart(f[0], T, centre, extent)]
    ang, mm = correction_size(T, centre)
    out = {"correction": T, "overlap": overlap, "colour_error": colour, "rotation_deg": ang, "translation_mm": mm,
           "hypotheses": len(fits), "runner_up": max(others) if others else 0.0, "gate_mm": 1000 * gate}
    if overlap < cfg.recordings_min_overlap:
        raise RegistrationError(
            f"the end recording cannot be registered to the start recording: the best rigid fit puts only "
            f"{100 * overlap:.0f} % of its surface on the start's (at least {100 * cfg.recordings_min_overlap:.0f} % "
            "expected: the static part). Check that both recordings show the same object, cropped to it, with "
            "the static part in view; or record both states in one session (one frame)")
    return out


def _apart(T1: np.ndarray, T2: np.ndarray, centre: np.ndarray, extent: float) -> bool:
    ang, mm = correction_size(T1 @ np.linalg.inv(T2), centre)
    return ang > 5.0 or mm > 50.0 * extent


def registered_capture(capture: Capture, cfg, seed: int = 0) -> tuple[Capture, dict]:
    """The capture with every end-state view (train and test) moved into the start recording's frame,
    and what :func:`register_recordings` found. A capture whose states share a frame comes back as is."""
    if capture.state_frames == "shared":
        return capture, {}
    found = register_recordings(capture.train(STATES[0]), capture.train(STATES[1]), cfg, seed)
    views = {s: dict(capture.views[s]) for s in capture.views}
    views[STATES[1]] = {split: [corrected(v, found["correction"]) for v in vs]
                        for split, vs in capture.views[STATES[1]].items()}
    return Capture(views=views, root=capture.root, meta=capture.meta, state_frames="shared"), found
