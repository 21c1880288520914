"""Which motions the object's parts move by: a greedy cover over the candidates' soft fits, then
rounds of labelling, refitting and dropping until nothing changes.

No angle threshold merges motions: two doors on one hinge line opening a couple of degrees apart
stay two parts, because at their far edges the other door's motion misses by centimetres. A
motion goes only when its own points lose less than half a part's worth of fit if another motion
carries them (:func:`needed`), or when the matches in its region back another motion and none
back it (:func:`outvoted`).
"""

from __future__ import annotations

import numpy as np

from recon.motion_init import PartMotion
from recon.parts.candidates import patch_candidates, ransac_candidates, residual_candidates
from recon.parts.evidence import IDENTITY, Scene, as_matrix
from recon.parts.growing import assign
from recon.parts.turns import hinged, refit_labelled
from twin.capture import STATES


def needed(scene: Scene, models: list[PartMotion], lab: dict[str, np.ndarray]) -> np.ndarray:
    """(K,) how much soft fit each motion's own labelled points (``lab`` per state (M_s,) labels)
    lose, in the state where they lose less, when the best other motion carries them instead.

    Two motions a twentieth of a degree apart found for one door each keep hundreds of points that
    only they fit within the tolerance (points near its edge), yet either carries the other's
    points as well: nothing is lost. Two doors on one hinge line 2 degrees apart lose their far
    edges' fit; two drawers on one axis 6 mm apart lose their fronts'. A point's loss counts only
    beyond ``need_margin``: two fits of one large part a tenth of a degree apart differ a little
    everywhere, which summed over a large part is a part's worth though no point is lost.
    """
    K = len(models)
    out = np.full(K, np.inf)
    if K == 1:
        return out
    margin = scene.cfg.need_margin
    fit = {s: np.stack([scene.point_fit(m, s) for m in models], 1) for s in STATES}
    for k in range(K):
        for s in STATES:
            own = fit[s][lab[s] == k]
            gap = own[:, [k]] - np.delete(own, k, axis=1)
            gap = np.sign(gap) * np.clip(np.abs(gap) - margin, 0.0, None)
            out[k] = min(out[k], gap.sum(0).min())
    return out


def cover(scene: Scene, cands: list[PartMotion]) -> list[PartMotion]:
    """Greedy cover: from the identity (``cands[0]``), add the candidate that adds the most fit no
    chosen motion gives (counted in the state where it adds less), while that is a part's worth.

    A point's fit under a motion is 1 - (cost / fit_tol)^2 (0 beyond), so a precise motion beats a
    blurred one: one motion halfway between two drawers' fits both within the tolerance, but each
    drawer's own motion still adds what the blur misses. Cheap (nearest-neighbour costs only), so it
    sifts dozens of candidates; near-duplicates of a chosen motion add nothing. Among candidates
    within ``cover_tie`` of the best gain the one the lifted matches back most is taken (a
    symmetric part's flip fits its points as well as its motion).
    """
    cfg = scene.cfg
    cands = [hinged(m, cfg.max_pitch * scene.extent, cfg.slide_deg) for m in cands]
    fit = {s: np.stack([scene.point_fit(m, s) for m in cands], 1) for s in STATES}
    chosen = [0]
    have = {s: fit[s][:, 0].copy() for s in STATES}
    while True:
        gain = np.min([np.clip(fit[s] - have[s][:, None], 0.0, None).sum(0) for s in STATES], axis=0)
        gain[chosen] = -1
        if gain.max() < scene.min_size:
            return [cands[k] for k in chosen]
        near = np.nonzero(gain >= cfg.cover_tie * gain.max())[0]
        k = int(near[0])
        if len(near) > 1:
            pts = scene.clouds["start"]
            k = int(max(near, key=lambda k: scene.match_support(cands[k], pts[fit["start"][:, k] > have["start"]])))
        chosen.append(k)
        for s in STATES:
            have[s] = np.maximum(have[s], fit[s][:, k])


def outvoted(scene: Scene, models: list[PartMotion], lab: dict[str, np.ndarray]) -> int | None:
    """The moving motion no lifted match inside its own labelled start region (``lab``: per state
    (M_s,) labels) backs while ``match_votes`` there back one other motion (the most such) that
    also fits the region (``outvote_fit`` of its soft fit there, or more), or None.

    A part's flip about its symmetry plane, or a motion that fits a door's far edge where the
    door's own motion is a millimetre off, can fit a region's geometry; the region's texture,
    followed by the matches, still moves with the true motion. A motion that does not fit the
    region is no alternative: a door with no matches of its own whose region took in a strip of
    the drawer beside it keeps its turn.
    """
    cfg = scene.cfg
    worst, most = None, cfg.match_votes - 1
    for k in range(1, len(models)):
        support = scene.match_supports(models, scene.clouds["start"][lab["start"] == k])
        if support[k] > 0:
            continue
        own = {s: lab[s] == k for s in STATES}
        fit = scene.soft_fit(models[k], own)
        other = max((c for j, c in enumerate(support)
                     if j != k and c > most and scene.soft_fit(models[j], own) >= cfg.outvote_fit * fit), default=0)
        if other > most:
            worst, most = k, other
    return worst


def distinct(scene: Scene, models: list[PartMotion]) -> list[PartMotion]:
    """``models`` without those that move no point of the object more than fit_tol away from
    where an earlier one moves it.

    Two such motions fit the same points, so neither has a seed (a point only it fits) and both
    would lose their regions to the other motions' growth; the split after the selection still
    parts two drawers that share one motion.
    """
    pts = scene.clouds["start"]
    keep: list[PartMotion] = []
    for m in models:
        if not any(np.linalg.norm(pts @ (m.R - k.R).T + (m.T - k.T), axis=1).max() < scene.fit_tol for k in keep):
            keep.append(m)
    return keep


def is_slide(m: PartMotion) -> bool:
    return bool(np.array_equal(m.R, np.eye(3)) and np.linalg.norm(m.T) > 0)


def parallel(scene: Scene, m: PartMotion, others: list[PartMotion], sel: dict[str, np.ndarray]) -> PartMotion:
    """Slide ``m`` or its length along the direction of another slide of ``others`` within
    ``snap_deg`` of it, whichever has the largest soft fit on :meth:`Scene.around` the points
    ``sel`` (per state (M_s,) flags: its label).

    Drawers of one cabinet slide along one axis, and a drawer whose label holds little more than
    its front (its sides slide along themselves, so every slide fits them and another drawer's
    region may take them) leaves its slide's sideways component to chance. The sides around the
    front tell the directions apart; a drawer that really slides at an angle to its neighbour keeps
    its own direction.
    """
    if not is_slide(m):
        return m
    cands = [m]
    for o in others:
        if not is_slide(o):
            continue
        d = o.T / np.linalg.norm(o.T)
        if 1e-3 < np.arccos(np.clip(m.T @ d / np.linalg.norm(m.T), -1.0, 1.0)) < np.radians(scene.cfg.snap_deg):
            cands.append(PartMotion(np.eye(3), (m.T @ d) * d, m.fitness, m.rmse, m.n_matches))
    if len(cands) == 1:
        return m
    region = scene.around(sel)
    return max(cands, key=lambda c: scene.soft_fit(c, region))


def select(scene: Scene, models: list[PartMotion]) -> list[PartMotion]:
    """Refit every motion on its labelled points until they settle; then drop, one at a time, the
    motion whose points need it least (:func:`needed`) while that is under ``drop_need`` of a
    part's worth, or else one that the matches in its region outvote (:func:`outvoted`); until
    nothing changes, at most ``rounds`` times.

    Refits come first: a rough motion (a drawer's slide registered as a 1-degree turn) is judged
    on what it fits once refitted, not before.
    """
    cfg = scene.cfg
    for _ in range(cfg.rounds):
        models = distinct(scene, models)
        _, lab = assign(scene, models)
        own = [{s: lab[s] == k for s in STATES} for k in range(len(models))]
        refit = [models[0]] + [parallel(scene, refit_labelled(scene, m, own[k]), models[:k] + models[k + 1:], own[k])
                               for k, m in enumerate(models[1:], 1)]
        if max(np.abs(as_matrix(a) - as_matrix(b)).max() for a, b in zip(models, refit)) >= 1e-4:
            models = refit
            continue
        need = needed(scene, models, lab)
        need[0] = np.inf  # the identity stays
        if need.min() < cfg.drop_need * scene.min_size:
            models = [m for i, m in enumerate(models) if i != int(need.argmin())]
            continue
        out = outvoted(scene, models, lab)
        if out is None:
            break
        models = [m for i, m in enumerate(models) if i != out]
    return models


def unexplained(scene: Scene, models: list[PartMotion], moved: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per state (M_s,) flags: the ``moved`` points none of ``models`` fits."""
    cost = scene.costs(models)
    return {s: moved[s] & (cost[s].min(1) >= scene.fit_tol) for s in STATES}


def find_motions(scene: Scene, moved: dict[str, np.ndarray], rng: np.random.Generator) -> list[PartMotion]:
    """The identity (the static base) and the rigid motions of the moving parts, start -> end
    (at most ``max_parts`` moving); ``moved``: per state (M_s,) flags where the identity is
    contradicted.

    Candidates from the matches and from patches are covered and selected; then, up to ``passes``
    times, motions of the moved points nothing explains are added -- each cluster of them registered
    on its own, and each patch of them refitted from the motions found so far -- and the selection
    runs again over old and new together (which may also replace an old motion by a better one),
    while it does not lose motions. The patches matter where parts touch, share a colour and move
    alike: their points are one cluster, whose registration is a blur of their motions that fits
    neither part's front, while a patch lies on one part and refits to its own motion.
    """
    max_parts = scene.cfg.max_parts
    cands = [IDENTITY] + ransac_candidates(scene, rng, 3 * max_parts)
    models = select(scene, cover(scene, cands + patch_candidates(scene, cands, moved)))
    for _ in range(scene.cfg.passes):
        extra = residual_candidates(scene, models, moved, rng, max_parts)
        if not extra:
            break
        extra += patch_candidates(scene, models[1:] + extra, unexplained(scene, models, moved))
        grown = select(scene, cover(scene, models + extra))
        if len(grown) < len(models):
            break
        grew = len(grown) > len(models)
        models = grown
        if not grew:
            break
    return models[: max_parts + 1]
