"""A motion refitted the way joints move: a part slides, or it turns about a fixed line.

Rigid ICP on a part's points is free in the directions its faces leave open (a drawer's front
and the long faces that slide along themselves let a fit tilt by a degree or two; a door's face
fits any turn that keeps its plane), so every refit is constrained to what a joint can do
(:func:`refit`), scored against the motion it replaces (:func:`refit_labelled`), and a turn's line
is placed by the soft fit of the part's edges (:func:`polish_turn`), which point-to-plane ICP does
not see.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from recon.motion_init import PartMotion, hinge_axis, hinge_fit, icp, translation_fit
from recon.parts.evidence import Scene, as_matrix
from twin.capture import STATES
from twin.geometry import perpendiculars


def hinged(m: PartMotion, max_pitch: float, slide_deg: float) -> PartMotion:
    """``m`` as a turn about a fixed line if it turns by over ``slide_deg`` and shifts by over
    ``max_pitch`` (m) along its rotation axis: that shift removed (a revolute joint does not screw).

    A rigid fit may carry one door onto its identical neighbour above it (a turn with a shift of
    the door's height along the hinge); without the shift such a fit carries nothing onto anything.
    Smaller shifts are left alone: they are the noise of the fitted axis's direction, which a
    hinge line a few decimetres off the origin turns into centimetres, and removing them would
    move the part by as much.
    """
    if m.angle_deg <= slide_deg:
        return m
    axis = hinge_axis(m.R, m.T)[1]
    if abs(m.T @ axis) <= max_pitch:
        return m
    return PartMotion(m.R, m.T - (m.T @ axis) * axis, m.fitness, m.rmse, m.n_matches)


def refit(scene: Scene, m: PartMotion, start_pts: np.ndarray, end_pts: np.ndarray) -> PartMotion:
    """ICP of the (N,3) start points onto the (N',3) end points from ``m``, as a joint moves.

    A fit that turns by under ``slide_deg`` is redone as a pure translation: a part slides or it
    turns by a visible angle (on points of two drawers that slide different lengths a small turn
    fits both at once, a blur that is neither). A turn is refitted as a turn about a line
    (:func:`recon.motion_init.hinge_fit`): joints do not screw.
    """
    if len(start_pts) < 10 or len(end_pts) < 10:
        return m
    v = scene.voxel
    T, fit, rmse = icp(start_pts, end_pts, as_matrix(m), 2 * v, v)
    rigid = PartMotion(T[:3, :3].copy(), T[:3, 3].copy(), fit, rmse, m.n_matches)
    if rigid.angle_deg > scene.cfg.slide_deg:
        R, t, fit, rmse = hinge_fit(start_pts, end_pts, rigid.R, rigid.T, 2 * v, v)
        return PartMotion(R, t, fit, rmse, m.n_matches)
    c = start_pts.mean(0)
    t_fit, t_rmse, t = translation_fit(start_pts, end_pts, m.R @ c + m.T - c, 2 * v, v)
    return PartMotion(np.eye(3), t, t_fit, t_rmse, m.n_matches)


def refit_labelled(scene: Scene, m: PartMotion, sel: dict[str, np.ndarray]) -> PartMotion:
    """``m`` refitted on the points ``sel`` (per state (M_s,) flags) it is given, or kept.

    ICP minimises squared residuals, so on a label that holds two parts (two drawers on one axis,
    a centimetre apart in their slides) it settles between them, or tilts to fit both: then neither
    part fits it any more. Of ``m`` and its refit, the one with the larger soft fit on the labelled
    points wins; the exact motion of the part that holds most of them beats a blur of two. A turn
    is then polished (:func:`polish_turn`) on the labelled points and the moved points around them
    (:meth:`Scene.around`): a door's label may hold only the part of it that the turn already fits.
    """
    new = refit(scene, m, scene.clouds["start"][sel["start"]], scene.clouds["end"][sel["end"]])
    slide_deg = scene.cfg.slide_deg
    if 0.0 < m.angle_deg <= slide_deg:  # a blur or a tilted slide: not a motion to keep
        return new
    best = max([m, new], key=lambda c: scene.soft_fit(c, sel))
    return polish_turn(scene, best, scene.around(sel)) if best.angle_deg > slide_deg else best


def polish_turn(scene: Scene, m: PartMotion, sel: dict[str, np.ndarray]) -> PartMotion:
    """The turn ``m`` moved to the turn about a line of the largest soft fit on the points ``sel``
    (per state (M_s,) flags), by Nelder-Mead over the rotation (3) and the line's position (2),
    from steps of ``polish_step_deg`` and ``polish_step_m``; ``m`` itself where that gains under
    ``polish_gain`` of a part's worth.

    ICP on a flat door settles degrees off: its face fits any turn that keeps the face's plane,
    and point-to-plane distances do not see the door's edges overhang. The soft fit does (a point
    beyond the other state's edge costs its distance), so its maximum is the door's turn.

    Here, and only here, a point lands only on a face that faces its way (:meth:`Scene.landing`):
    the soft fit of a slab also peaks where the turn shifts it by its own thickness (front face on
    the back face's plane), and the polish, which decides where the hinge line lies, must not
    settle there. Everywhere else the evidence stays unoriented (the facing test changes which
    motions the selection keeps, though the true motions' fits change by under 0.3 %).
    """
    cfg = scene.cfg
    # Every k-th point, at most polish_points per state: the sum scaled back estimates the soft fit
    # of all of them at a fraction of the cost.
    idx = {s: np.nonzero(sel[s])[0] for s in STATES}
    if min(len(idx[s]) for s in STATES) < 10:
        return m
    step = {s: max(1, -(-len(idx[s]) // cfg.polish_points)) for s in STATES}
    pts = {s: scene.clouds[s][idx[s][:: step[s]]] for s in STATES}
    nrm = {s: scene.facing[s][idx[s][:: step[s]]] for s in STATES}
    p0, u = hinge_axis(m.R, m.T)
    e1, e2 = perpendiculars(u)
    rv0 = Rotation.from_matrix(m.R).as_rotvec()

    def motion(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        R = Rotation.from_rotvec(rv0 + x[:3]).as_matrix()
        p = p0 + x[3] * e1 + x[4] * e2
        return R, p - R @ p

    def fits(x: np.ndarray) -> dict[str, np.ndarray]:
        """Per state the sampled points' soft fits under the turn moved by ``x``."""
        R, T = motion(x)
        forward = scene.landing("end", pts["start"] @ R.T + T, nrm["start"] @ R.T)[0]
        back = scene.landing("start", (pts["end"] - T) @ R, nrm["end"] @ R)[0]
        return {"start": scene.soft(forward), "end": scene.soft(back)}

    def loss(x: np.ndarray, fit: dict[str, np.ndarray] | None = None) -> float:
        fit = fits(x) if fit is None else fit
        return -float(sum(step[s] * fit[s].sum() for s in STATES))

    given = fits(np.zeros(5))
    before = -loss(np.zeros(5), given)
    x = ridge_scan(scene, loss, before, pts["start"], given["start"], m.R, u, e1, e2)
    # A restart with a quarter of the steps: one Nelder-Mead run stalls on the flat ridge of a
    # door's face short of the optimum.
    for scale, evals in ((1.0, cfg.polish_evals), (0.25, cfg.polish_evals // 2)):
        steps = scale * np.r_[np.full(3, np.radians(cfg.polish_step_deg)), np.full(2, cfg.polish_step_m)]
        res = minimize(loss, x, method="Nelder-Mead", options={
            "initial_simplex": np.vstack([x, x + np.diag(steps)]), "maxfev": evals, "xatol": 1e-4,
            "fatol": 0.5})
        x = res.x
    if -res.fun - before < cfg.polish_gain * scene.min_size:
        return m
    R, T = motion(x)
    return PartMotion(R, T, m.fitness, m.rmse, m.n_matches)


def ridge_scan(scene: Scene, loss, before: float, pts: np.ndarray, fits: np.ndarray, R: np.ndarray,
               u: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """(5,) start of :func:`polish_turn`'s search: the best of ``loss`` over hinge lines moved
    along the flat ridge of the turn's part, zero if none beats the line it has.

    Moving a turn's line by dp shifts what it carries by (I - R) dp. Along one direction of dp that
    shift lies in the part's own plane, across its width: a door slides along itself, which only
    its edges see. A local search from a line found centimetres out along that ridge climbs it a
    few points of soft fit at a time over dips, and stalls; so the line is first scanned along the
    ridge, sliding the part by up to ``ridge_reach`` of its width either way in ``ridge_steps``
    steps of the width.

    ``before``: the soft fit at the line given (-``loss`` at zero); ``pts``: (N,3) the part's start
    points (m); ``fits``: (N,) their soft fit under the turn, which weighs the part's width
    direction (the points given may take in a strip of a neighbour); ``R``: the turn; ``u``: its
    axis; ``e1``, ``e2``: the unit vectors ``loss``'s last two entries move the line along.
    """
    if fits.sum() <= 0:
        return np.zeros(5)
    w = fits / fits.sum()
    c = pts - w @ pts
    c -= np.outer(c @ u, u)
    width_dir = np.linalg.svd(c * np.sqrt(w)[:, None], full_matrices=False)[2][0]
    along = (c @ width_dir)[fits > 0]
    width = float(np.percentile(along, 95) - np.percentile(along, 5))
    basis = np.stack([e1, e2], 1)
    # Per metre of slide along the part's width in the end state, the line's move in (e1, e2).
    per_metre = np.linalg.solve(np.eye(2) - basis.T @ R @ basis, basis.T @ (R @ width_dir))
    step = max(scene.spacing["start"], width / scene.cfg.ridge_steps)
    reach = width * scene.cfg.ridge_reach
    slides = np.arange(-reach, reach + step / 2, step)
    cands = [np.zeros(5)] + [np.r_[0.0, 0.0, 0.0, t * per_metre] for t in slides]
    scores = [-before] + [loss(x) for x in cands[1:]]
    return cands[int(np.argmin(scores))]
