"""Choosing where the reconstruction's part labels come from, by what the capture holds.

* the capture's ``semantic/`` labels agree across views and states -> used as they are;
* they do not (a per-view segmenter's output), or the user gave ``--masks`` -> made consistent
  by multi-view mask matching (:mod:`recon.parts.consistency`);
* there are none -> parts are found from the two states' geometry alone (:mod:`recon.parts.motion`).

Every threshold of the three is a field of :class:`recon.parts.config.PartsConfig`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from recon.parts.config import PartsConfig
from recon.parts.labels import PartLabels, labels_from_capture
from twin.capture import STATES, Capture, View
from twin.errors import CaptureError, InputError


def _agreement(a: View, b: View, max_points: int = 4000, rng=None, depth_tol: float = 0.01) -> tuple[int, int]:
    """(agreeing, compared) labelled pixels of ``a`` re-projected into ``b`` where ``b`` sees the
    same surface (depth within ``depth_tol`` m)."""
    rng = rng or np.random.default_rng(0)
    pts, pix = a.points(a.labels >= 0)
    if len(pts) == 0:
        return 0, 0
    if len(pts) > max_points:
        sel = rng.choice(len(pts), max_points, replace=False)
        pts, pix = pts[sel], pix[sel]
    uv, z = b.camera.project(pts)
    H, W = b.depth.shape
    j, i = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    ok = (i >= 0) & (i < H) & (j >= 0) & (j < W) & (z > 0)
    i, j, z, pix = i[ok], j[ok], z[ok], pix[ok]
    seen = (b.depth[i, j] > 0) & (np.abs(b.depth[i, j] - z) < depth_tol) & (b.labels[i, j] >= 0)
    la = a.labels[pix[seen, 0], pix[seen, 1]]
    lb = b.labels[i[seen], j[seen]]
    return int((la == lb).sum()), int(seen.sum())


def label_agreement(capture: Capture, pairs_per_view: int = 2, depth_tol: float = 0.01) -> float:
    """How often a part label keeps its id when re-projected into the nearest other views (0..1).

    Consistent labels (MPArt-90, ``twin synth --masks consistent``) score close to 1; per-view
    segmenter labels score near chance.
    """
    agree = total = 0
    for s in STATES:
        views = capture.train(s)
        centres = np.array([v.camera.center for v in views])
        for ia, a in enumerate(views):
            d = np.linalg.norm(centres - centres[ia], axis=1)
            d[ia] = np.inf
            for ib in np.argsort(d)[:pairs_per_view]:
                g, n = _agreement(a, views[ib], depth_tol=depth_tol)
                agree, total = agree + g, total + n
    return agree / total if total else 0.0


LABEL_MODES = ("auto", "capture", "consistency", "motion")


def part_labels_for(capture: Capture, mode: str = "auto", masks: Path | None = None,
                    cfg: PartsConfig | None = None) -> PartLabels:
    """The part labels for ``capture``: ``mode`` is one of :data:`LABEL_MODES`; ``masks`` a folder
    of the user's own per-view masks (then ``mode`` is not asked)."""
    cfg = cfg or PartsConfig()
    if mode not in LABEL_MODES:
        raise InputError(None, f"got {mode!r}; expected one of {', '.join(LABEL_MODES)}", "--labels")
    if masks is not None:
        from recon.parts.consistency import consistent_labels, read_user_masks

        return consistent_labels(capture, read_user_masks(capture, masks), source="user", cfg=cfg.masks)
    if mode == "auto":
        if capture.has_labels:
            agree = label_agreement(capture, depth_tol=cfg.agreement_depth)
            mode = "capture" if agree >= cfg.consistent_agreement else "consistency"
        else:
            mode = "motion"
    if mode == "capture":
        return labels_from_capture(capture)
    if mode == "consistency":
        if not capture.has_labels:
            raise CaptureError(capture.root, "--labels consistency needs per-view masks (semantic/ or --masks)")
        from recon.parts.consistency import consistent_labels

        return consistent_labels(capture, {s: [v.labels for v in capture.train(s)] for s in STATES},
                                 source="consistency", cfg=cfg.masks)
    from recon.parts.motion import discover_parts

    return discover_parts(capture, cfg=cfg.motion)
