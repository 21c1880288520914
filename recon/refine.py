"""Final motion refinement: register each part's depth between the states, from the learned motion.

At ~128 px the Gaussian losses leave a part's motion a fraction of a pixel off (about a degree
on a door), while the captured depth pins it down far better. After training, every view is
labelled by rendering the trained Gaussians (hard assignment), each part's depth points of the two
states are registered by ICP starting from the learned motion -- rigid for revolute parts, a pure
translation for prismatic ones -- and the result replaces the learned motion when it fits the
depth at least as well. Only the surface both states saw is registered (:func:`covisible`), forwards
and backwards averaged (:func:`register_part`): what one state alone saw of a part has no
counterpart in the other, and ICP would pair it with whatever lies nearest. Before that, a turning
part's learned motion is tested against its mirror motions (:func:`recon.motion_init.half_turns`) by
the evidence of :class:`recon.motion_init.TieBreak`: training cannot leave a mirror solution it
started in (both fit the depth alike), so the test is repeated on what training made of the part.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from recon.body_frame import AxisSnap, body_frame, faces, nearest_direction
from recon.data import TrainView, backproject
from recon.gaussians import ArticulatedGaussians, rotmat_to_quat
from recon.correspondence import Matches
from recon.motion_init import FreeSpace, IcpClouds, TieBreak, half_turns, pick_motion, translation_fit, turn_deg
from recon.poses import mean_correction, normal_equations, twist
from twin.geometry import furthest_move, geodesic_angle, make_transform, perpendiculars, screw_from_motion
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
                   space: FreeSpace | None = None, labels: dict[str, list[np.ndarray]] | None = None,
                   covisible_only: bool = True, symmetric: bool = True, hinge: bool = True,
                   snap: AxisSnap | None = None, min_covisible: float = 0.5, rounds: int = 1,
                   settle: float = 0.0) -> list[str]:
    """Refine every movable part's motion in place; returns what was done, for the log.

    ``matches``: the lifted matches canonical -> other (all of them, not only those that agree with
    the initial motions); with ``tie``, a turning part whose mirror motion the evidence prefers
    (with ``space``, where the capture saw empty space) takes it (:func:`_mirror_check`).
    ``labels``: the views' rendered part labels (:func:`rendered_labels`), rendered here when not given.
    ``covisible_only``, ``symmetric``, ``hinge``, ``min_covisible``: as :func:`register_part`
    (``ReconConfig.refine_covisible`` / ``refine_symmetric`` / ``refine_hinge`` / ``refine_covisible_min``).
    ``rounds``, ``settle``: the fine pass's repeats, as :func:`register_part` (``ReconConfig.refine_rounds``
    / ``refine_settle``).
    ``snap``: axes near the static body's square frame (from both states' static depth,
    :mod:`recon.body_frame`) are moved onto it; None: never.
    """
    notes = []
    labels = labels if labels is not None else rendered_labels(model, views, canonical)
    R, T = model.part_motion()
    R, T = R.detach().cpu().numpy(), T.detach().cpu().numpy()
    voxel = max(extent / 200.0, 0.003)
    frame = None
    if snap is not None and snap.snap_deg > 0:
        body, eyes = [np.zeros((0, 3))], [np.zeros((0, 3))]
        for s in (canonical, other):
            for v, lab in zip(views[s], labels[s]):
                body.append(backproject(v, torch.as_tensor(lab == model.static))[0])
                eyes.append(np.broadcast_to(v.camera.c2w[:3, 3], body[-1].shape))
        found = faces(np.vstack(body), np.vstack(eyes), voxel, snap)
        frame = body_frame(found, snap)
        notes.append(f"the body's square frame: {len(frame)} directions from {len(found)} flat faces")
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
        def seen(T, tol, src=src, dst=dst, k=k):
            return (covisible(src, T, views[other], labels[other], k, tol),
                    covisible(dst, np.linalg.inv(T), views[canonical], labels[canonical], k, tol))
        T1, accepted = register_part(src, dst, T0, bool(model.prismatic[k]), voxel,
                                     seen if covisible_only else None, symmetric, min_covisible=min_covisible,
                                     hinge=hinge, frame=frame,
                                     snap_deg=snap.snap_deg if snap is not None else 0.0,
                                     snap_reach=snap.slide_reach if snap is not None else 0.0,
                                     rounds=rounds, settle=settle)
        if accepted:
            with torch.no_grad():
                model.motion_quats[k] = torch.as_tensor(rotmat_to_quat(T1[:3, :3]), dtype=torch.float32)
                model.motion_trans[k] = torch.tensor(T1[:3, 3].copy(), dtype=torch.float32)
            notes.append(f"part {k}: motion refined by depth registration ({'; '.join(accepted)})")
        else:
            notes.append(f"part {k}: learned motion kept (registration did not fit better)")
    return notes


def covisible(points: np.ndarray, T: np.ndarray, views: list[TrainView], labels: list[np.ndarray], k: int,
              tol: float) -> np.ndarray:
    """(N,) bool: which of a part's (N,3) points (m, world) in one state, moved by the (4,4) ``T`` into
    the other state, land within ``tol`` (m) of part ``k``'s measured depth in at least one of that
    state's ``views`` (with their (H,W) part ``labels``): the part's surface the other state saw too.

    A point is tested at the pixel it projects to, against that pixel's depth along the ray; so a
    face turned away from, hidden from or outside every view of the other state is not covisible.
    """
    moved = points @ T[:3, :3].T + T[:3, 3]
    seen = np.zeros(len(points), bool)
    for v, lab in zip(views, labels):
        uv, z = v.camera.project(moved)
        ok = np.isfinite(uv).all(1) & (z > 0)
        col = np.floor(np.where(ok, uv[:, 0], -1)).astype(int)  # project's u is the column + 0.5
        row = np.floor(np.where(ok, uv[:, 1], -1)).astype(int)
        ok &= (col >= 0) & (col < v.width) & (row >= 0) & (row < v.height)
        i = np.flatnonzero(ok)
        depth = v.depth.cpu().numpy()[row[i], col[i]]
        hit = (lab[row[i], col[i]] == k) & (depth > 0) & (np.abs(depth - z[i]) < tol)
        seen[i[hit]] = True
    return seen


def midpoint(A: np.ndarray, B: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(4,4) the motion halfway between the (4,4) motions ``A`` and ``B`` of a part that lies about
    ``centre`` (3,) (m, before the motion): ``A`` followed by half of the step from ``A`` to ``B``
    (its rotation about ``centre`` and its displacement of it, halved)."""
    return A @ mean_correction(np.stack([np.eye(4), np.linalg.inv(A) @ B]), centre)


def register_part(src: np.ndarray, dst: np.ndarray, T0: np.ndarray, prismatic: bool, voxel: float,
                  seen=None, symmetric: bool = True, min_points: int = 50, min_covisible: float = 0.5,
                  hinge: bool = True, frame: np.ndarray | None = None, snap_deg: float = 0.0,
                  snap_reach: float = 0.0, rounds: int = 1, settle: float = 0.0) -> tuple[np.ndarray, list[str]]:
    """A part's (4,4) motion from its (N,3) canonical points ``src`` to its (M,3) other-state points
    ``dst`` (m), by ICP from ``T0`` -- rigid, or for a ``prismatic`` part a pure translation -- coarse
    to fine (``voxel``, then half of it, m); and the log notes of the passes that were kept.

    ``seen(T, tol)`` -> ((N,) bool, (M,) bool): the points of each cloud the other state saw under
    the motion ``T`` (:func:`covisible`); each pass registers only those (when both keep
    ``min_points``). A face that one state alone saw (a door's edge, its inside) has no counterpart,
    so ICP pairs it with the nearest surface of the other state and pulls the motion off.
    The fine pass is repeated, its covisible points chosen again under the motion it ended with,
    up to ``rounds`` times in all, until a pass moves no point of the part by ``settle`` (m) or more:
    the points a pass keeps are those its start motion aligns, so along a direction the depth barely
    pins (a door slid in its own plane, which puts its hinge line off along the door's normal) each
    pass goes only part of the way, and the rim that would pull it further is left out until the
    motion has come nearer.
    ``symmetric``: a turning part's motion is the midpoint of ICP forwards (``src`` onto ``dst``) and
    the inverse of ICP backwards, whose biases from what each cloud lacks are opposite (a prismatic
    part's translation is averaged the same way always).
    A pass is kept unless it lost much of the part's overlap (ICP from a close start is reliable).
    ``hinge``: a turning part's result is then moved onto a hinge's motion (:func:`hinge_motion`,
    in the last kept pass's cost).
    ``frame`` (K,3): the body's square directions (:func:`recon.body_frame.body_frame`); a joint
    direction (after the hinge step, or else ICP's) within ``snap_deg`` (deg) of one of them is
    then moved onto it, in the same cost (:func:`along_constraint`): the body's faces know their
    directions better than the part's registration knows its axis. A slide's direction is as good
    as its end's sideways error over its travel, so a short one is snapped from further off: within
    the larger of ``snap_deg`` and the angle of ``snap_reach`` (m) sideways over its travel.
    """
    T1, accepted = T0, []
    centre = src.mean(0)
    # Coarse to fine: the coarse pass pulls the motion into the fine pass's capture range; the
    # fine pass sets the accuracy (at extent/200 a drawer's direction stays ~0.7 deg off,
    # at extent/400 ~0.03 deg on 128 px captures).
    passes, first, last = [(voxel, True), (voxel / 2, True)] + [(voxel / 2, True)] * max(rounds - 1, 0), [], None
    at_start = None
    if seen is not None:
        at_start = ka, kb = seen(T0, 2 * voxel)  # also the first covisible pass's, while no pass has moved T1
        if min(ka.mean(), kb.mean()) < min_covisible:
            # the start is too far off for what the other state saw of the part to be told: every
            # point is registered first, and what is covisible is judged under that motion
            passes = [(voxel, False), (voxel / 2, False)] + passes
            first = [f"{100 * ka.mean():.0f} / {100 * kb.mean():.0f} % of the points covisible from the start: "
                     f"all of them registered first"]
    probe = src[:: max(1, len(src) // 2000)]
    fine, repeats = len(passes) - max(rounds, 1), 0  # the fine pass's index; those after it are its repeats
    for i, (vx, covis) in enumerate(passes):
        start = at_start if T1 is T0 and vx == voxel else None
        Tn, fit0, fit, rmse0, rmse, note, pair = _register_pass(src, dst, T1, vx, seen if covis else None, start,
                                                                prismatic, symmetric, centre, min_points)
        if fit < 0.95 * fit0:
            if i > fine:
                break  # a repeat that did not fit starts the next one from the same motion: the same again
            continue
        step = furthest_move(Tn, T1, probe)
        T1, last = Tn, (pair, 2 * vx)
        if i > fine:
            repeats += 1
        else:
            accepted.append(f"voxel {vx * 1000:.1f} mm: fitness {fit0:.3f} -> {fit:.3f}, "
                            f"RMSE {rmse0 * 1000:.2f} -> {rmse * 1000:.2f} mm{note}")
        if i >= fine and step < settle:
            break
    if last is None:
        return T1, accepted
    accepted = first + accepted
    if repeats:
        accepted.append(f"the fine pass repeated {repeats} times, its last step {step * 1000:.2f} mm")
    return _onto_joint(T1, last, prismatic, hinge, frame if snap_deg > 0 else None, snap_deg, snap_reach, accepted)


def _onto_joint(T1: np.ndarray, last: tuple, prismatic: bool, hinge: bool, frame: np.ndarray | None,
                snap_deg: float, snap_reach: float, accepted: list[str]) -> tuple[np.ndarray, list[str]]:
    """:func:`register_part`'s last steps on its registered (4,4) ``T1``: onto a hinge's motion, then
    the axis onto the body's square ``frame`` (None: not); the motion and ``accepted`` with their notes."""
    T2 = T1
    if hinge and not prismatic:
        T2, slide = hinge_motion(T1, *last)
        if slide:
            accepted.append(f"onto a hinge: a slide of {slide * 1000:.1f} mm along the axis taken out "
                            f"(the motion turned by {np.degrees(geodesic_angle(T2[:3, :3], T1[:3, :3])):.2f} deg)")
    if frame is not None:
        T3, off = _snapped(T1, T2, last, prismatic, hinge, frame, snap_deg, snap_reach)
        if T3 is not None:
            T2 = T3
            accepted.append(f"axis onto the body's square direction {off:.2f} deg away")
    return T2, accepted


def _register_pass(src: np.ndarray, dst: np.ndarray, T1: np.ndarray, vx: float, seen, at_start, prismatic: bool,
                   symmetric: bool, centre: np.ndarray, min_points: int) -> tuple:
    """One pass of :func:`register_part` at voxel ``vx`` (m) from the (4,4) ``T1``, on the points
    ``seen(T1, 2 vx)`` keeps (``at_start``: that pair already computed; ``seen`` None: every point):
    (the (4,4) motion, fitness before, after, RMSE before, after (m), a log note, the :class:`IcpClouds`)."""
    md = 2 * vx
    a, b, note = src, dst, ""
    if seen is not None:
        ka, kb = at_start if at_start is not None else seen(T1, md)
        if ka.sum() >= min_points and kb.sum() >= min_points:
            a, b = src[ka], dst[kb]
            note = f", {100 * ka.mean():.0f} / {100 * kb.mean():.0f} % of the points covisible"
    pair = IcpClouds(a, b, vx)
    fit0, rmse0 = pair.fitness(T1, md)
    if prismatic:
        forward = make_transform(t=translation_fit(a, b, T1[:3, 3], md, vx)[2])
        back = make_transform(t=translation_fit(b, a, -T1[:3, 3], md, vx)[2])
    else:
        forward = pair.icp(T1, md)[0]
        back = IcpClouds(b, a, vx).icp(np.linalg.inv(T1), md)[0] if symmetric else None
    # forwards and backwards averaged: what each cloud lacks biases each the opposite way
    Tn = forward if back is None else midpoint(forward, np.linalg.inv(back), centre)
    fit, rmse = pair.fitness(Tn, md)
    return Tn, fit0, fit, rmse0, rmse, note, pair


def _snapped(T1: np.ndarray, T2: np.ndarray, last: tuple, prismatic: bool, hinge: bool, frame: np.ndarray,
             snap_deg: float, snap_reach: float) -> tuple[np.ndarray | None, float]:
    """:func:`register_part`'s snap: the (4,4) motion nearest ICP's ``T1`` in ``last``'s cost with its
    axis on the ``frame`` direction nearest the hinge's motion ``T2`` or, failing that, ``T1``'s (the
    hinge's turn that takes a slide out can tilt the axis further off), and how far off it was (deg);
    (None, inf) where none is within reach."""
    near = [nearest_direction(joint_direction(M, prismatic), frame) for M in (T2, T1)
            if prismatic or screw_from_motion(M)[2] >= 1e-3]  # a turn too small has no axis
    reach = snap_deg
    if prismatic and snap_reach > 0:
        reach = max(snap_deg, float(np.degrees(np.arctan2(snap_reach, np.linalg.norm(T1[:3, 3])))))
    axis, off = next(((a, o) for a, o in near if o <= reach), (None, np.inf))
    if axis is None:
        return None, off
    return constrained_motion(T1, *last, along_constraint(axis, prismatic, hinge)), off


def hinge_motion(T: np.ndarray, pair: IcpClouds, max_dist: float, iterations: int = 5) -> tuple[np.ndarray, float]:
    """The (4,4) motion a hinge makes -- a turn about a line, with no slide along it -- that costs the
    registration of ``pair`` (its ``src`` onto ``dst``, pairs within ``max_dist`` m) least more than
    the (4,4) motion ``T`` it ended with (:func:`constrained_motion`); and the slide (m) ``T`` had
    (0 where nothing was done: too few pairs, or too small a turn to have an axis).

    Depth pins most of a part's motion but leaves some directions almost free: a round door turned
    about its own centre, a slab spun in its own plane, barely move its surface. ICP ends anywhere
    along them, and a motion moved along them is a screw that slides along its axis, with the axis
    tilted -- which a hinge cannot do. So the slide is taken out by turning where turning costs the
    depth nothing, and by sliding where sliding costs it less.
    """
    _, _, angle, along = screw_from_motion(T)
    if angle < 1e-3:
        return T, 0.0
    T2 = constrained_motion(T, pair, max_dist, lambda M: np.array([screw_from_motion(M)[3]]), iterations)
    return (T, 0.0) if T2 is None else (T2, abs(along))


def constrained_motion(T: np.ndarray, pair: IcpClouds, max_dist: float, constraint, iterations: int = 5) -> np.ndarray | None:
    """The (4,4) motion with ``constraint(M)`` -> (m,) zero that costs the registration of ``pair``
    least more than the (4,4) motion ``T`` it ended with, ``T`` taken as its best fit; None with
    fewer than 6 pairs within ``max_dist`` (m).

    The registration's cost near ``T`` is its Gauss-Newton quadratic (point-to-plane, a world-side
    twist about the paired points' centre, every pair weighed alike); the constraint is linearised
    (central differences) and solved again ``iterations`` times.
    """
    moved = pair.points_a @ T[:3, :3].T + T[:3, 3]
    dist, idx = pair.tree.query(moved, distance_upper_bound=max_dist)
    ok = np.isfinite(dist)
    if ok.sum() < 6:
        return None
    p, n = moved[ok], pair.normals_b[idx[ok]]
    centre = p.mean(0)
    H = normal_equations(p, pair.points_b[idx[ok]], n, centre, np.inf)[0]
    Hi = np.linalg.inv(H + 1e-9 * np.trace(H) * np.eye(6))

    def c(x: np.ndarray) -> np.ndarray:
        return np.atleast_1d(constraint(twist(x, centre) @ T))

    x = np.zeros(6)
    for _ in range(iterations):
        g = c(x)
        G = np.stack([(c(x + 1e-7 * e) - c(x - 1e-7 * e)) / 2e-7 for e in np.eye(6)], 1)  # (m,6)
        # least x'Hx with the constraint's linearisation about x, g + G (x' - x), zero
        x = -Hi @ G.T @ np.linalg.solve(G @ Hi @ G.T, g - G @ x)
    return twist(x, centre) @ T


def joint_direction(T: np.ndarray, prismatic: bool) -> np.ndarray:
    """(3,) unit direction of the joint making the (4,4) motion ``T``: a slide's, or a turn's axis."""
    return T[:3, 3] / max(np.linalg.norm(T[:3, 3]), 1e-12) if prismatic else screw_from_motion(T)[0]


def along_constraint(axis: np.ndarray, prismatic: bool, hinge: bool):
    """The constraint (:func:`constrained_motion`) of a joint along the unit ``axis`` (3,): a slide
    along it (no turn, nothing across it), or a turn about a line along it (with ``hinge``, and no
    slide along that line)."""
    u, v = perpendiculars(axis)
    if prismatic:
        return lambda M: np.concatenate([Rotation.from_matrix(M[:3, :3]).as_rotvec(), [M[:3, 3] @ u, M[:3, 3] @ v]])

    def turn(M: np.ndarray) -> np.ndarray:
        d, _, _, along = screw_from_motion(M)
        return np.array([d @ u, d @ v] + ([along] if hinge else []))
    return turn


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
