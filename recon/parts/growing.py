"""Which motion each point belongs to, given the motions: region growing from unambiguous seeds.

A face that two motions both fit (the bottom of a drawer sliding along itself fits the drawer's
slide and the identity) must not go to whichever fits its points a millimetre better. So every
motion grows over the surface (Dijkstra on the neighbour graph) from its *seeds*, points only it
explains, and a point takes the motion that reaches it first; a motion never grows through a point
it carries into free space.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from recon.motion_init import PartMotion
from recon.parts.config import MotionConfig
from recon.parts.evidence import OTHER, Scene
from twin.capture import STATES


def seeds(cost: np.ndarray, contra: np.ndarray, land: np.ndarray, contra_other: np.ndarray, nbr: np.ndarray,
          tol: float, agreement: float = MotionConfig.seed_agreement) -> np.ndarray:
    """(M, K) seeds: points consistent with one motion and contradicted under every other, here or
    where that motion carries them in the other state, of whose (M, k) neighbours ``nbr`` at least
    the share ``agreement`` are seeds of the same motion.

    ``cost`` (M, K): each point's cost (m) under each motion, consistent below ``tol``;
    ``contra`` (M, K): contradicted; ``land`` (M, K): the index of the other state's point each
    motion carries a point onto; ``contra_other`` (M_o, K): the other state's contradictions. If
    motion k is the point's own, the point it lands on is the same piece of surface seen in the
    other state, so a motion contradicted there is ruled out here too: a drawer's front moved by a
    shorter drawer's slide may land hidden behind its end pose, and only its end pose, moved back,
    lands in free space.
    """
    M, K = cost.shape
    cons = cost < tol
    best = cost.argmin(1)
    rows = np.arange(M)
    against = contra | contra_other[land[rows, best]]
    against[rows, best] = False
    unique = cons[rows, best] & (cons.sum(1) == 1) & (against.sum(1) == K - 1) & ~contra[rows, best]
    seed = unique & ((unique[nbr] & (best[nbr] == best[:, None])).mean(1) >= agreement)
    out = np.zeros((M, K), bool)
    out[np.nonzero(seed)[0], best[seed]] = True
    return out


def grow(cost: np.ndarray, contra: np.ndarray, seeds: np.ndarray, nbr: np.ndarray,
         dist: np.ndarray, texture: np.ndarray, texture_scale: float = MotionConfig.texture_scale
         ) -> tuple[np.ndarray, np.ndarray]:
    """(M,) labels and (M,) reached flags by region growing from (M, K) ``seeds``.

    Every motion grows from its seeds over the neighbour graph (``nbr`` (M, k) indices, ``dist``
    (M, k) edge lengths) through points it does not contradict (``contra`` (M, K)), and a point
    takes the motion that reaches it first. A step costs (1 + (mismatch / ``texture_scale``)^2)
    times its length where the motion carries the texture onto a different texture (``texture``
    (M, K) mismatch): the geometry of a drawer's bottom fits every drawer's slide, its texture only
    its own. Points no seed reaches keep their cheapest motion (``cost`` (M, K)), unreached.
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
        wk = w * (1.0 + ((texture[rows, k] + texture[cols, k]) / (2 * texture_scale)) ** 2)
        g = coo_matrix((wk[on], (rows[on], cols[on])), shape=(M, M)).tocsr()
        reach[:, k] = dijkstra(g, directed=False, indices=src, min_only=True)
    labels = reach.argmin(1)
    reached = np.isfinite(reach.min(1))
    labels[~reached] = cost.argmin(1)[~reached]
    return labels, reached


def label(scene: Scene, models: list[PartMotion]) -> tuple[dict, dict, dict]:
    """Per state, (M_s, K) costs, (M_s,) labels and (M_s,) reached flags of the points under
    ``models`` (K motions, the identity first).

    Seeds are shared between the states: a point consistent with motion k whose landing point in
    the other state is a seed of k is a seed too. That gives a cabinet's top face, which a drawer's
    slide maps onto itself, to the base: in the state where the drawer is further in, the face's
    front strip moved outward lands in free space. Then, ``cross_checks`` times, each state's
    labels constrain the other's: a motion may not carry a point onto a point the other state gives
    to another motion.
    """
    cfg = scene.cfg
    cost = scene.costs(models)
    contra = {s: np.stack([scene.contradicted(m)[s] for m in models], 1) for s in STATES}
    land = {s: np.stack([scene.fit(m)[s][1] for m in models], 1) for s in STATES}
    texture = {s: np.stack([scene.fit(m)[s][2] for m in models], 1) for s in STATES}
    cons = {s: cost[s] < scene.fit_tol for s in STATES}
    lab, reached, prev = {}, {}, None
    for _ in range(1 + cfg.cross_checks):
        block = dict(contra)
        if prev is not None:
            K = len(models)
            block = {s: contra[s] | (cons[s] & (prev[OTHER[s]][land[s]] != np.arange(K)[None, :]))
                     for s in STATES}
        own = {s: seeds(cost[s], block[s], land[s], block[OTHER[s]], scene.nbr[s], scene.fit_tol, cfg.seed_agreement)
               for s in STATES}
        for s in STATES:
            sd = own[s].copy()
            for k in range(len(models)):
                sd[:, k] |= cons[s][:, k] & own[OTHER[s]][land[s][:, k], k]
            sd[sd.sum(1) > 1] = False
            lab[s], reached[s] = grow(cost[s], block[s], sd, scene.nbr[s], scene.nbr_dist[s], texture[s],
                                      cfg.texture_scale)
        prev = {s: lab[s].copy() for s in STATES}
    return cost, lab, reached


def assign(scene: Scene, models: list[PartMotion]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per state, (M_s, K) costs and (M_s,) labels (:func:`label`)."""
    cost, lab, _ = label(scene, models)
    return cost, lab


def fill_nearest(points: np.ndarray, labels: np.ndarray, known: np.ndarray) -> np.ndarray:
    """(M,) ``labels`` with every point not ``known`` ((M,) flags) given the label of the nearest
    known one of the (M,3) ``points``; unchanged where none or all are known."""
    out = labels.copy()
    if known.any() and (~known).any():
        _, nn = cKDTree(points[known]).query(points[~known])
        out[~known] = labels[known][nn]
    return out


def final_labels(scene: Scene, models: list[PartMotion]) -> dict[str, np.ndarray]:
    """Per state (M_s,) labels (:func:`label`); points no motion's region reaches take the nearest
    reached point's."""
    _, lab, reached = label(scene, models)
    return {s: fill_nearest(scene.clouds[s], lab[s], reached[s]) for s in STATES}
