"""Parts found from the two states alone, with no masks: what moved, and how.

Multi-model rigid fitting over both states' fused depth, the part count decided by the data. The
stages, each a module of :mod:`recon.parts`, every threshold a field of
:class:`recon.parts.config.MotionConfig`:

1. :mod:`~recon.parts.evidence` -- each state's depth fused into a cloud; under a motion a point
   is consistent, contradicted (carried where the other state's views see through) or unknown;
   the scales every threshold is relative to (point spacing, depth noise measured on the static
   points, the pixel footprint).
2. :mod:`~recon.parts.candidates` -- candidate motions: the identity (the static base), sequential
   RANSAC on lifted SIFT matches, ICP of small patches of moved points, and later the clusters of
   moved points nothing explains; every fit redone as a joint moves (:mod:`~recon.parts.turns`: a
   slide, or a turn about a fixed line placed by the part's edges).
3. :mod:`~recon.parts.selection` -- a greedy cover over the candidates' soft fits, then rounds of
   labelling (:mod:`~recon.parts.growing`: region growing from seeds only one motion explains),
   refitting on the labels and dropping motions that nothing needs.
4. :mod:`~recon.parts.splitting` -- one motion's label split where its pieces are apart by a gap or
   a colour edge (parts that move alike), pieces another motion fits better relabelled; split
   pieces refitted on their own and selected again; then a sliding label whose faces across the
   slide lie at clearly different slide lengths (touching drawers of one colour pulled out a few
   millimetres apart) cut into them; labels left with under a part's worth of points dropped.
5. The points' labels rendered back into every view (a vote of the nearest labelled points).

Colour enters as chromaticity (shading scales a face's RGB, it does not change its chromaticity):
region growing pays dearly to cross a colour edge, and a colour edge splits one motion's label.
Without colour edges (one colour for all parts, or ``MotionConfig(colour=False)``) only the motion,
gaps and creases part the surface. Parts that did not move between the states cannot be told apart
from the base; the note in the returned labels says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from recon.parts.config import MotionConfig
from recon.parts.evidence import OTHER, Scene, free_space_votes, fuse, seen_through
from recon.parts.growing import fill_nearest, final_labels
from recon.parts.labels import PartLabels
from recon.parts.selection import find_motions, select
from recon.parts.splitting import reassign_pieces, split_disconnected, split_slides
from recon.parts.turns import refit_labelled
from twin.capture import STATES, Capture
from twin.errors import CaptureError


@dataclass(frozen=True)
class Scales:
    """The capture's own lengths the thresholds are relative to (metres)."""

    extent: float  # the object's size: the 1st-99th percentile box's diagonal over both states
    spacing: float  # the start cloud's median nearest-point distance
    footprint: float  # one pixel at the object's median depth
    tol: float  # free-space tolerance
    match_tol: float  # a lifted feature match agrees with a motion within this
    min_size: int  # a part's worth of points

    @classmethod
    def of(cls, capture: Capture, clouds: dict[str, np.ndarray], cfg: MotionConfig) -> "Scales":
        allp = np.vstack([clouds[s] for s in STATES])
        extent = float(np.linalg.norm(np.percentile(allp, 99, 0) - np.percentile(allp, 1, 0)))
        spacing = float(np.median(cKDTree(clouds["start"]).query(clouds["start"][:2000], k=2)[0][:, 1]))
        tol = max(cfg.tol_spacings * spacing, cfg.tol_extent * extent)
        # A lifted feature match is only as good as one pixel's footprint, far coarser than the
        # fused cloud's spacing: thresholds on matches use this.
        footprint = float(np.median([np.median(v.depth[v.mask & (v.depth > 0)]) / v.camera.K[0, 0]
                                     for s in STATES for v in capture.train(s) if (v.mask & (v.depth > 0)).any()]))
        match_tol = max(tol, cfg.match_pixels * footprint)
        min_size = max(cfg.min_part_points, int(cfg.min_part_fraction * min(len(clouds[s]) for s in STATES)))
        return cls(extent, spacing, footprint, tol, match_tol, min_size)


def discover_parts(capture: Capture, seed: int = 0, cfg: MotionConfig | None = None) -> PartLabels:
    """Part labels for a capture without masks, found from the motion between the two states
    (``seed``: the subsampling and RANSAC stream)."""
    from recon.correspondence import match_states
    from recon.data import train_views

    cfg = cfg or MotionConfig()
    rng = np.random.default_rng(seed)
    clouds, rgb, eyes, lifted = {}, {}, {}, {}
    for s in STATES:
        clouds[s], rgb[s], eyes[s], lifted[s] = fuse(capture.train(s), rng, cfg.max_points)
    sc = Scales.of(capture, clouds, cfg)
    moved = {s: seen_through(*free_space_votes(clouds[s], capture.train(OTHER[s]), sc.tol), cfg.seen_through)
             for s in STATES}
    if max(int(moved[s].sum()) for s in STATES) < sc.min_size:
        raise CaptureError(capture.root, "no part moved between the two states (the object is one rigid part); "
                                         "twin needs a moving part, or give --masks")
    matches = match_states(train_views(capture, "start"), train_views(capture, "end"), k=cfg.match_neighbours)
    scene = Scene(clouds, rgb, {s: capture.train(s) for s in STATES}, sc.tol, sc.match_tol, sc.extent, sc.min_size,
                  matches, moved, eyes, cfg)
    motions = find_motions(scene, moved, rng)
    if len(motions) == 1:
        raise CaptureError(capture.root, "no moving region could be registered between the two states; give --masks")
    labels_pts, K, motions = split_and_refit(scene, motions, moved)
    labels_pts, K = split_slides(scene, motions, labels_pts, K)
    labels_pts, K = drop_small(scene, labels_pts, K)
    if K == 1:
        raise CaptureError(capture.root, "the motions found between the two states hold no part's worth of points "
                                         "(a part sliding in its own plane shows no motion in depth); give --masks")
    notes = ["parts found from the motion between the two states (no masks); parts that did not move "
             "cannot be told apart from the static base"]
    return PartLabels(labels=into_views(capture, scene, lifted, labels_pts, K, cfg.vote_k), n_parts=K,
                      source="motion", static=0, notes=notes)


def split_and_refit(scene: Scene, motions: list, moved: dict[str, np.ndarray]
                    ) -> tuple[dict[str, np.ndarray], int, list]:
    """Per state (M_s,) point labels, their count and the motions they were grown from, from the
    selected ``motions``: labels grown, pieces reassigned and split (:mod:`recon.parts.splitting`).

    A split piece may be a part whose own motion the cover missed (a door a few degrees from its
    neighbour on one hinge line, both under one blurred motion): each piece is then refitted on its
    own points and the motions selected again; pieces that really move alike refit to one motion,
    which the selection merges, and the split parts them again.
    """
    grown = reassign_pieces(scene, motions, final_labels(scene, motions))
    labels_pts, K = split_disconnected(scene, motions, grown, moved)
    if K > len(motions):
        refitted = [motions[0]]
        for k in range(1, K):
            sel = {s: labels_pts[s] == k for s in STATES}
            src = motions[int(np.bincount(grown["start"][sel["start"]]).argmax())]
            refitted.append(refit_labelled(scene, src, sel))
        motions = select(scene, refitted)
        labels_pts, K = split_disconnected(scene, motions, reassign_pieces(scene, motions, final_labels(scene, motions)),
                                           moved)
    return labels_pts, K, motions


def drop_small(scene: Scene, labels: dict[str, np.ndarray], K: int) -> tuple[dict[str, np.ndarray], int]:
    """Per state (M_s,) labels without the moving labels that hold under a part's worth of points
    in both states together, and the number of labels left (the base, 0, stays).

    A motion the selection kept may end with (almost) no points once the labels are grown: a
    window's sash sliding in its own plane fits the identity as well as its own slide everywhere
    but at its edges. A label that small is no part; its points take the label of the nearest
    point of a kept label, and the kept labels are numbered in order.
    """
    count = sum(np.bincount(labels[s], minlength=K) for s in STATES)
    keep = np.nonzero((count >= scene.min_size) | (np.arange(K) == 0))[0]
    if len(keep) == K:
        return labels, K
    new = np.full(K, -1)
    new[keep] = np.arange(len(keep))
    lab = {s: new[labels[s]] for s in STATES}
    return {s: fill_nearest(scene.clouds[s], lab[s], lab[s] >= 0) for s in STATES}, len(keep)


def into_views(capture: Capture, scene: Scene, lifted: dict[str, list[tuple]], labels_pts: dict[str, np.ndarray],
               K: int, vote_k: int) -> dict[str, list[np.ndarray]]:
    """Per state, per training view (H,W) int32 labels (-1 off the object): each lifted pixel takes
    the majority label of its ``vote_k`` nearest labelled points."""
    out = {}
    for s in STATES:
        tree = scene.trees[s]
        views = []
        for v, (p, pix) in zip(capture.train(s), lifted[s]):
            img = np.full(v.depth.shape, -1, np.int32)
            if len(p):
                _, nn = tree.query(p, k=vote_k)
                votes = labels_pts[s][nn]
                img[pix[:, 0], pix[:, 1]] = np.stack([(votes == k).sum(1) for k in range(K)], 1).argmax(1)
            views.append(img)
        out[s] = views
    return out
