"""``twin reconstruct``: from a two-state RGB-D capture and part labels to a twin (GaussianArt on a CPU).

Never reads ground truth: it takes a :class:`twin.capture.Capture` (loaded without ``gt/``) and a
:class:`recon.parts.PartLabels`; the number of parts comes from the labels.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from scipy.spatial import cKDTree

from recon.config import ReconConfig
from recon.correspondence import Matches, locality_filter, match_states
from recon.data import TrainView, backproject, camera_normals, training_views
from recon.gaussians import ArticulatedGaussians
from recon.carriers import carried_parts
from recon.joints import JointEstimate, extract_joint, observed_limits
from recon.parts.labels import PartLabels, labels_from_capture
from recon.mesh import fuse_part_meshes, observed_surface
from recon.poses import correction_size
from recon.motion_init import FreeSpace, PartMotion, choose_static, estimate_part_motion, part_clouds
from recon.refine import refine_motions, register_other_state, rendered_labels
from recon.train import Trainer
from twin.capture import STATES, Capture
from twin.errors import InputError
from twin.meshes import simplify
from twin.model import Joint, Part, Twin
from twin.names import name_from

Progress = Callable[[int, int, str, float], None]


@dataclass
class Reconstruction:
    twin: Twin
    log: dict


def _extent(views: dict[str, list[TrainView]]) -> tuple[float, np.ndarray]:
    pts = np.vstack([backproject(v)[0][::7] for s in views for v in views[s]])
    lo, hi = np.percentile(pts, 0.5, axis=0), np.percentile(pts, 99.5, axis=0)
    return float(np.linalg.norm(hi - lo)), (lo + hi) / 2


def choose_canonical(views: dict[str, list[TrainView]], labels: PartLabels) -> str:
    """The state with better visibility: more labelled pixels of the least-seen part, then more pixels in all."""
    scores = {}
    for s in STATES:
        counts = np.zeros(labels.n_parts)
        for v in views[s]:
            lab = v.labels.cpu().numpy()
            ids, c = np.unique(lab[lab >= 0], return_counts=True)
            counts[ids] += c
        scores[s] = (counts.min(), counts.sum())
    return max(STATES, key=lambda s: scores[s])


def depth_normals(view: TrainView) -> np.ndarray:
    """(H,W,3) unit surface normals from a view's depth, facing the camera, in the world frame; 0 where unknown."""
    return camera_normals(view.depth.cpu().numpy(), view.camera.K) @ view.camera.c2w[:3, :3].T


def _quat_z_to(n: np.ndarray) -> np.ndarray:
    """(M,4) (w, x, y, z) quaternions rotating +Z onto the unit vectors ``n`` (M,3)."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(np.broadcast_to(z, n.shape), n)
    s = np.linalg.norm(axis, axis=1)
    c = n[:, 2]
    half = np.arctan2(s, c) / 2
    axis = np.where(s[:, None] > 1e-9, axis / np.maximum(s, 1e-12)[:, None], np.array([1.0, 0, 0]))
    return np.concatenate([np.cos(half)[:, None], axis * np.sin(half)[:, None]], 1)


def init_gaussians(views: list[TrainView], n_parts: int, cfg: ReconConfig, rng: np.random.Generator,
                   device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Means, colours, part logits, scales and rotations from randomly sampled canonical-state RGB-D pixels.

    Gaussians start as flat discs on the surface (thin along the depth normal), so the median depth
    of the warm-up is already near the surface.
    """
    pts, cols, labs, nrm = [], [], [], []
    for v in views:
        p, pix = backproject(v)
        normals = depth_normals(v)[pix[:, 0], pix[:, 1]]
        rgb = v.rgb.cpu().numpy()[pix[:, 0], pix[:, 1]]
        lab = v.labels.cpu().numpy()[pix[:, 0], pix[:, 1]]
        pts.append(p)
        cols.append(rgb)
        labs.append(lab)
        nrm.append(normals)
    pts, cols, labs, nrm = np.vstack(pts), np.vstack(cols), np.concatenate(labs), np.vstack(nrm)
    ok = labs >= 0
    pts, cols, labs, nrm = pts[ok], cols[ok], labs[ok], nrm[ok]
    idx = rng.choice(len(pts), size=min(cfg.init_points, len(pts)), replace=False)
    pts, cols, labs, nrm = pts[idx], cols[idx], labs[idx], nrm[idx]
    d, _ = cKDTree(pts).query(pts, k=4)
    s = np.clip(d[:, 1:].mean(1), 1e-4, None)
    has_n = np.linalg.norm(nrm, axis=1) > 0.5
    scales = np.repeat(s[:, None], 3, 1)
    scales[has_n, 2] = np.maximum(0.1 * s[has_n], 5e-4)
    quats = np.tile([1.0, 0, 0, 0], (len(pts), 1))
    quats[has_n] = _quat_z_to(nrm[has_n])
    logits = np.zeros((len(pts), n_parts), np.float32)
    if cfg.use_part_init:
        logits[np.arange(len(pts)), labs] = cfg.init_logit  # eq. 7: one-hot affinity, softmax in eq. 8
    t = lambda a: torch.as_tensor(np.asarray(a, np.float32), device=device)
    return t(pts), t(cols), t(logits), t(scales), t(quats)


def render_fit(model: ArticulatedGaussians, views: dict[str, list[TrainView]], canonical: str) -> dict[str, float]:
    """How well the trained Gaussians reproduce the training views (hard motion): depth error (mm), part accuracy."""
    from recon.rasterizer import rasterize

    d_err, acc = [], []
    with torch.no_grad():
        for state, vs in views.items():
            means, quats = model.posed(state != canonical, "hard")
            feats = torch.cat([model.colors, model.weights], -1)
            for v in vs[::3]:
                out = rasterize(means, quats, model.scales, model.opacities, feats, v.viewmat, v.K, v.width, v.height)
                m = (v.depth > 0) & (out.alpha > 0.5)
                if m.any():
                    d_err.append((out.median_depth[m] - v.depth[m]).abs().median().item())
                lab = v.labels >= 0
                if lab.any():
                    acc.append((out.features[..., 3:].argmax(-1)[lab] == v.labels[lab]).float().mean().item())
    return {"median_depth_error_mm": 1000 * float(np.median(d_err)) if d_err else float("nan"),
            "part_label_accuracy": float(np.mean(acc)) if acc else float("nan")}


def gate_matches(m: Matches, motions: list[PartMotion], tol: float) -> Matches:
    """Keep the matches whose end point agrees (within ``tol`` m) with their part's initial motion.

    SIFT at ~128 px gives many near-miss matches that the locality filter keeps in groups; the
    trajectory loss is an L2 norm, so these would pull the motion. The registration-based initial
    motion is a cheap, independent check.
    """
    if len(m) == 0:
        return m
    keep = np.zeros(len(m), bool)
    for k, mo in enumerate(motions):
        sel = m.label_p == k
        keep[sel] = np.linalg.norm(m.p[sel] @ mo.R.T + mo.T - m.q[sel], axis=1) < tol
    return m.subset(keep)


def _same_part_matches(m: Matches) -> Matches:
    return m.subset((m.label_p >= 0) & (m.label_p == m.label_q))


def twin_from_model(model: ArticulatedGaussians, views: dict[str, list[TrainView]], canonical: str,
                    cfg: ReconConfig, name: str, provenance: dict, source: Path | None = None) -> Twin:
    """The twin of a trained model: part meshes (:func:`recon.mesh.fuse_part_meshes`) in the canonical
    frame, joints from the part motions, the static part as the root; a part its neighbour carries
    (:mod:`recon.carriers`) on its own joint below that neighbour."""
    other = "end" if canonical == "start" else "start"
    static = model.static
    R, T = model.part_motion()
    R, T = R.detach().cpu().numpy(), T.detach().cpu().numpy()
    names = {k: ("base" if k == static else f"part_{k}") for k in range(model.n_parts)}
    # Labels a capture brings consistent (ground truth, MPArt-90) are taken as they are; labels that
    # part discovery made are checked against the trained model, pixel by pixel.
    discovered = provenance.get("part_labels") not in (None, "capture")
    fused = fuse_part_meshes(model, views, canonical, cfg.mesh_voxel, cfg.mesh_shell, cfg.mesh_min_component,
                             cfg.mesh_views_other_state, cfg.mesh_source, cfg.mesh_upsample,
                             support=cfg.mesh_label_support if discovered else 0.0, max_cells=cfg.mesh_max_cells)
    for k in range(model.n_parts):
        if fused[k] is None:
            raise InputError(source, f"part {k} ended with no surface (too few pixels of it in the capture?)")
    carried = carried_parts(fused, R, T, static, cfg.carry_rule())
    parts, joints = [], []
    for k in range(model.n_parts):
        mesh = simplify(fused[k], cfg.mesh_max_faces, cfg.mesh_flat_tolerance)
        color = tuple(float(c) for c in np.asarray(mesh.visual.vertex_colors)[:, :3].mean(0) / 255.0)
        visual = observed_surface(mesh, cfg.mesh_shell) if cfg.mesh_visual else None
        parts.append(Part(name=names[k], mesh=f"meshes/{names[k]}.ply", color=color, label=k, trimesh=mesh,
                          visual=None if visual is None else f"meshes/{names[k]}_visual.ply", visual_trimesh=visual))
        if k == static:
            continue
        if k in carried:  # a knob on a door: its own turn, below its carrier
            c = carried[k]
            kind, parent, jt = "revolute", c.carrier, JointEstimate(c.axis, c.origin, c.value)
        else:
            kind, parent = "prismatic" if bool(model.prismatic[k]) else "revolute", static
            jt = extract_joint(R[k], T[k], kind, centroid=np.asarray(mesh.vertices).mean(0))
        lower, upper = observed_limits(kind, jt.value, cfg)
        joints.append(Joint(name=f"joint_{names[k]}", type=kind, parent=names[parent], child=names[k],
                            origin=jt.origin, axis=jt.axis, lower=lower, upper=upper,
                            states={canonical: 0.0, other: float(jt.value)}))
    return Twin(name=name, parts=parts, joints=joints, canonical_state=canonical, provenance=provenance)


def initial_motions(views: dict[str, list[TrainView]], labels: PartLabels, cfg: ReconConfig, canonical: str,
                    other: str, extent: float, rng: np.random.Generator, events: list[str]):
    """Correspondences between the states and each part's initial rigid motion (registration), the static
    part, and the matches that agree with the motions (the trajectory loss's). Appends to ``events``.

    Returns ``(motions, static, traj, matches)``: a :class:`PartMotion` per part, the static part's index, the
    :class:`Matches` of the trajectory loss, and all same-part matches after the locality filter.
    """
    raw = match_states(views[canonical], views[other], cfg.traj_neighbour_views, cfg.sift_features, cfg.sift_ratio)
    same = _same_part_matches(raw)
    filtered = locality_filter(same, cfg.traj_radius, cfg.traj_radius_out)
    events.append(f"{len(raw)} SIFT matches between the states, {len(same)} on the same part, "
                  f"{len(filtered)} after the 3D locality filter")
    motions: list[PartMotion] = []
    base = int(rng.integers(1 << 31))
    part_rngs = [np.random.default_rng([base, k]) for k in range(labels.n_parts)]  # one stream per part
    per_part = [part_clouds(views, k, rng=part_rngs[k]) for k in range(labels.n_parts)]
    space, tie = FreeSpace.of(views[canonical] + views[other], extent), cfg.tie_break()
    for k, (clouds, colours) in enumerate(per_part):
        mk = filtered.subset(filtered.label_p == k) if len(filtered) else None
        if cfg.motion_init:
            others = np.vstack([np.zeros((0, 3))] + [c[canonical] for i, (c, _) in enumerate(per_part) if i != k])
            motions.append(estimate_part_motion(clouds, canonical, other, mk, extent, part_rngs[k], colours, tie,
                                                others, space))
        else:
            motions.append(PartMotion(np.eye(3), np.zeros(3), 0.0, float("nan"), 0 if mk is None else len(mk)))
    if labels.static is not None:
        static = labels.static
    else:
        est = motions if cfg.motion_init else [estimate_part_motion(clouds, canonical, other, None, extent, r)
                                               for (clouds, _), r in zip(per_part, part_rngs)]
        static = choose_static(est, extent, labels.pixel_counts())
    motions[static] = PartMotion(np.eye(3), np.zeros(3), motions[static].fitness, motions[static].rmse,
                                 motions[static].n_matches)
    traj = gate_matches(filtered, motions, max(0.02, 0.02 * extent)) if cfg.motion_init else filtered
    events.append(f"{len(traj)} correspondences agree with the initial part motions (trajectory loss)")
    for k, mo in enumerate(motions):
        events.append(f"part {k}: initial motion {mo.angle_deg:.1f} deg, {np.linalg.norm(mo.T) * 1000:.0f} mm "
                      f"(ICP fitness {mo.fitness:.2f}, {mo.n_matches} matches){' [static]' if k == static else ''}")
    return motions, static, traj, filtered


def frame_share(capture: Capture, views: dict[str, list[TrainView]], other: str, cfg: ReconConfig) -> float:
    """The other state's share of the views whose given poses set the twin's frame
    (:func:`recon.refine.register_other_state`), with ``register_both_frames`` on: its views'
    count over both states', where both states' poses were given in one frame; for two recordings
    in unrelated frames the start recording's frame alone (the end one was placed on it and its
    own frame says nothing of the object's): 1 when the other state is the start, else 0."""
    if not cfg.register_both_frames:
        return 0.0
    if (capture.meta.get("pose_registration") or {}).get("between_recordings"):
        return 1.0 if other == "start" else 0.0
    return len(views[other]) / max(1, sum(len(v) for v in views.values()))


def training_steps(cfg: ReconConfig, n_views: int) -> int:
    """Optimisation steps of a reconstruction with ``n_views`` training views (both states): the
    schedule's, plus the pose passes."""
    polish = cfg.pose_polish_passes * n_views if cfg.refines_poses else 0
    return cfg.warmup_steps + cfg.soft_steps + cfg.hard_steps + polish


def apply_pose_corrections(views: dict[str, list[TrainView]], corrections: dict[str, np.ndarray],
                           centre: np.ndarray, events: list[str]) -> dict:
    """Move every training view's camera by its learned world-side correction (``corrections[state]``
    (V,4,4)), in place, so that motion refinement and meshes use the refined poses; returns the
    log entry: per state, each view's final camera-to-world (registration and refinement together)
    and the refinement's sizes."""
    out = {}
    for s, vs in views.items():
        views[s] = [v.moved(C) for v, C in zip(vs, corrections[s])]
        sizes = np.array([correction_size(C, centre) for C in corrections[s]])
        out[s] = {"median_rotation_deg": float(np.median(sizes[:, 0])), "max_rotation_deg": float(sizes[:, 0].max()),
                  "median_translation_mm": float(np.median(sizes[:, 1])), "max_translation_mm": float(sizes[:, 1].max()),
                  "camera_to_world": [np.round(v.camera.c2w, 7).tolist() for v in views[s]]}
        events.append(f"{s} camera poses refined with the Gaussians: median {out[s]['median_rotation_deg']:.2f} deg / "
                      f"{out[s]['median_translation_mm']:.1f} mm, largest {out[s]['max_rotation_deg']:.2f} deg / "
                      f"{out[s]['max_translation_mm']:.1f} mm")
    return out


@dataclass
class Prepared:
    """What training starts from (:func:`prepare`): the training views per state, the object's size
    and centre (m), the canonical state, the initial part motions, the static part, the trajectory
    loss's matches and all same-part matches, the events so far and the seconds of each stage."""

    views: dict[str, list[TrainView]]
    labels: PartLabels
    extent: float
    centre: np.ndarray
    canonical: str
    other: str
    motions: list[PartMotion]
    static: int
    traj: Matches
    matches: Matches
    events: list[str]
    timings: dict[str, float]


def prepare(capture: Capture, labels: PartLabels, cfg: ReconConfig, dev: torch.device, seed: int) -> Prepared:
    """Check the inputs, make the training views, choose the canonical state and initialise the part motions."""
    if labels.n_parts < 2:
        raise InputError(capture.root, "the part labels hold fewer than 2 parts: nothing articulates")
    if capture.state_frames != "shared":
        raise InputError(capture.root, "the two states are separate recordings in unrelated frames: register the "
                                       "end recording first (twin.app.pipeline.prepare_capture)", "state_frames")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InputError(None, "CUDA is not available on this machine; use --device cpu", "--device")
    views = training_views(capture, labels, cfg.max_resolution, dev)
    extent, centre = _extent(views)
    canonical = cfg.canonical if cfg.canonical != "auto" else choose_canonical(views, labels)
    other = "end" if canonical == "start" else "start"
    events = list(capture.meta.get("pose_registration_events", []))
    events.append(f"canonical state: {canonical} ({'chosen by visibility' if cfg.canonical == 'auto' else 'given'})")
    t0 = time.perf_counter()
    # One stream per stage (and per part within a stage): a change in one stage does not reshuffle the others.
    motions, static, traj, matches = initial_motions(views, labels, cfg, canonical, other, extent,
                                                     np.random.default_rng([seed, 1]), events)
    return Prepared(views, labels, extent, centre, canonical, other, motions, static, traj, matches, events,
                    {"motion_init": time.perf_counter() - t0})


def new_trainer(p: Prepared, cfg: ReconConfig, dev: torch.device, seed: int) -> Trainer:
    """Gaussians sampled from the canonical views (``cfg.init_points``) with the initial motions, and their trainer."""
    means, cols, logits, scales, quats = init_gaussians(p.views[p.canonical], p.labels.n_parts, cfg,
                                                        np.random.default_rng([seed, 2]), dev)
    model = ArticulatedGaussians(means, cols, logits, scales, cfg.init_opacity, p.static,
                                 np.stack([m.R for m in p.motions]), np.stack([m.T for m in p.motions]), quats).to(dev)
    return Trainer(model, p.views, p.canonical, p.other, cfg, p.extent, p.traj, p.motions, seed)


def reconstruct(capture: Capture, labels: PartLabels | None = None, cfg: ReconConfig | None = None,
                device: str = "cpu", seed: int = 0, progress: Progress | None = None,
                name: str | None = None) -> Reconstruction:
    """Reconstruct a twin from ``capture`` (the GaussianArt method; see the module docs of recon/)."""
    cfg = cfg or ReconConfig()
    t_start = time.perf_counter()
    torch.manual_seed(seed)
    dev = torch.device(device)
    prep = prepare(capture, labels or labels_from_capture(capture), cfg, dev, seed)
    views, canonical, other, labels = prep.views, prep.canonical, prep.other, prep.labels
    events, timings = prep.events, prep.timings

    # ---------------------------------------------------------------- training
    trainer = new_trainer(prep, cfg, dev, seed)
    model = trainer.model
    total = training_steps(cfg, sum(len(v) for v in views.values()))
    trainer.warmup(progress, 0, total)
    trainer.soft(progress, cfg.warmup_steps, total)
    trainer.hard(progress, cfg.warmup_steps + cfg.soft_steps, total)
    trainer.polish_poses(progress, cfg.warmup_steps + cfg.soft_steps + cfg.hard_steps, total)
    timings.update({f"train_{k}": v for k, v in trainer.log.seconds.items()})
    events += trainer.log.events
    pose_refinement = apply_pose_corrections(views, trainer.pose_corrections(), prep.centre,
                                             events if cfg.refines_poses else [])
    if cfg.refine_motion:
        t0 = time.perf_counter()
        rendered = rendered_labels(model, views, canonical)
        if cfg.register_other_state and cfg.poses_uncertain:
            events += register_other_state(model, views, rendered, canonical, other, prep.centre, cfg,
                                           frame_share(capture, views, other, cfg))
        events += refine_motions(model, views, canonical, other, prep.extent, prep.matches, cfg.tie_break(),
                                 FreeSpace.of(views[canonical] + views[other], prep.extent), rendered,
                                 cfg.refine_covisible, cfg.refine_symmetric, cfg.refine_hinge,
                                 cfg.axis_snap(), cfg.refine_covisible_min, rounds=cfg.refine_rounds,
                                 settle=cfg.refine_settle)
        timings["refine_motion"] = time.perf_counter() - t0
        # the views may have been registered onto the canonical state's static part and moved together
        for s in views:
            pose_refinement[s]["camera_to_world"] = [np.round(v.camera.c2w, 7).tolist() for v in views[s]]
    fit = render_fit(model, views, canonical)
    events.append("fit to the training views: " + ", ".join(f"{k} {v:.4g}" for k, v in fit.items()))

    # ---------------------------------------------------------------- joints and meshes
    t0 = time.perf_counter()
    provenance = {"source": "twin reconstruct", "capture": str(capture.root) if capture.root else None,
                  "part_labels": labels.source, "label_notes": labels.notes, "profile": cfg.profile,
                  "seed": seed, "device": device, "gaussians": model.n}
    twin = twin_from_model(model, views, canonical, cfg, name_from(name or (capture.root.name if capture.root else ""), "twin"),
                           provenance, capture.root)
    timings["meshes"] = time.perf_counter() - t0
    events += [f"{j.child}: carried by {j.parent} (it moves with it; its own joint turns about the normal of the face "
               f"it stands on, by {np.degrees(j.states[other]):.1f} deg)" for j in twin.movable_joints
               if j.parent != twin.root.name]
    twin.provenance["seconds"] = round(time.perf_counter() - t_start, 1)
    twin.validate()
    log = {"config": cfg.to_json(), "events": events, "timings_s": {k: round(v, 2) for k, v in timings.items()},
           "total_s": round(time.perf_counter() - t_start, 2), "curves": trainer.log.rows,
           "pose_registration": capture.meta.get("pose_registration"), "pose_refinement": pose_refinement,
           "initial_motions": [{"part": k, "angle_deg": m.angle_deg, "rotation": m.R.tolist(), "translation_m": m.T.tolist(),
                                "icp_fitness": m.fitness, "matches": m.n_matches} for k, m in enumerate(prep.motions)]}
    return Reconstruction(twin=twin, log=log)


def save_reconstruction(rec: Reconstruction, out: str | Path) -> Path:
    """Write the twin and its ``train_log.json`` atomically."""
    from twin.atomic import atomic_directory

    out = Path(out)
    with atomic_directory(out) as tmp:
        rec.twin.write_into(tmp)
        (tmp / "train_log.json").write_text(json.dumps(rec.log, indent=1, default=float) + "\n")
    rec.twin.root_dir = out
    return out

