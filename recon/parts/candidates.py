"""Candidate motions for the selection: from the lifted feature matches, from small patches of moved
points, and from clusters of moved points that no chosen motion explains yet.

Matches alone blur parts that move alike (two drawers on one axis opening 9.4 and 8.2 cm give one
RANSAC model between them, each match being good to about a pixel), so every candidate is refitted
on points (:func:`recon.parts.turns.refit`): a patch lies on one part, so its own fit separates them.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from recon.motion_init import PartMotion, estimate_part_motion, ransac_rigid
from recon.parts.evidence import OTHER, Scene, clusters, inverse
from recon.parts.turns import polish_turn, refit
from twin.capture import STATES


def ransac_candidates(scene: Scene, rng: np.random.Generator, max_models: int) -> list[PartMotion]:
    """Up to ``max_models`` motions by sequential RANSAC over the lifted matches (each model's
    inliers removed before the next), each refitted on the points around its inliers."""
    cfg = scene.cfg
    out = []
    p, q = scene.matches.p, scene.matches.q
    while len(p) >= cfg.ransac_min_inliers and len(out) < max_models:
        R, t, inl = ransac_rigid(p, q, threshold=cfg.ransac_gate * scene.match_tol, rng=rng)
        if inl.sum() < cfg.ransac_min_inliers:
            break
        out.append(refit_near(scene, PartMotion(R, t, 0.0, 0.0, int(inl.sum())), p[inl]))
        p, q = p[~inl], q[~inl]
    return out


def refit_near(scene: Scene, m: PartMotion, near: np.ndarray) -> PartMotion:
    """A match-fitted motion refitted on the start points within ``matched_radius`` of the (N,3)
    points ``near`` (its inliers), where they are ``patch_points`` of a part's worth."""
    if len(near) == 0:
        return m
    d, _ = cKDTree(near).query(scene.clouds["start"], distance_upper_bound=scene.cfg.matched_radius)
    src = scene.clouds["start"][np.isfinite(d)]
    return refit(scene, m, src, scene.clouds["end"]) if len(src) >= scene.cfg.patch_points * scene.min_size else m


def patch_candidates(scene: Scene, inits: list[PartMotion], moved: dict[str, np.ndarray]) -> list[PartMotion]:
    """Motions of small patches of moved points (per state (M_s,) flags ``moved``; cubes of
    ``patch_extent`` of the object, at least ``min_patch``), each registered by ICP from the
    motion of ``inits`` that fits most of it, where one fits ``patch_share`` of it (the others are
    left to the residual pass, which registers whole clusters)."""
    cfg = scene.cfg
    out = []
    cell = max(cfg.min_patch, scene.extent * cfg.patch_extent)
    least = cfg.patch_points * scene.min_size
    for s in STATES:
        idx = np.nonzero(moved[s])[0]
        if len(idx) < least:
            continue
        _, patch = np.unique(np.floor(scene.clouds[s][idx] / cell).astype(np.int64), axis=0, return_inverse=True)
        patch = patch.reshape(-1)
        fits = np.stack([scene.fit(m)[s][0][idx] < scene.fit_tol for m in inits], 1)
        for c in np.nonzero(np.bincount(patch) >= least)[0]:
            mine = idx[patch == c]
            share = fits[patch == c].mean(0)
            if share.max() < cfg.patch_share:
                continue
            best = inits[int(share.argmax())]
            m = refit(scene, best if s == "start" else inverse(best), scene.clouds[s][mine], scene.clouds[OTHER[s]])
            out.append(m if s == "start" else inverse(m))
    return out


def residual_candidates(scene: Scene, models: list[PartMotion], moved: dict[str, np.ndarray],
                        rng: np.random.Generator, max_models: int) -> list[PartMotion]:
    """Motions of the clusters of moved points (per state (M_s,) flags ``moved``) that none of
    ``models`` explains, registered on their own onto the other state's unexplained points and
    refitted as a slide or a hinge's turn; a turn is also polished (a door registered on its own
    cluster often settles degrees off, and the cover would not choose it to be polished later).

    Clusters link points within ``residual_link`` tol and not across colour edges: drawers side by
    side that touch would otherwise be one cluster, and one registration of them all a blur of
    their slides.
    """
    cost = scene.costs(models)
    out = []
    for s in STATES:
        lost = moved[s] & (cost[s].min(1) >= scene.fit_tol)
        unexplained = cost[OTHER[s]].min(1) >= scene.fit_tol
        target = scene.clouds[OTHER[s]][unexplained]
        if len(target) < scene.min_size:
            continue
        pts = scene.clouds[s][lost]
        groups = clusters(pts, scene.cfg.residual_link * scene.tol, scene.min_size, scene.chroma[s][lost],
                          scene.colour_tol)
        for cl in groups[:max_models]:
            sub = None
            if len(scene.matches) and s == "start":
                on = np.isfinite(cKDTree(pts[cl]).query(scene.matches.p, distance_upper_bound=scene.tol)[0])
                sub = scene.matches.subset(on)
            m = refit(scene, estimate_part_motion({s: pts[cl], OTHER[s]: target}, s, OTHER[s], sub, scene.extent, rng),
                      pts[cl], target)
            m = m if s == "start" else inverse(m)
            if m.angle_deg > scene.cfg.slide_deg:
                sel = {s: np.zeros(len(scene.clouds[s]), bool), OTHER[s]: unexplained}
                sel[s][np.nonzero(lost)[0][cl]] = True
                m = polish_turn(scene, m, sel)
            out.append(m)
    return out
