"""``twin synth``: render a ground-truth twin as a two-state RGB-D capture, with the peers' ``gt/``.

Writes (atomically) the capture in the ArtGS / MPArt-90 layout, ``gt/trans.json`` and the per-state
ground-truth meshes under the peers' file names, the ground-truth twin in ``gt/twin/``, the
object as a URDF with meshes in ``gt/urdf/`` and every view's exact camera-to-world (OpenCV
convention, metres, the object's world frame; the written poses carry the pose noise and, with
``unregistered``, the end recording's frame) in ``gt/cameras.json``
(``[state][split]`` -> one (4,4) per view, in the views' order).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Literal

import numpy as np
import trimesh

from twin.atomic import atomic_directory
from twin.camera import Camera
from twin.capture import STATES, Capture, View, write_capture_into
from twin.geometry import rotation_about_axis
from twin.model import Twin
from twin.synth.render import Renderer, sample_cameras, textured
from twin.synth.scene import add_scene, make_scene

MaskMode = Literal["consistent", "inconsistent", "none"]


@dataclass
class SynthOptions:
    """How to render a capture. Defaults fit a CPU; :meth:`paper` is the MPArt-90 protocol.

    Attributes:
        views: training views per state.
        test_views: test views per state.
        resolution: image width = height in pixels.
        masks: part labels written to ``semantic/``: the true part index in every view
            (``consistent``), per-view relabelled with random merges and splits like a per-view
            segmenter (``inconsistent``), or none.
        depth_noise_mm: std of Gaussian depth noise (mm), growing with depth squared from 1 m.
        depth_holes: fraction of object pixels dropped from the depth map, in blobs.
        flying_pixels: fraction of the object's edge pixels (next to the background or a depth jump
            of over ``FLYING_JUMP``) whose depth is a mix of theirs and what lies behind the edge, as
            time-of-flight and stereo sensors return at depth edges (background: 2-20 cm behind).
        depth_step_mm: depth quantisation step at 1 m (mm), growing with depth squared like a stereo
            or structured-light sensor's disparity step; 0: none.
        exposure_change: std of the end recording's colour gain against the start's (a global
            exposure change and a per-channel white-balance change, each this std), as two
            recordings made apart get.
        pose_noise_deg, pose_noise_mm: std of the error added to the *written* camera poses.
        pose_drift: each state is written as a recording: its views in the order of a walk round the
            object (by azimuth, as a hand-held scan goes), the pose error a random walk along it from
            an exact first view (odometry's frame), as SLAM and visual odometry drift, reaching the
            stds at the last view; otherwise the error is independent per view.
        unregistered: the end state is written as a second recording in its own frame: every end
            camera (train and test) moved by one random rigid transform (a rotation uniform over all
            directions and angles, a shift of 0.3-1 m), ``state_frames = separate``.
        scene: the object stands on a floor with a box beside it (:mod:`twin.synth.scene`): colour and
            depth show them, alpha stays the object's silhouette, and the cameras stay 10-70 deg above
            the object's centre (never under the floor).
        one_colour: every part painted the first part's colour (each keeps its own texture): no
            part-coded hue separates the parts, as on a real object made of one material.
        merge_p, split_p: per-view probability that an inconsistent mask merges two parts / splits one.
        seed: seeds cameras, noise and mask scrambling (the object has its own seed).
    """

    views: int = 32
    test_views: int = 8
    resolution: int = 128
    masks: MaskMode = "consistent"
    depth_noise_mm: float = 0.0
    depth_holes: float = 0.0
    flying_pixels: float = 0.0
    depth_step_mm: float = 0.0
    exposure_change: float = 0.0
    pose_noise_deg: float = 0.0
    pose_noise_mm: float = 0.0
    pose_drift: bool = False
    unregistered: bool = False
    scene: bool = False
    one_colour: bool = False
    merge_p: float = 0.15
    split_p: float = 0.15
    angle_x: float = 0.8
    seed: int = 0

    @classmethod
    def paper(cls, **kw) -> "SynthOptions":
        return cls(**{"views": 100, "test_views": 20, "resolution": 800, **kw})


def object_extent(twin: Twin) -> tuple[np.ndarray, np.ndarray]:
    """Centre (3,) of the object's bounding box over its rest and observed states, and hull points (N,3)."""
    pts = []
    for cfg in (twin.zero_config(), twin.state_config("start"), twin.state_config("end")):
        for m in twin.posed_meshes(cfg).values():
            pts.append(m.vertices)
    pts = np.vstack(pts)
    center = (pts.min(0) + pts.max(0)) / 2
    hull = trimesh.convex.convex_hull(pts).vertices
    return center, np.asarray(hull)


def render_capture(twin: Twin, opts: SynthOptions, progress: Callable[[int, int], None] | None = None) -> Capture:
    """Render train and test views of both observed states."""
    # Separate streams: the cameras must not depend on the noise or mask options.
    rng = np.random.default_rng([opts.seed, 7])
    rng_noise = np.random.default_rng([opts.seed, 8])
    rng_masks = np.random.default_rng([opts.seed, 9])
    rng_drift = np.random.default_rng([opts.seed, 10])
    gains = exposure_gains(opts, np.random.default_rng([opts.seed, 11]))
    end_frame = recording_frame(np.random.default_rng([opts.seed, 12])) if opts.unregistered else np.eye(4)
    renderer = Renderer(twin, texture_seed=opts.seed)
    center, hull_points = object_extent(twin)
    scene = make_scene(hull_points, np.random.default_rng([opts.seed, 13])) if opts.scene else None
    elevation = (10.0, 70.0) if opts.scene else (-10.0, 70.0)
    views: dict[str, dict[str, list[View]]] = {}
    true_cams: dict[str, dict[str, list]] = {}  # [state][split] -> the exact camera-to-world of each view
    total = 2 * (opts.views + opts.test_views)
    done = 0
    for state in STATES:
        cfg = twin.state_config(state)
        views[state] = {}
        for split, count in (("train", opts.views), ("test", opts.test_views)):
            cams = sample_cameras(rng, count, center, hull_points, opts.resolution, opts.angle_x, elevation)
            if opts.pose_drift:  # a recording: its frames in the order the camera went round, as odometry saw them
                cams = [cams[i] for i in path_order(cams, center)]
            drift = drift_errors(cams, opts, rng_drift) if opts.pose_drift else None
            out = []
            for i, cam in enumerate(cams):
                r = renderer.render(cam, cfg)
                rgb, alpha, depth = r.rgb, r.alpha, r.depth
                if scene is not None:
                    rgb, alpha, depth = add_scene(scene, cam, rgb, alpha, depth)
                depth = _noisy_depth(depth, (alpha > 0.5) if scene is None else depth > 0, opts, rng_noise)
                labels = _labels(r.labels, opts, rng_masks)
                written_cam = _perturbed(cam, opts, rng_noise) if drift is None else _moved(cam, *drift[i])
                if state != STATES[0]:
                    written_cam = written_cam.moved(end_frame)
                rgb = rgb if state == STATES[0] else np.clip(rgb * gains, 0.0, 1.0).astype(np.float32)
                if labels is not None and scene is not None:
                    labels = np.where(alpha >= 0.5, labels, -1).astype(labels.dtype)
                out.append(View(name=f"{i:04d}", state=state, split=split, camera=written_cam, rgb=rgb,
                                alpha=alpha, depth=depth, labels=labels))
                done += 1
                if progress:
                    progress(done, total)
            views[state][split] = out
            true_cams.setdefault(state, {})[split] = [np.round(c.c2w, 9).tolist() for c in cams]
    meta = {"end_recording_frame": end_frame.tolist()} if opts.unregistered else {}
    meta["true_cameras"] = true_cams
    return Capture(views=views, meta=meta, state_frames="separate" if opts.unregistered else "shared")


def recording_frame(rng: np.random.Generator) -> np.ndarray:
    """(4,4) a random rigid transform from the object's world to a second recording's frame: a rotation
    uniform over SO(3) (a random unit quaternion) and a shift of 0.3-1 m in a uniform direction."""
    from scipy.spatial.transform import Rotation

    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix()  # q is (w, x, y, z); scipy takes (x, y, z, w)
    d = rng.normal(size=3)
    T[:3, 3] = d / np.linalg.norm(d) * rng.uniform(0.3, 1.0)
    return T


def _noisy_depth(depth: np.ndarray, mask: np.ndarray, opts: SynthOptions, rng: np.random.Generator) -> np.ndarray:
    d = depth.copy()
    if opts.depth_noise_mm > 0:
        sigma = opts.depth_noise_mm / 1000.0 * np.maximum(d, 0.3) ** 2
        d = np.where(mask, d + rng.normal(size=d.shape).astype(np.float32) * sigma, 0.0)
    if opts.depth_holes > 0 and mask.any():
        H, W = d.shape
        target = opts.depth_holes * mask.sum()
        holes = np.zeros_like(mask)
        ii, jj = np.mgrid[:H, :W]
        while holes[mask].sum() < target:
            ci, cj = rng.integers(0, H), rng.integers(0, W)
            r = rng.uniform(1.0, max(2.0, H / 25))
            holes |= (ii - ci) ** 2 + (jj - cj) ** 2 <= r * r
        d[holes] = 0.0
    d = np.clip(d, 0.0, None)
    if opts.flying_pixels > 0:
        d = _flying(d, mask, opts.flying_pixels, rng)
    if opts.depth_step_mm > 0:  # quantised in inverse depth (disparity): a step of q d^2 in depth
        q = opts.depth_step_mm / 1000.0
        inv = np.round(1.0 / np.maximum(d, 1e-6) / q) * q
        d = np.where(d > 0, 1.0 / np.maximum(inv, 1e-9), 0.0)
    return d.astype(np.float32)


FLYING_JUMP = 0.02  # m: a depth step larger than this between neighbours is a depth edge


def _flying(d: np.ndarray, mask: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """Depth [H, W] (m, 0 = none) with ``fraction`` of the object's edge pixels mixed with what is behind."""
    H, W = d.shape
    pad = np.pad(np.where(mask & (d > 0), d, np.inf), 1, constant_values=np.inf)
    behind = np.zeros_like(d)  # the farthest 4-neighbour across an edge (inf: background)
    for di, dj in ((0, 1), (2, 1), (1, 0), (1, 2)):
        nb = pad[di:di + H, dj:dj + W]
        across = nb > d + FLYING_JUMP
        behind = np.where(across & (nb > behind), nb, behind)
    edge = mask & (d > 0) & (behind > 0)
    pick = edge & (rng.uniform(size=d.shape) < fraction)
    far = np.where(np.isinf(behind), d + rng.uniform(0.02, 0.2, size=d.shape), behind)
    t = rng.uniform(0.1, 0.9, size=d.shape)
    return np.where(pick, d + t * (far - d), d)


def exposure_gains(opts: SynthOptions, rng: np.random.Generator) -> np.ndarray:
    """(3,) RGB gain of the end recording against the start's: one exposure gain x a white balance."""
    if opts.exposure_change <= 0:
        return np.ones(3, np.float32)
    g = np.exp(rng.normal() * opts.exposure_change) * np.exp(rng.normal(size=3) * opts.exposure_change)
    return g.astype(np.float32)


def _labels(true: np.ndarray, opts: SynthOptions, rng: np.random.Generator) -> np.ndarray | None:
    if opts.masks == "none":
        return None
    if opts.masks == "consistent":
        return true.copy()
    return scramble_labels(true, rng, opts.merge_p, opts.split_p)


def scramble_labels(true: np.ndarray, rng: np.random.Generator, merge_p: float, split_p: float) -> np.ndarray:
    """What a per-view segmenter gives: arbitrary ids per view, sometimes two parts merged or one split.

    Args:
        true: (H,W) int part labels, -1 background.
    Returns:
        (H,W) int32 labels whose ids mean nothing across views.
    """
    out = true.copy()
    ids = [int(i) for i in np.unique(true) if i >= 0]
    next_id = (max(ids) + 1) if ids else 0
    if len(ids) >= 2 and rng.uniform() < merge_p:
        a, b = rng.choice(ids, size=2, replace=False)
        out[true == b] = a
    if ids and rng.uniform() < split_p:
        k = int(rng.choice(ids))
        ii, jj = np.nonzero(true == k)
        if len(ii) > 20:
            ang = rng.uniform(0, np.pi)
            side = (ii - ii.mean()) * np.cos(ang) + (jj - jj.mean()) * np.sin(ang) > 0
            out[ii[side], jj[side]] = next_id
    present = [int(i) for i in np.unique(out) if i >= 0]
    new_ids = rng.permutation(len(present) + 3)[: len(present)]
    remapped = np.full_like(out, -1)
    for old, new in zip(present, new_ids):
        remapped[out == old] = new
    return remapped.astype(np.int32)


def _perturbed(cam: Camera, opts: SynthOptions, rng: np.random.Generator) -> Camera:
    if opts.pose_noise_deg <= 0 and opts.pose_noise_mm <= 0:
        return cam
    axis = rng.normal(size=3)
    R = rotation_about_axis(axis, np.radians(opts.pose_noise_deg) * rng.normal())
    return _moved(cam, R, rng.normal(size=3) * opts.pose_noise_mm / 1000.0)


def _moved(cam: Camera, R: np.ndarray, shift: np.ndarray) -> Camera:
    """The camera turned by ``R`` (3,3) about its own centre and moved by ``shift`` (3,) m."""
    c2w = cam.c2w.copy()
    c2w[:3, :3] = R @ c2w[:3, :3]
    c2w[:3, 3] += shift
    return Camera(K=cam.K.copy(), c2w=c2w, width=cam.width, height=cam.height)


def path_order(cams: list[Camera], center: np.ndarray) -> np.ndarray:
    """Indices of ``cams`` in the order of a walk round ``center``: by azimuth."""
    d = np.array([c.center - center for c in cams]).reshape(-1, 3)
    return np.argsort(np.arctan2(d[:, 1], d[:, 0]))


def drift_errors(cams: list[Camera], opts: SynthOptions, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per camera, a rotation (3,3) and a shift (3,) m that drift along the recording.

    The cameras are taken in the order given (the recording's: :func:`path_order` for a walk round
    the object); the error is a random walk from zero at the first -- odometry's frame is its first
    view's -- whose rotation vector and shift reach a per-axis std of ``pose_noise_deg`` / sqrt(3)
    and ``pose_noise_mm`` at the last.
    """
    n = len(cams)
    if n == 0:
        return []
    steps_r = rng.normal(size=(n, 3)) * np.radians(opts.pose_noise_deg) / np.sqrt(3 * max(1, n - 1))
    steps_t = rng.normal(size=(n, 3)) * opts.pose_noise_mm / 1000.0 / np.sqrt(max(1, n - 1))
    steps_r[0] = steps_t[0] = 0.0
    walk_r, walk_t = np.cumsum(steps_r, 0), np.cumsum(steps_t, 0)
    out = []
    for w, t in zip(walk_r, walk_t):
        angle = float(np.linalg.norm(w))
        out.append((rotation_about_axis(w if angle > 0 else np.array([0.0, 0, 1]), angle), t))
    return out


def drift_round(cams: list[Camera], center: np.ndarray, opts: SynthOptions,
                rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`drift_errors` of a walk round ``center`` (:func:`path_order`), given per camera in the
    order of ``cams`` (which need not be the walk's)."""
    order = path_order(cams, center)
    out: list = [None] * len(cams)
    for i, e in zip(order, drift_errors([cams[i] for i in order], opts, rng)):
        out[i] = e
    return out


# ---------------------------------------------------------------------------------- ground truth
def trans_info(twin: Twin) -> list[dict]:
    """The peers' ``trans.json`` entries, one per movable joint: its own axis (``o``, ``d``) placed in
    the world by its parent's start pose, and its own start/end values. A joint on the body is the
    peers' entry; a nested joint (a knob on a door) is the joint, not the screw of its part's whole
    world motion, which mixes in the parent's (``recon.evaluate`` scores the child's motion relative
    to its parent's)."""
    start = twin.part_poses(twin.state_config("start"))
    out = []
    for j in twin.movable_joints:
        P = start[j.parent]
        d, o = P[:3, :3] @ np.asarray(j.axis, dtype=np.float64), P[:3, :3] @ np.asarray(j.origin) + P[:3, 3]
        kind = "rotate" if j.type == "revolute" else "translate"
        a, b = j.states["start"], j.states["end"]
        entry = {"axis": {"o": [float(v) for v in o], "d": [float(v) for v in d]}, "type": kind,
                 "rotate": {"l": 0.0, "r": 0.0}, "translate": {"l": 0.0, "r": 0.0}}
        if kind == "rotate":
            entry["rotate"] = {"l": float(np.degrees(a)), "r": float(np.degrees(b))}
        else:
            entry["translate"] = {"l": float(a), "r": float(b)}
        out.append(entry)
    return out


def write_ground_truth(twin: Twin, gt: Path) -> None:
    """``gt/trans.json``, ``gt/{state}/*.ply`` (peer names), ``gt/twin/`` and ``gt/urdf/``."""
    gt.mkdir(parents=True, exist_ok=True)
    info = trans_info(twin)
    (gt / "trans.json").write_text(json.dumps({"trans_info": info[0] if len(info) == 1 else info}, indent=2) + "\n")
    movable = [j.child for j in twin.movable_joints]
    for state in STATES:
        posed = twin.posed_meshes(twin.state_config(state))
        d = gt / state
        d.mkdir(exist_ok=True)
        static = [posed[p.name] for p in twin.parts if p.name not in movable]
        trimesh.util.concatenate(static).export(d / f"{state}_static_rotate.ply")
        for i, name in enumerate(movable):
            posed[name].export(d / f"{state}_dynamic_{i}_rotate.ply")
        trimesh.util.concatenate(list(posed.values())).export(d / f"{state}_rotate.ply")
    twin.save(gt / "twin")
    from export.urdf import write_source_urdf  # noqa: PLC0415 - export imports twin; keep the edge one-way at import time

    write_source_urdf(twin, gt / "urdf")


def one_coloured(twin: Twin) -> Twin:
    """A copy of ``twin`` whose parts all have its first part's colour (part colour and vertex colours)."""
    import copy

    from twin.meshes import paint

    out = copy.deepcopy(twin)
    colour = tuple(out.parts[0].color)
    for p in out.parts:
        p.color = colour
        if p.trimesh is not None:
            paint(p.trimesh, colour)
    return out


def synthesize(twin: Twin, out: str | Path, opts: SynthOptions, overwrite: bool = True,
               progress: Callable[[int, int], None] | None = None) -> Path:
    """Render ``twin`` and write capture + ground truth to ``out`` (all or nothing)."""
    if opts.one_colour:
        twin = one_coloured(twin)
    capture = render_capture(twin, opts, progress)
    with atomic_directory(out, overwrite=overwrite) as tmp:
        write_capture_into(capture, tmp)
        write_ground_truth(textured(twin, opts.seed), tmp / "gt")
        extra = dict(capture.meta)
        (tmp / "gt" / "cameras.json").write_text(json.dumps(extra.pop("true_cameras")) + "\n")
        meta = {"generator": "twin synth", "object": twin.provenance, "masks": opts.masks,
                "options": {k: getattr(opts, k) for k in SynthOptions.__dataclass_fields__}, **extra}
        (tmp / "gt" / "synth.json").write_text(json.dumps(meta, indent=2) + "\n")
    return Path(out)
