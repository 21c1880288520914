"""Every threshold of finding part labels, in objects a caller can set.

:class:`PartsConfig` holds the choice between the capture's labels and the consistency stage
(:mod:`recon.parts.source`), :class:`MaskConfig` the multi-view mask consistency
(:mod:`recon.parts.consistency`), :class:`MotionConfig` the mask-free discovery
(:mod:`recon.parts.motion` and its stages). Lengths are metres; "x tol", "x spacing", "x footprint"
mark a threshold relative to a scale measured on the capture (:class:`recon.parts.evidence.Scene`
says which); angles are degrees where the name says so. The defaults are the values the benchmarks
in docs/part_discovery.md and docs/heldout.md were measured with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace


@dataclass(frozen=True)
class MotionConfig:
    """Mask-free discovery: parts found from the motion between the two states."""

    # ---------------------------------------------------------------- fused clouds and scales
    max_points: int = 60000  # per state: the fused cloud is subsampled to this many points
    neighbours: int = 8  # nearest points of the neighbour graph (normals, region growing)
    tol_spacings: float = 3.0  # free-space tolerance: this x the cloud's median spacing ...
    tol_extent: float = 0.004  # ... or this x the object's extent, the larger
    fit_tol_p90: float = 2.0  # a point fits a motion within this x the static points' 90th-percentile residual ...
    min_fit_tol: float = 0.003  # ... and at least this (m); at most the free-space tolerance
    cost_cap: float = 3.0  # x tol: a point's cost is capped here (a point that lands nowhere)
    edge_spacings: float = 2.0  # x spacing: a landing point further than this off its nearest is beyond an edge
    min_part_fraction: float = 0.01  # of a state's points: fewer explained points than this is not a part ...
    min_part_points: int = 60  # ... and never fewer than this
    # ---------------------------------------------------------------- lifted feature matches
    match_pixels: float = 1.5  # x footprint: a lifted match agrees with a motion within this (at least tol)
    match_votes: int = 3  # matches in a region backing another motion, none backing its own: its motion goes
    outvote_fit: float = 0.5  # ... if that other motion has this share of the region's soft fit
    match_neighbours: int = 3  # nearest views of the other state searched for matches
    ransac_gate: float = 0.6  # x match gate: RANSAC inlier distance of a match-fitted motion
    ransac_min_inliers: int = 5
    matched_radius: float = 0.03  # m: a match-fitted motion is refitted on the points this close to its inliers
    # ---------------------------------------------------------------- free space
    seen_through: int = 2  # views that must see through a moved point (and more than see it) to contradict it
    # ---------------------------------------------------------------- what a joint moves like
    slide_deg: float = 5.0  # a fit turning by less is redone as a pure translation
    max_pitch: float = 0.1  # x extent: a turn shifting further along its axis has the shift removed
    icp_voxel_extent: float = 0.005  # x extent: voxel of the refits' ICP ...
    min_icp_voxel: float = 0.003  # ... at least this (m)
    # ---------------------------------------------------------------- region growing (recon/parts/growing.py)
    seed_agreement: float = 0.5  # a seed needs this share of its neighbours seeds of the same motion
    texture_scale: float = 0.02  # a step costs (1 + (texture mismatch / this)^2) times its length
    crease: float = 10.0  # an edge across a 90-degree crease costs 1 + this times its length
    colour_edge: float = 1e6  # an edge across a colour edge costs 1 + this times its length
    colour: bool = True  # use colour edges at all (off: only motion, gaps and creases part the surface)
    colour_p90: float = 5.0  # a colour edge: chromaticity steps over this x the steps' 90th percentile ...
    min_colour_step: float = 0.02  # ... and over this (chromaticity; sensor noise stays well under it)
    cross_checks: int = 2  # relabelling rounds in which each state's labels constrain the other's
    # ---------------------------------------------------------------- a turn's polish (recon/parts/turns.py)
    polish_evals: int = 400  # Nelder-Mead evaluations of a turn's soft fit
    polish_points: int = 4000  # per state: a turn is polished on at most this many of its points
    polish_step_deg: float = 1.0  # first simplex steps of the rotation ...
    polish_step_m: float = 0.01  # ... and of the line's position (m)
    polish_gain: float = 0.05  # x part size: a polish gaining less soft fit is not taken
    ridge_steps: int = 60  # a turn's line is scanned along its part's width in slides of 1/this of it ...
    ridge_reach: float = 1 / 3  # ... up to this share of the width either way
    facing_deg: float = 120.0  # a point lands only on a face whose normal is within this of its own (polish only)
    facing_k: int = 8  # nearest points searched for one that faces a point's way
    grazing_cos: float = 0.25  # a face seen at a smaller cosine to its normal has no side for the facing test
    # ---------------------------------------------------------------- candidates (recon/parts/candidates.py)
    patch_extent: float = 1 / 12  # x extent: cubes of moved points registered on their own ...
    min_patch: float = 0.06  # ... at least this (m) wide
    patch_share: float = 0.3  # a patch is registered from the motion fitting this share of it, else left to the residual pass
    patch_points: float = 0.25  # x part size: smaller patches are not registered
    residual_link: float = 2.5  # x tol: moved points nothing explains are clustered at this distance
    # ---------------------------------------------------------------- selection (recon/parts/selection.py)
    cover_tie: float = 0.9  # candidates within this share of the best gain are told apart by the matches
    need_margin: float = 0.1  # of a point's soft fit: smaller losses are one part's fits differing in precision
    drop_need: float = 0.5  # x part size: a motion whose points lose less without it is dropped
    snap_deg: float = 20.0  # a slide within this of another slide's direction is also tried along that direction
    rounds: int = 12  # label-and-refit-or-drop rounds per selection
    passes: int = 3  # outer passes adding motions for moved points nothing explains
    max_parts: int = 24  # moving parts at most
    # ---------------------------------------------------------------- splitting (recon/parts/splitting.py)
    split_gap: float = 0.02  # m: pieces of one label further apart than this (or 4 spacings) are separate ...
    split_spacings: float = 4.0  # ... (x spacing)
    split_gap_extent: float = 0.03  # ... the gap at most this x the object's extent (a small object's gaps are small)
    reassign_ratio: float = 1.25  # a piece another motion fits this much better (soft fit) ...
    reassign_margin: float = 0.25  # ... and by this x part size more takes that motion's label
    slide_face_deg: float = 30.0  # a face within this of across a slide fixes the slide's length
    slide_smooth_k: int = 12  # a face point's slide length is the median over this many nearest face points
    slide_split_sigmas: float = 3.0  # one slide's label is cut where two regions' lengths differ by this x their noise ...
    slide_split_agreement: float = 0.9  # ... and this share of the points' nearest points lie in their own region
    slide_split_min_faces: float = 0.5  # x part size: face points each region holds at least
    slide_split_plane: float = 0.98  # the regions are parted by a plane along the slide if it puts this share of faces right
    # ---------------------------------------------------------------- labels back into the views
    vote_k: int = 5  # nearest labelled points voting for each pixel

    @property
    def facing_cos(self) -> float:
        return float(math.cos(math.radians(self.facing_deg)))

    def with_(self, **kw) -> "MotionConfig":
        return replace(self, **kw)


@dataclass(frozen=True)
class MaskConfig:
    """Multi-view mask consistency: per-view masks whose ids mean nothing across views made consistent."""

    neighbours: int = 6  # views each view's masks are matched with (graph method)
    iou_edge: float = 0.5  # matched masks with a lower IoU are not linked (graph method)
    min_view_fraction: float = 0.15  # a part appears in at least this share of a state's views ...
    min_views: int = 3  # ... and in at least this many
    merge_distance: float = 0.02  # m: components whose points mostly lie this close are one part (graph method) ...
    merge_fraction: float = 0.6  # ... "mostly": this share of them
    min_mask_pixels: int = 20  # smaller masks are noise
    vote_k: int = 8  # nearest part points voting for each pixel's label
    depth_tol: float = 0.003  # m: a re-projected point is seen by a view if its depth agrees within this
    # plus the depth change across one pixel there (a slanted surface)
    same_mask_vote: float = 0.8  # neighbouring points are one part when this share of the views seeing both agree ...
    min_agree: int = 3  # ... and at least this many views read them alike ...
    min_agree_few_views: int = 2  # ... or this many with fewer than few_views views per state
    few_views: int = 24
    clean_mask: float = 0.9  # a mask whose pixels fall this much in one part keeps its own (pixel-exact) outline
    vote_points: int = 40000  # lifted points per state used for the vote
    vote_neighbours: int = 10  # neighbour graph of the vote
    min_part_fraction: float = 0.005  # of the voted points: a smaller component is not a part ...
    min_part_points: int = 30  # ... nor one of fewer points
    cover_spacings: float = 5.0  # a pixel further than this x the points' spacing from every voted point is not covered
    merged_second_share: float = 0.015  # a mask whose points fall this much in a second mask of the other views spans parts
    merged_min_hits: int = 10  # readings of a mask in a view needed to count its second share there
    tie_distance: float = 0.005  # m: the states' parts overlap in 3D where their points lie this close
    tie_overlap_weight: float = 0.25  # weight of that overlap beside the feature matches tying the states
    one_state_fragment: float = 0.5  # a part one state shows, under this x the smallest two-state part, is a fragment

    def with_(self, **kw) -> "MaskConfig":
        return replace(self, **kw)


@dataclass(frozen=True)
class PartsConfig:
    """Where the part labels come from, and the thresholds of each way of making them."""

    consistent_agreement: float = 0.9  # share of re-projected labelled pixels keeping their id: the capture's labels are consistent
    agreement_depth: float = 0.01  # m: a re-projected pixel is compared where the other view's depth agrees within this
    motion: MotionConfig = field(default_factory=MotionConfig)
    masks: MaskConfig = field(default_factory=MaskConfig)


def read_parts_config(path) -> PartsConfig:
    """:class:`PartsConfig` from a JSON file (``twin reconstruct --parts-options``): an object with
    any of ``consistent_agreement``, ``agreement_depth``, ``motion`` and ``masks`` (objects of
    :class:`MotionConfig` / :class:`MaskConfig` fields); what is not given keeps its default. Every
    bad field raises :class:`twin.errors.InputError` naming it."""
    from pathlib import Path

    from twin.errors import InputError, read_json

    path = Path(path)
    try:
        data = read_json(path)
    except OSError as exc:
        raise InputError(path, f"cannot read part-label options: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(path, "expected a JSON object of part-label options")
    top = PartsConfig()
    nested = {"motion": top.motion, "masks": top.masks}
    plain = {k: v for k, v in data.items() if k not in nested}
    out = {name: _fields(path, default, data[name], name) for name, default in nested.items() if name in data}
    return replace(_fields(path, top, plain, None), **out)


def _fields(path, default, given, where: str | None):
    """``default`` (a config dataclass) with the fields of the JSON object ``given`` replaced, each
    checked against its default's type (a bool, a count >= 0, a number >= 0)."""
    from dataclasses import fields

    from twin.errors import InputError, is_number

    name = where or "part-label options"
    if not isinstance(given, dict):
        raise InputError(path, f"expected an object of {type(default).__name__} fields", where)
    every = sorted(f.name for f in fields(default))
    known = {k for k in every if not isinstance(getattr(default, k), (MotionConfig, MaskConfig))}
    unknown = sorted(set(given) - known)
    if unknown:
        raise InputError(path, f"unknown {name} field(s) {unknown}; known: {every}")
    out = {}
    for key, v in given.items():
        at = f"{where}.{key}" if where else key
        was = getattr(default, key)
        if isinstance(was, bool):
            if not isinstance(v, bool):
                raise InputError(path, f"expected true or false, got {v!r}", at)
        elif isinstance(was, int):
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise InputError(path, f"expected a whole number >= 0, got {v!r}", at)
        elif not is_number(v) or v < 0:
            raise InputError(path, f"expected a number >= 0, got {v!r}", at)
        out[key] = float(v) if isinstance(was, float) else v
    return replace(default, **out)
