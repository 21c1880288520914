"""One motion's label cut into parts: pieces apart by a gap or a colour edge.

Two drawers on one axis opening by nearly the same amount have one motion within the sensor's
noise; they are two parts where their surfaces do not touch or where the colour changes between
them. Parts that share a colour, touch and move alike (two identical drawers opened by the same
amount) stay one part: nothing in two RGB-D states tells them apart.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from recon.motion_init import PartMotion
from recon.parts.evidence import Scene, clusters
from twin.capture import STATES


def pieces(scene: Scene, m: PartMotion, labels: dict[str, np.ndarray], k: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pieces of label ``k`` (motion ``m``; ``labels`` per state (M_s,)): (N,) start and (N',)
    end point indices with the label, and for each the (N,) / (N',) index of its piece.

    A piece is a connected component of the start points with the label, linked by steps under
    ``split_gap`` or ``split_spacings`` point spacings (sampling holes in one part's surface reach
    about a pixel's footprint) and not across a colour edge. End points follow the piece whose
    start points, moved by ``m``, lie nearest.
    """
    idx = np.nonzero(labels["start"] == k)[0]
    eidx = np.nonzero(labels["end"] == k)[0]
    owner = np.zeros(len(idx), np.int64)
    if len(idx) == 0 or len(eidx) == 0:
        return idx, eidx, owner, np.zeros(len(eidx), np.int64)
    S = scene.clouds["start"]
    cfg = scene.cfg
    groups = clusters(S[idx], max(cfg.split_gap, cfg.split_spacings * scene.spacing["start"]), 1,
                      scene.chroma["start"][idx], scene.colour_tol)
    for i, piece in enumerate(groups):
        owner[piece] = i
    _, nn = cKDTree(S[idx] @ m.R.T + m.T).query(scene.clouds["end"][eidx])
    return idx, eidx, owner, owner[nn]


def reassign_pieces(scene: Scene, models: list[PartMotion], labels: dict[str, np.ndarray]
                    ) -> dict[str, np.ndarray]:
    """Per state (M_s,) labels where each piece (:func:`pieces`) of a moving label that another
    motion fits clearly better (``reassign_ratio`` times the soft fit, plus ``reassign_margin`` of
    a part's worth) takes that motion's label.

    Region growing hands a point to the motion that reaches it first, not to the one that fits it:
    a drawer whose own motion has few seeds (its faces slide along themselves, so other slides fit
    them too) is grown into from its neighbour's region, across the colour edge between them. The
    piece would then be a part of its own to the split, which cannot refit its slide from faces
    that slide along themselves.
    """
    cfg = scene.cfg
    out = {s: labels[s].copy() for s in STATES}
    fit = {s: np.stack([scene.point_fit(m, s) for m in models], 1) for s in STATES}
    for k in range(1, len(models)):
        idx, eidx, owner, e_owner = pieces(scene, models[k], labels, k)
        for i in range(owner.max() + 1 if len(idx) else 0):
            got = fit["start"][idx[owner == i]].sum(0) + fit["end"][eidx[e_owner == i]].sum(0)
            j = int(got.argmax())
            if j != k and got[j] >= cfg.reassign_ratio * got[k] + cfg.reassign_margin * scene.min_size:
                out["start"][idx[owner == i]] = j
                out["end"][eidx[e_owner == i]] = j
    return out


def split_disconnected(scene: Scene, models: list[PartMotion], labels: dict[str, np.ndarray],
                       moved: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
    """Per state (M_s,) labels with every moving label split into its separate pieces
    (:func:`pieces`), and the number of labels.

    A piece becomes a part of its own if it holds a part's worth of points in both states and half
    a part's worth of them, in one state, is seen to have ``moved`` (per state (M_s,) flags: the
    identity is contradicted there; a piece of the base that the label grew into is not); every
    other piece joins the part piece most of its points lie nearest (the fragments of a drawer's
    sides belong to that drawer, not to the largest piece).
    """
    out = {s: labels[s].copy() for s in STATES}
    n = len(models)
    for k in range(1, len(models)):
        if (labels["start"] == k).sum() < 2 * scene.min_size:
            continue
        idx, eidx, owner, e_owner = pieces(scene, models[k], labels, k)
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
