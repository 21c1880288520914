"""Final motion refinement: register each part's depth between the states, from the learned motion.

At ~128 px the Gaussian losses leave a part's motion a fraction of a pixel off (about a degree
on a door), while the captured depth pins it down far better. After training, every view is
labelled by rendering the trained Gaussians (hard assignment), each part's depth points of the two
states are registered by ICP starting from the learned motion -- rigid for revolute parts, a pure
translation for prismatic ones -- and the result replaces the learned motion when it fits the
depth at least as well. Before that, a turning part's learned motion is tested against its mirror
motions (:func:`recon.motion_init.half_turns`) by the evidence of :class:`recon.motion_init.TieBreak`:
training cannot leave a mirror solution it started in (both fit the depth alike), so the test is
repeated on what training made of the part.
"""

from __future__ import annotations

import numpy as np
import torch

from recon.data import TrainView, backproject
from recon.gaussians import ArticulatedGaussians, rotmat_to_quat
from recon.correspondence import Matches
from recon.motion_init import FreeSpace, IcpClouds, TieBreak, half_turns, pick_motion, translation_fit, turn_deg
from twin.geometry import geodesic_angle
from recon.rasterizer import rasterize


def rendered_labels(model: ArticulatedGaussians, views: dict[str, list[TrainView]], canonical: str) -> dict[str, list[np.ndarray]]:
    """(H,W) part labels of every training view from the trained Gaussians (hard motion), -1 off the object."""
    out = {}
    with torch.no_grad():
        feats = torch.cat([model.colors, model.weights], -1)
        for state, vs in views.items():
            means, quats = model.posed(state != canonical, "hard")
            labs = []
            for v in vs:
                r = rasterize(means, quats, model.scales, model.opacities, feats, v.viewmat, v.K, v.width, v.height,
                              median_depth=False)
                lab = r.features[..., 3:].argmax(-1).cpu().numpy().astype(np.int32)
                lab[(r.alpha.cpu().numpy() < 0.5) | ~v.mask.cpu().numpy()] = -1
                labs.append(lab)
            out[state] = labs
    return out


def refine_motions(model: ArticulatedGaussians, views: dict[str, list[TrainView]], canonical: str, other: str,
                   extent: float, matches: Matches | None = None, tie: TieBreak | None = None,
                   space: FreeSpace | None = None, labels: dict[str, list[np.ndarray]] | None = None) -> list[str]:
    """Refine every movable part's motion in place; returns what was done, for the log.

    ``matches``: the lifted matches canonical -> other (all of them, not only those that agree with
    the initial motions); with ``tie``, a turning part whose mirror motion the evidence prefers
    (with ``space``, where the capture saw empty space) takes it (:func:`_mirror_check`).
    ``labels``: the views' rendered part labels (:func:`rendered_labels`), rendered here when not given.
    """
    notes = []
    labels = labels if labels is not None else rendered_labels(model, views, canonical)
    R, T = model.part_motion()
    R, T = R.detach().cpu().numpy(), T.detach().cpu().numpy()
    voxel = max(extent / 200.0, 0.003)
    for k in range(model.n_parts):
        if k == model.static:
            continue
        clouds = {}
        for s in (canonical, other):
            pts = [backproject(v, torch.as_tensor(lab == k))[0] for v, lab in zip(views[s], labels[s])]
            clouds[s] = np.vstack(pts) if pts else np.zeros((0, 3))
        src, dst = clouds[canonical], clouds[other]
        if len(src) < 50 or len(dst) < 50:
            notes.append(f"part {k}: too few depth points to refine its motion")
            continue
        T0 = np.eye(4)
        T0[:3, :3], T0[:3, 3] = R[k], T[k]
        if tie is not None and tie.mirrors and not bool(model.prismatic[k]):
            others = [backproject(v, torch.as_tensor((lab >= 0) & (lab != k)))[0]
                      for v, lab in zip(views[canonical], labels[canonical])]
            mk = matches.subset(matches.label_p == k) if matches is not None and len(matches) else None
            T0, note = _mirror_check(src, dst, T0, np.vstack([np.zeros((0, 3))] + others), mk, extent, voxel, tie, space)
            if note:
                notes.append(f"part {k}: {note}")
        T1, accepted = T0, []
        # Coarse to fine: the coarse pass pulls the motion into the fine pass's capture range; the
        # fine pass sets the accuracy (at extent/200 a drawer's direction stays ~0.7 deg off,
        # at extent/400 ~0.03 deg on 128 px captures).
        for vx in (voxel, voxel / 2):
            md = 2 * vx
            pair = IcpClouds(src, dst, vx)
            fit0, rmse0 = pair.fitness(T1, md)
            if bool(model.prismatic[k]):
                # forward and backward fits averaged: partial overlap biases each the opposite way
                fit, rmse, tf = translation_fit(src, dst, T1[:3, 3], md, vx)
                _, _, tb = translation_fit(dst, src, -T1[:3, 3], md, vx)
                Tn = np.eye(4)
                Tn[:3, 3] = (tf - tb) / 2
                fit, rmse = pair.fitness(Tn, md)
            else:
                Tn, fit, rmse = pair.icp(T1, md)
            # ICP from a close start is reliable; refuse it only if it lost much of the part's overlap.
            if fit >= 0.95 * fit0:
                T1 = Tn
                accepted.append(f"voxel {vx * 1000:.1f} mm: fitness {fit0:.3f} -> {fit:.3f}, "
                                f"RMSE {rmse0 * 1000:.2f} -> {rmse * 1000:.2f} mm")
        if accepted:
            with torch.no_grad():
                model.motion_quats[k] = torch.as_tensor(rotmat_to_quat(T1[:3, :3]), dtype=torch.float32)
                model.motion_trans[k] = torch.tensor(T1[:3, 3].copy(), dtype=torch.float32)
            notes.append(f"part {k}: motion refined by depth registration ({'; '.join(accepted)})")
        else:
            notes.append(f"part {k}: learned motion kept (registration did not fit better)")
    return notes


def register_other_state(model: ArticulatedGaussians, views: dict[str, list[TrainView]],
                         labels: dict[str, list[np.ndarray]], canonical: str, other: str, centre: np.ndarray,
                         cfg, share: float = 0.0) -> list[str]:
    """Register every view of the ``other`` state, on its static part's depth, to the canonical
    state's static depth, and move its camera there (in place in ``views``); then, with ``share``
    > 0, move both states' views and ``model`` by that share of the correction back; returns the
    log notes.

    A part's motion is measured between the two states' depth; with pose error, each state's surfaces
    sit where the mean error of the views that see them puts them, differently in each state, and
    the motion takes up the difference. Brought onto the canonical state's static surfaces (by one
    shared correction, then each view alone if ``register_onto_views``), the other state's views
    share the canonical frame (errors and all), so the motion between the states is measured within
    one frame. That frame is the canonical views' given frame alone; ``share`` (the other state's
    share of all views, where both states' poses were given in one frame) moves it to the frame of
    both states' given poses, which independent pose errors put nearer the truth. ``labels``: the
    rendered part labels of every view; ``centre`` (3,) m: the object's centre, about which the
    corrections turn; ``cfg``: a :class:`recon.config.ReconConfig` (``register_*``, the stated pose noise).
    """
    from recon.poses import correction_size, mean_correction, register_to_reference, registration_view

    rng = np.random.default_rng(29)
    static = model.static
    ref = [registration_view(v, cfg, rng, keep=lab == static) for v, lab in zip(views[canonical], labels[canonical])]
    mov = [registration_view(v, cfg, rng, keep=lab == static) for v, lab in zip(views[other], labels[other])]
    C, sizes = register_to_reference(mov, ref, cfg)
    views[other] = [v.moved(c) for v, c in zip(views[other], C)]
    notes = [f"{other} views registered to the {canonical} state's static surfaces: median {np.median(sizes[:, 0]):.2f} deg"
             f" / {np.median(sizes[:, 1]):.1f} mm, largest {sizes[:, 0].max():.2f} deg / {sizes[:, 1].max():.1f} mm"]
    if share > 0:
        H = np.linalg.inv(mean_correction(C, centre, share))
        for s in views:
            views[s] = [v.moved(H) for v in views[s]]
        model.move_frame(H)
        ang, mm = correction_size(H, centre)
        notes.append(f"both states and the model moved {ang:.3f} deg / {mm:.1f} mm ({100 * share:.0f} % of that "
                     f"correction back), into the frame the given poses set")
    return notes


def _mirror_check(src: np.ndarray, dst: np.ndarray, T0: np.ndarray, others: np.ndarray, matches: Matches | None,
                  extent: float, voxel: float, tie: TieBreak, space: FreeSpace | None = None) -> tuple[np.ndarray, str]:
    """The (4,4) motion of a part -- ``T0`` or one of its mirror motions -- that the evidence prefers.

    ``src``/``dst``: (N,3) the part's depth points in the canonical / other state (m); ``others``:
    (K,3) the other parts' canonical points. Returns the motion and a log note ("" when ``T0`` stays).
    """
    md = 2 * voxel
    clouds = IcpClouds(src, dst, voxel)
    cands = [clouds.icp(T0, md)] + [clouds.icp(T0 @ F, md) for F in half_turns(src)]
    T, fit, rmse = pick_motion(cands, src, dst, None, "", "", md, tie, matches, others, tie.match_gate_m(extent), space)
    if np.degrees(geodesic_angle(T[:3, :3], cands[0][0][:3, :3])) < 1.0:
        return T0, ""
    a0, a1 = turn_deg(T0), turn_deg(T)
    return T, (f"learned motion ({a0:.1f} deg) replaced by its mirror ({a1:.1f} deg, ICP fitness {fit:.3f}): "
               f"the matches, the free space along its path or the hinge's attachment contradict it")
