"""Part labels handed to the reconstruction: per-view masks with ids consistent across views and states.

This is the interface between part discovery and reconstruction. Whatever produced the labels
(the capture's own ``semantic/``, multi-view mask consistency, motion-based discovery, a user's
``--masks`` folder), :func:`recon.pipeline.reconstruct` takes a :class:`PartLabels` and never
looks at where it came from. Label ids are 0..N-1; which one is the static part is decided by
the reconstruction (the part that does not move), unless ``static`` says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from twin.capture import STATES, Capture
from twin.errors import CaptureError


@dataclass
class PartLabels:
    """Consistent part labels for the training views of both states.

    Attributes:
        labels: ``labels[state][i]`` (H,W) int32 for the i-th training view of ``state``;
            -1 = background or unlabelled, 0..n_parts-1 = a part.
        n_parts: number of parts (the static base included).
        source: ``capture`` (consistent semantic/ labels), ``consistency`` (per-view masks made
            consistent), ``motion`` (found from the two states without masks) or ``user``.
        static: the static part's id if the producer knows it, else None.
        notes: anything the producer wants recorded in the twin (e.g. parts that could not be
            told apart because they did not move).
    """

    labels: dict[str, list[np.ndarray]]
    n_parts: int
    source: str
    static: int | None = None
    notes: list[str] = field(default_factory=list)

    def pixel_counts(self) -> np.ndarray:
        """(n_parts,) labelled pixels per part over all views and states."""
        counts = np.zeros(self.n_parts, np.int64)
        for s in self.labels:
            for lab in self.labels[s]:
                ids, c = np.unique(lab[lab >= 0], return_counts=True)
                counts[ids] += c
        return counts


def labels_from_capture(capture: Capture) -> PartLabels:
    """Use the capture's own ``semantic/`` labels, which must be consistent across views and states.

    Ids are remapped to 0..N-1 in increasing order of the original ids.
    """
    if not capture.has_labels:
        raise CaptureError(capture.root, "the capture has no semantic/ part labels for every training view")
    ids = sorted({int(i) for s in STATES for v in capture.train(s) for i in np.unique(v.labels) if i >= 0})
    if len(ids) < 2:
        raise CaptureError(capture.root, f"semantic/ labels name {len(ids)} part(s); an articulated object needs >= 2")
    lut = {old: new for new, old in enumerate(ids)}
    out = {}
    for s in STATES:
        out[s] = []
        for v in capture.train(s):
            lab = np.full(v.labels.shape, -1, np.int32)
            for old, new in lut.items():
                lab[v.labels == old] = new
            lab[~v.mask] = -1
            out[s].append(lab)
    return PartLabels(labels=out, n_parts=len(ids), source="capture")


def score_labels(labels: dict[str, list[np.ndarray]], truth: dict[str, list[np.ndarray]]) -> dict:
    """Found part labels against true ones: pixel accuracy per state after the best permutation of ids
    (one for both states, Hungarian), the true part count, per-part IoU (both states pooled), and
    ``mapping``: found id -> the true id it was paired with (pairs with pixels on both sides).

    Args:
        labels, truth: ``[state][i]`` (H,W) int ids, -1 = none; pixels with a true id are scored.
    """
    K = max(int(max(l.max() for s in labels for l in labels[s])) + 1,
            int(max(t.max() for s in truth for t in truth[s])) + 1)
    C = np.zeros((K, K))
    for s in truth:
        for lab, t in zip(labels[s], truth[s]):
            m = t >= 0
            np.add.at(C, (np.clip(lab[m], 0, K - 1), t[m]), 1)
    r, c = linear_sum_assignment(-C)
    mapping = dict(zip(r, c))
    acc = {}
    for s in truth:
        hit = tot = 0
        for lab, t in zip(labels[s], truth[s]):
            m = t >= 0
            pred = np.vectorize(lambda x: mapping.get(x, -9))(lab[m]) if m.any() else np.zeros(0)
            hit += (pred == t[m]).sum()
            tot += m.sum()
        acc[s] = hit / max(tot, 1)
    n_true = len({int(v) for s in truth for t in truth[s] for v in np.unique(t) if v >= 0})
    ious = []
    for a, b in zip(r, c):
        if C[:, b].sum() == 0:
            continue
        inter = C[a, b]
        ious.append(inter / (C[a, :].sum() + C[:, b].sum() - inter))
    return {"accuracy": acc, "parts_true": n_true, "min_iou": float(min(ious)) if ious else 0.0,
            "ious": [round(float(x), 4) for x in ious],
            "mapping": {int(a): int(b) for a, b in mapping.items() if C[a, :].sum() > 0 and C[:, b].sum() > 0}}
