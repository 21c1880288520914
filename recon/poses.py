"""Camera poses are estimates: register every view's depth to the other views' before anything lifts
pixels to 3D (mask consistency, discovery, motion initialisation, training).

Two steps, both on the captured depth (no labels needed):

1. **Within a state** (:func:`register_state`): each view's points (and shading) are registered, by
   robust point-to-plane Gauss-Newton with projective association and a prior towards the given
   pose, to the depth of its nearest views of the same state; all views' increments are solved
   together and the step is repeated. The mean correction is removed each round, so the state keeps
   the frame the given poses define on average (the gauge): the best estimate of the true frame
   when the pose errors are independent. When they drift along the recording instead (odometry:
   exact at the first view, growing from there), the state takes its first view's frame
   (:func:`state_frame`).
2. **Between the states** (:func:`align_states`, opt-in): all end-state views are registered to the
   start state's depth as one rigid correction, with a tight, robust gate that the moved parts (far
   from their old surfaces) barely pull; the end state's cameras take the correction.

Corrections are rigid transforms ``C`` (4,4) applied on the world side: ``c2w <- C @ c2w``.
A correction larger than the config's limits is refused (the view keeps its given pose, and the
report says so): a registration that far from its start has more likely slid along a surface
than found the pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from twin.capture import STATES, Capture, View
from recon.pose_pairs import (DepthView, associate, depth_view, registration_view, robust_scale,  # noqa: F401
                              tukey_weights, view_terms, world_samples)


@dataclass
class PoseRegistration:
    """What :func:`register_capture` did.

    Attributes:
        corrections: ``corrections[state]`` -> (V,4,4) world-side corrections, one per train view.
        rotation_deg, translation_mm: ``[state]`` -> (V,) size of each correction.
        fitness: ``[state]`` -> (V,) inlier fraction of each view's final registration.
        refused: ``[state]`` -> view indices whose correction exceeded the limits (kept as given).
        frames: ``[state]`` -> the frame the views kept (:func:`state_frame`): ``{"frame": "mean" |
            "first" | "given", "view": the first view's index, "drift_ratio", "drift_limit"}``.
        between_states: the end state's correction (4,4) to the start state's frame, its size and fitness.
    """

    corrections: dict[str, np.ndarray] = field(default_factory=dict)
    rotation_deg: dict[str, np.ndarray] = field(default_factory=dict)
    translation_mm: dict[str, np.ndarray] = field(default_factory=dict)
    fitness: dict[str, np.ndarray] = field(default_factory=dict)
    refused: dict[str, list[int]] = field(default_factory=dict)
    frames: dict[str, dict] = field(default_factory=dict)
    between_states: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """JSON-ready figures for the train log."""
        out = {}
        for s in self.corrections:
            out[s] = {"median_rotation_deg": float(np.median(self.rotation_deg[s])),
                      "max_rotation_deg": float(np.max(self.rotation_deg[s])),
                      "median_translation_mm": float(np.median(self.translation_mm[s])),
                      "max_translation_mm": float(np.max(self.translation_mm[s])),
                      "min_fitness": float(np.min(self.fitness[s])), "refused_views": self.refused[s],
                      "frame": self.frames.get(s, {}),
                      "corrections": np.round(self.corrections[s], 7).tolist()}
        if self.between_states:
            out["between_states"] = json_ready(self.between_states)
        return out

    def events(self) -> list[str]:
        lines = []
        for s in self.corrections:
            lines.append(f"{s} views registered to each other: corrections median {np.median(self.rotation_deg[s]):.2f} deg "
                         f"/ {np.median(self.translation_mm[s]):.1f} mm, largest {np.max(self.rotation_deg[s]):.2f} deg "
                         f"/ {np.max(self.translation_mm[s]):.1f} mm"
                         + (f"; {len(self.refused[s])} view(s) kept as given (correction beyond the limits)"
                            if self.refused[s] else "") + _frame_note(self.frames.get(s, {})))
        b = self.between_states
        if b:
            lines.append(f"end state registered to the start state: {b['rotation_deg']:.2f} deg / {b['translation_mm']:.1f} mm "
                         f"(fitness {b['fitness']:.2f}{'; not applied: beyond the limits or too little depth' if b.get('refused') else ''})")
        return lines


def _frame_note(f: dict) -> str:
    if f.get("frame") == "first":
        why = (f"the corrections drift along the views' order, ratio {f['drift_ratio']:.2f} < {f['drift_limit']:.2f}"
               if f.get("drift_ratio", 1.0) < f.get("drift_limit", 0.0) else "as configured")
        return f"; frame of view {f['view']}, the first ({why})"
    if "drift_ratio" in f:
        return f"; frame of the given poses' mean (drift ratio {f['drift_ratio']:.2f}, limit {f['drift_limit']:.2f})"
    return ""


def json_ready(d: dict) -> dict:
    """``d`` with its arrays as nested lists rounded to 7 decimals (for the train log)."""
    return {k: (np.round(v, 7).tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


# ------------------------------------------------------------------------------------------ geometry
def correction_size(C: np.ndarray, centre: np.ndarray) -> tuple[float, float]:
    """Rotation (deg) and displacement of ``centre`` (mm) of a world-side correction (4,4)."""
    R = C[:3, :3]
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2
    ang = np.degrees(np.arctan2(np.linalg.norm(axis), (np.trace(R) - 1) / 2))  # exact near 0, unlike arccos
    moved = C[:3, :3] @ centre + C[:3, 3] - centre
    return float(ang), float(1000 * np.linalg.norm(moved))


def _rotvec(R: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(R, np.float64))[0].ravel()


def _rot(w: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(w, np.float64).reshape(3, 1))[0]


def mean_correction(corrections: np.ndarray, centre: np.ndarray, share: float = 1.0) -> np.ndarray:
    """(4,4) the mean of corrections (V,4,4) -- rotation vector about ``centre`` and displacement
    of it, averaged -- times ``share``."""
    t = np.stack([_tangent(C, centre) for C in corrections]).mean(0)
    return twist(share * t, centre)


def remove_mean(corrections: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(V,4,4) corrections with their mean (:func:`mean_correction`) removed, so that together
    they do not move the frame."""
    Gi = np.linalg.inv(mean_correction(corrections, centre))
    return np.stack([Gi @ C for C in corrections])


def normal_equations(src: np.ndarray, q: np.ndarray, n: np.ndarray, centre: np.ndarray,
                     scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point-to-plane Gauss-Newton terms of a world-side increment (rotation about ``centre``, then
    translation) with Tukey weights of scale ``scale`` (m): H (6,6), g (6,), residuals (M,)."""
    r = np.sum(n * (src - q), 1)
    J = np.concatenate([np.cross(src - centre, n), n], 1)
    w = tukey_weights(r, scale)
    return (J * w[:, None]).T @ J, (J * w[:, None]).T @ r, r


def _tangent(C: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(6,) rotation vector (rad) about ``centre`` and displacement of ``centre`` (m) of a correction (4,4)."""
    return np.concatenate([_rotvec(C[:3, :3]), C[:3, :3] @ centre + C[:3, 3] - centre])


def _increment(H: np.ndarray, g: np.ndarray, prior: np.ndarray, current: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The (4,4) world-side increment minimising the data's Gauss-Newton cost (``H`` (6,6), ``g``
    (6,), already over the residuals' variance) plus the prior towards the given pose: ``prior`` (6,)
    inverse variances of the rotation (rad^-2) and displacement (m^-2), ``current`` (6,) the
    correction so far (:func:`_tangent`). Directions the data leave open (a view of one plane) stay
    near the given pose."""
    P = np.diag(prior)
    return twist(-np.linalg.solve(H + P, g + P @ current), centre)


def twist(delta: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(4,4) world-side transform of ``delta`` (6,): a rotation vector (rad) about ``centre``, then a translation (m)."""
    C = np.eye(4)
    C[:3, :3] = _rot(delta[:3])
    C[:3, 3] = centre + delta[3:] - C[:3, :3] @ centre
    return C


def pose_prior(cfg) -> np.ndarray:
    """(6,) inverse variances of a given pose's error, from the stated pose noise of ``cfg``."""
    rot, mm = cfg.pose_sigmas()
    return np.array([rot ** -2] * 3 + [mm ** -2] * 3)


def neighbours(c2w: np.ndarray, centre: np.ndarray, k: int, others: np.ndarray | None = None) -> list[np.ndarray]:
    """For each camera (V,4,4), the ``k`` cameras of ``others`` (default: the same set, itself excluded)
    looking at ``centre`` from the nearest directions."""
    d = c2w[:, :3, 3] - centre
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = d if others is None else (others[:, :3, 3] - centre) / np.linalg.norm(others[:, :3, 3] - centre, axis=1, keepdims=True)
    cos = d @ o.T
    if others is None:
        np.fill_diagonal(cos, -np.inf)
    return [np.argsort(-row)[:k] for row in cos]


def box_extent(points: np.ndarray) -> tuple[float, np.ndarray]:
    """Diagonal (m) and centre (3,) of the 1st-99th percentile box of ``points`` (N,3): a few stray
    pixels do not set it."""
    lo, hi = np.percentile(points, 1, axis=0), np.percentile(points, 99, axis=0)
    return float(np.linalg.norm(hi - lo)), (lo + hi) / 2


def _extent_of(dvs: list[DepthView]) -> tuple[float, np.ndarray]:
    return box_extent(np.vstack([world_samples(dv, dv.c2w)[0] for dv in dvs]))


def view_step(dv: DepthView, pose: np.ndarray, targets: list[DepthView], target_poses: np.ndarray, gate: float,
              floor: float, prior: np.ndarray, current: np.ndarray, centre: np.ndarray, cfg) -> tuple[np.ndarray, float] | None:
    """One Gauss-Newton step of a view against ``targets`` held fixed (:func:`view_terms`): the (4,4)
    world-side increment and the view's inlier share, or None with too few pairs. ``prior`` (6,) and
    ``current`` (6,) as :func:`_increment`."""
    t = view_terms(dv, pose, targets, target_poses, gate, floor, centre, cfg)
    if t is None:
        return None
    return _increment(*t.source_equations(), prior, current, centre), t.inliers


def joint_step(dvs: list[DepthView], poses: np.ndarray, C: np.ndarray, nbrs: list[np.ndarray], active: list[bool],
               gate: float, floor: float, prior: np.ndarray, centre: np.ndarray, cfg) -> tuple[np.ndarray, np.ndarray]:
    """One Gauss-Newton step of all views' increments together: each pair (a view against a
    neighbour) constrains both poses, so an error shared along a chain of views (drift) is seen
    through the whole chain, not one neighbour per round. ``poses`` (V,4,4) the current poses, ``C``
    (V,4,4) the corrections so far (for the prior), ``active`` (V,) the views that may move (the
    others are held, as targets). Returns the (V,4,4) increments and (V,) inlier shares (nan where a
    view had too few pairs)."""
    V = len(dvs)
    H = np.zeros((V, 6, V, 6))
    g = np.zeros((V, 6))
    inliers = np.full(V, np.nan)
    for i in range(V):
        if not active[i]:
            continue
        t = view_terms(dvs[i], poses[i], [dvs[j] for j in nbrs[i]], poses[nbrs[i]], gate, floor, centre, cfg)
        if t is None:
            continue
        inliers[i] = t.inliers
        for k, j in enumerate(nbrs[i]):
            sel = t.target == k
            Js, Jd, w, r = t.J_src[sel], t.J_dst[sel], t.w[sel], t.r[sel]
            WJs, WJd = Js * w[:, None], Jd * w[:, None]
            H[i, :, i] += WJs.T @ Js
            g[i] += WJs.T @ r
            if active[j]:
                H[j, :, j] += WJd.T @ Jd
                H[i, :, j] += WJs.T @ Jd
                H[j, :, i] += WJd.T @ Js
                g[j] += WJd.T @ r
    moving = np.nonzero(active)[0]
    steps = np.tile(np.eye(4), (V, 1, 1))
    if len(moving) == 0:
        return steps, inliers
    current = np.stack([_tangent(C[i], centre) for i in moving])
    Hm = H[np.ix_(moving, range(6), moving, range(6))].reshape(6 * len(moving), 6 * len(moving))
    Hm += np.kron(np.eye(len(moving)), np.diag(prior))
    gm = (g[moving] + current * prior).ravel()
    delta = -np.linalg.solve(Hm, gm).reshape(-1, 6)
    for i, d in zip(moving, delta):
        steps[i] = twist(d, centre)
    return steps, inliers


# Fewer flat, edge-free depth pixels than this in a state (tiny images, thin parts) register nothing:
# the poses are kept as given.
MIN_POINTS = 500
FRAMES = ("auto", "mean", "first")  # register_frame's choices (state_frame)


def shrinking_gate(rnd: int, rounds: int, first: float, last: float) -> float:
    """The pairing gate (m) of round ``rnd`` of ``rounds``: geometric from ``first`` to ``last`` over
    the first half of the rounds, then ``last``."""
    return last * (first / last) ** (1 - min(1.0, rnd / max(1, rounds // 2)))


def stated_displacement(cfg, c2w: np.ndarray, centre: np.ndarray) -> float:
    """How far (m) a pose error of three stated stds moves the object's surface: the rotation turns
    the camera about its own centre, so its effect grows with the distance to the object."""
    dist = float(np.median(np.linalg.norm(c2w[:, :3, 3] - centre, axis=1)))
    rot, mm = cfg.pose_sigmas()
    return 3 * (rot * dist + mm)


# ------------------------------------------------------------------------------------------ stages
def register_state(views: list[View], cfg, rng: np.random.Generator):
    """World-side corrections (V,4,4) of one state's views, their sizes (deg, mm), inlier fraction and
    refused views. ``cfg``: a :class:`recon.config.ReconConfig` (``register_*`` fields).

    Each round, every view takes one Gauss-Newton step against its nearest views at their current
    poses: all views' increments solved together (:func:`joint_step`, ``register_jointly``), or each
    view's alone with its neighbours held (a Jacobi step); the gate shrinks from ``register_max_dist`` x 4 to ``register_max_dist`` (x object
    extent) over the first half of the rounds, and the Tukey scale follows the residuals (so depth
    noise sets it, not a fixed length).
    """
    dvs = [registration_view(v, cfg, rng) for v in views]
    V = len(dvs)
    if V < 2 or sum(len(d.samples) for d in dvs) < MIN_POINTS:
        return np.tile(np.eye(4), (V, 1, 1)), np.zeros(V), np.zeros(V), np.zeros(V), [], {"frame": "given"}
    extent, centre = _extent_of(dvs)
    c2w = np.stack([dv.c2w for dv in dvs])
    nbrs = neighbours(c2w, centre, min(cfg.register_neighbours, V - 1))
    C = np.tile(np.eye(4), (V, 1, 1))
    inliers = np.zeros(V)
    refused: set[int] = set()
    floor = cfg.register_max_dist * extent / 4
    prior = pose_prior(cfg)
    gate0 = max(4 * cfg.register_max_dist * extent, stated_displacement(cfg, c2w, centre))
    for rnd in range(cfg.register_rounds):
        frac = min(1.0, rnd / max(1, cfg.register_rounds // 2))
        gate = shrinking_gate(rnd, cfg.register_rounds, gate0, cfg.register_max_dist * extent)
        poses = C @ c2w
        active = [i not in refused and len(dvs[i].samples) >= 50 for i in range(V)]
        if cfg.register_jointly:
            step, inl = joint_step(dvs, poses, C, nbrs, active, gate, floor, prior, centre, cfg)
            inliers = np.where(np.isnan(inl), inliers, inl)
        else:
            step = np.tile(np.eye(4), (V, 1, 1))
            for i in np.nonzero(active)[0]:
                out = view_step(dvs[i], poses[i], [dvs[j] for j in nbrs[i]], poses[nbrs[i]], gate, floor, prior,
                                _tangent(C[i], centre), centre, cfg)
                if out is not None:
                    step[i], inliers[i] = out
        step = remove_mean(step, centre)
        C = step @ C
        for i in range(V):
            ang, mm = correction_size(C[i], centre)
            if ang > cfg.register_max_deg or mm > cfg.register_max_mm:
                refused.add(i)
                C[i] = np.eye(4)
        if frac >= 1 and max(correction_size(s, centre)[0] for s in step) < cfg.register_converged_deg:
            break
    C, frame = state_frame(C, sorted(refused), centre, cfg)
    sizes = np.array([correction_size(c, centre) for c in C])
    return C, sizes[:, 0], sizes[:, 1], inliers, sorted(refused), frame


def drift_ratio(C: np.ndarray, centre: np.ndarray, prior: np.ndarray) -> float:
    """The von Neumann ratio of corrections ``C`` (V,4,4) in the views' order: the mean squared
    step between consecutive views' corrections over twice their variance, each of the six
    components (:func:`_tangent`) in units of its stated std (``prior``, (6,) inverse variances).
    About 1 when the views' errors are independent; near 0 when each is the previous one's plus a
    little (drift along the recording)."""
    t = np.stack([_tangent(c, centre) for c in C]) * np.sqrt(prior)
    spread = float(((t - t.mean(0)) ** 2).sum())  # mean square step and variance both divide by V-1: it cancels
    return float((np.diff(t, axis=0) ** 2).sum()) / (2 * spread) if spread > 0 else 1.0


def state_frame(C: np.ndarray, kept: list[int], centre: np.ndarray, cfg) -> tuple[np.ndarray, dict]:
    """A state's corrections (V,4,4) in the frame ``cfg.register_frame`` names, and what was chosen.

    The corrections come with their mean removed (the given poses' mean frame). With the frame of the
    first view, all of them are moved by one world-side transform that brings the first registered
    view back to its given pose; the views' relative poses are kept. ``kept``: views left as given
    (refused), which neither count nor move. ``auto`` decides on :func:`drift_ratio`: under
    independent errors its std is sqrt((V-2)/((V-1)(V+1))), and drift is called when the ratio lies
    ``cfg.register_drift_z`` of those below 1.
    """
    if cfg.register_frame not in FRAMES:
        raise ValueError(f"register_frame {cfg.register_frame!r}: expected one of {', '.join(FRAMES)}")
    idx = [i for i in range(len(C)) if i not in kept]
    out = {"frame": "mean"}
    if len(idx) < 3 or cfg.register_frame == "mean":
        return C, out
    n = len(idx)
    ratio = drift_ratio(C[idx], centre, pose_prior(cfg))
    limit = 1 - cfg.register_drift_z * np.sqrt((n - 2) / ((n - 1) * (n + 1)))
    out.update(drift_ratio=round(ratio, 3), drift_limit=round(float(limit), 3))
    if cfg.register_frame == "first" or ratio < limit:
        G = np.linalg.inv(C[idx[0]])
        C = C.copy()
        C[idx] = G @ C[idx]
        out.update(frame="first", view=idx[0])
    return C, out


def align_states(start: list[View], end: list[View], cfg, rng: np.random.Generator) -> dict:
    """One world-side correction of all end-state views onto the start state's surfaces: robust
    Gauss-Newton on the pairs from every end view to its nearest start views (moved parts fall outside
    the Tukey scale of the static surfaces' residuals)."""
    a = [registration_view(v, cfg, rng) for v in start]
    b = [registration_view(v, cfg, rng) for v in end]
    if min(sum(len(d.samples) for d in a), sum(len(d.samples) for d in b)) < MIN_POINTS:
        return {"correction": np.eye(4), "rotation_deg": 0.0, "translation_mm": 0.0, "fitness": 0.0,
                "refused": True}
    extent, centre = _extent_of(a + b)
    pa, pb = np.stack([d.c2w for d in a]), np.stack([d.c2w for d in b])
    nbrs = neighbours(pb, centre, min(cfg.register_neighbours, len(a)), others=pa)
    C = np.eye(4)
    floor = cfg.register_max_dist * extent / 4
    gate = cfg.register_max_dist * extent
    prior = pose_prior(cfg) / len(b)  # one correction for all views: the mean of their errors
    fit = 0.0
    for _ in range(cfg.register_rounds):
        S, Q, Nn = [], [], []
        for i, dv in enumerate(b):
            src, src_n = world_samples(dv, C @ dv.c2w)
            for j in nbrs[i]:
                idx, q, n = associate(src, src_n, a[j], pa[j], gate, cfg.register_min_cos)
                S.append(src[idx]), Q.append(q), Nn.append(n)
        s, q, n = np.vstack(S), np.vstack(Q), np.vstack(Nn)
        if len(s) < 100:
            break
        scale = robust_scale(np.sum(n * (s - q), 1), floor)
        H, g, r = normal_equations(s, q, n, centre, scale)
        w = cfg.register_data_weight
        k = w / (scale / 4.685) ** 2
        step = _increment(H * k, g * k, prior, _tangent(C, centre), centre)
        C = step @ C
        fit = float(np.mean(np.abs(r) < scale))
        if correction_size(step, centre)[0] < cfg.register_converged_deg:
            break
    ang, mm = correction_size(C, centre)
    refused = ang > cfg.register_max_deg or mm > cfg.register_max_mm
    return {"correction": np.eye(4) if refused else C, "rotation_deg": ang, "translation_mm": mm,
            "fitness": fit, "refused": bool(refused)}


def register_to_reference(moving: list[DepthView], reference: list[DepthView], cfg) -> tuple[np.ndarray, np.ndarray]:
    """World-side corrections (V,4,4) of the ``moving`` views registering each to the surfaces of
    its nearest ``reference`` views (held fixed), and their sizes (V,2) (deg, mm).

    Each moving view alone: ``register_rounds`` robust point-to-plane Gauss-Newton steps with the
    prior towards its given pose (``pose_sigma_deg`` / ``_mm``: stated exact, nothing moves), the
    gate shrinking from three stated stds of displacement to ``register_max_dist`` x extent. Since
    the references do not move, there is no gauge to keep: the moving views come into the
    references' frame, whatever that frame's own error. A correction beyond the limits is refused.
    """
    V = len(moving)
    C = np.tile(np.eye(4), (V, 1, 1))
    if V == 0 or not reference or sum(len(d.samples) for d in reference) < MIN_POINTS:
        return C, np.zeros((V, 2))
    extent, centre = _extent_of(reference)
    ref_c2w = np.stack([d.c2w for d in reference])
    nbrs = neighbours(np.stack([d.c2w for d in moving]), centre, min(cfg.register_neighbours, len(reference)),
                      others=ref_c2w)
    floor = cfg.register_max_dist * extent / 4
    prior = pose_prior(cfg)
    gate1 = cfg.register_max_dist * extent
    gate0 = max(4 * gate1, stated_displacement(cfg, ref_c2w, centre))
    rounds = max(1, cfg.register_rounds)
    if cfg.register_onto_common:
        # One correction for all moving views first: it keeps their poses relative to each other
        # (set by the registration within their state), and every view's pairs estimate it.
        common = np.eye(4)
        for rnd in range(rounds):
            gate = shrinking_gate(rnd, rounds, gate0, gate1)
            H, g = np.zeros((6, 6)), np.zeros(6)
            for i, dv in enumerate(moving):
                t = (view_terms(dv, common @ dv.c2w, [reference[j] for j in nbrs[i]], ref_c2w[nbrs[i]], gate, floor,
                                centre, cfg) if len(dv.samples) >= 50 else None)
                if t is not None:
                    Hi, gi = t.source_equations()
                    H, g = H + Hi, g + gi
            if not g.any():
                break
            # Every view's prior holds the shared correction, as its data moves it.
            step = _increment(H, g, prior * len(moving), _tangent(common, centre), centre)
            common = step @ common
            if rnd >= rounds // 2 and correction_size(step, centre)[0] < cfg.register_converged_deg:
                break
        ang, mm = correction_size(common, centre)
        if ang <= cfg.register_max_deg and mm <= cfg.register_max_mm:
            C[:] = common
    for i, dv in enumerate(moving):
        if len(dv.samples) < 50 or not cfg.register_onto_views:
            continue
        for rnd in range(rounds):
            gate = shrinking_gate(rnd, rounds, gate0, gate1)
            out = view_step(dv, C[i] @ dv.c2w, [reference[j] for j in nbrs[i]], ref_c2w[nbrs[i]], gate, floor, prior,
                            _tangent(C[i], centre), centre, cfg)
            if out is None:
                break
            step = out[0]
            C[i] = step @ C[i]
            if rnd >= rounds // 2 and correction_size(step, centre)[0] < cfg.register_converged_deg:
                break
        ang, mm = correction_size(C[i], centre)
        if ang > cfg.register_max_deg or mm > cfg.register_max_mm:
            C[i] = np.eye(4)
    return C, np.array([correction_size(c, centre) for c in C])


def corrected(view: View, C: np.ndarray) -> View:
    """The view with its camera moved by the world-side correction ``C`` (4,4)."""
    cam = view.camera
    return View(name=view.name, state=view.state, split=view.split, camera=cam.moved(C),
                rgb=view.rgb, alpha=view.alpha, depth=view.depth, labels=view.labels, path=view.path)


def register_capture(capture: Capture, cfg, seed: int = 0) -> tuple[Capture, PoseRegistration]:
    """The capture with its train views' poses registered (within each state, then end to start).

    Test views are left as given (they are never read while reconstructing). ``cfg``: a
    :class:`recon.config.ReconConfig`; with ``register_views`` off, or poses not stated uncertain
    (``pose_sigma_deg`` / ``_mm`` zero), the capture comes back unchanged.
    """
    report = PoseRegistration()
    if not cfg.registers_views:
        return capture, report
    rng = np.random.default_rng([seed, 29])
    views = {s: dict(capture.views[s]) for s in capture.views}
    for s in STATES:
        C, ang, mm, fit, refused, frame = register_state(capture.train(s), cfg, rng)
        views[s]["train"] = [corrected(v, c) for v, c in zip(capture.train(s), C)]
        report.corrections[s], report.rotation_deg[s], report.translation_mm[s] = C, ang, mm
        report.fitness[s], report.refused[s], report.frames[s] = fit, refused, frame
    if cfg.register_between_states:
        b = align_states(views["start"]["train"], views["end"]["train"], cfg, rng)
        views["end"]["train"] = [corrected(v, b["correction"]) for v in views["end"]["train"]]
        report.corrections["end"] = np.stack([b["correction"] @ c for c in report.corrections["end"]])
        report.between_states = b
    return Capture(views=views, root=capture.root, meta=capture.meta, state_frames=capture.state_frames), report
