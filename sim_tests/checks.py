"""The checks ``twin validate`` runs on each loaded simulator (see :mod:`sim_tests.validate` for the list),
with their thresholds. Each adds one :class:`sim_tests.report.Check` per simulator with its figure."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_tests.report import Check, Report, measured
from sim_tests.simulator import Simulator
from twin.geometry import geodesic_angle
from twin.names import safe_name

# Thresholds, SI units. Pose tolerances are those the exporter is held to (float32 simulators included).
POSE_TOL_M = 1e-5
POSE_TOL_RAD = 1e-4
STRUCT_TOL = 1e-5  # axis components, limits
LIMIT_SLACK = {"revolute": 0.05, "prismatic": 0.005}  # rad, m beyond a limit during the rollout
MAX_SPEED = 5.0  # m/s: small random pushes never make a part of a cabinet move faster
ENERGY_TOL = 0.05  # x the object's energy scale (m g h): passivity, with slack for soft constraints
DRIFT_TOL = 1e-3  # m, bodies off their joints (maximal-coordinate solvers)
PENETRATION_TOL = 0.01  # m: deeper than this between parts at an observed state is an error
DEPTH_MEDIAN_TOL = 0.01  # m, captured depth to posed geometry
DEPTH_P95_TOL = 0.05
MIN_MASS = 1e-4  # kg for a moving body
ROLLOUT_S = 2.0
SWEEP_STEP = {"revolute": math.radians(5.0), "prismatic": 0.01}  # rad, m between samples of a range
MAX_SWEEP_SAMPLES = 25  # per joint; the step grows for longer ranges
# The push: 2 g of acceleration on the joint's effective inertia (a drawer resting on its cabinet
# with friction 1 still gets 1 g) up to a hand's closing speed, for PUSH_S; reaching the far limit
# within PUSH_TOL passes.
PUSH_ACCEL = {"revolute": 20.0, "prismatic": 19.62}  # rad/s^2, m/s^2
PUSH_SPEED = {"revolute": 1.5, "prismatic": 0.5}  # rad/s, m/s
PUSH_S = 4.0  # s: a 1 m slide or a 180-degree swing at PUSH_SPEED, with time to spare
PUSH_TOL = {"revolute": math.radians(3.0), "prismatic": 0.005}  # rad, m short of the limit


@dataclass
class Reference:
    """What the assets should be: the twin (if given) and the states to replay."""

    twin: object | None
    states: dict[str, dict[str, float]]
    size: float  # m, the object's largest extent (bounds prismatic ranges)


def norm(name: str) -> str:
    """A body or joint name as every format spells it."""
    return safe_name(name)


def _movable(joints):
    return [j for j in joints if j.type in ("revolute", "prismatic")]


def check_structure(sim: Simulator, ref: Reference, other: Simulator | None, report: Report) -> None:
    problems = []
    worst = 0.0
    joints = {norm(j.name): j for j in _movable(sim.joints())}
    bodies = {norm(b) for b in sim.bodies()}
    if ref.twin is not None:
        tw = ref.twin
        want_bodies = {norm(p.name) for p in tw.parts}
        if bodies != want_bodies:
            problems.append(f"bodies {sorted(bodies ^ want_bodies)} differ from the twin's parts")
        for tj in tw.movable_joints:
            sj = joints.get(norm(tj.name))
            if sj is None:
                problems.append(f"joint {tj.name} missing")
                continue
            if sj.type != tj.type:
                problems.append(f"{tj.name}: type {sj.type}, twin {tj.type}")
            if (norm(sj.parent), norm(sj.child)) != (norm(tj.parent), norm(tj.child)):
                problems.append(f"{tj.name}: {sj.parent} -> {sj.child}, twin {tj.parent} -> {tj.child}")
            e_axis = float(np.abs(np.asarray(sj.axis) - tj.axis).max())
            e_lim = max(abs(sj.lower - tj.lower), abs(sj.upper - tj.upper))
            worst = max(worst, e_axis, e_lim)
            if e_axis > STRUCT_TOL:
                problems.append(f"{tj.name}: axis {np.round(sj.axis, 4).tolist()} != twin {np.round(tj.axis, 4).tolist()}")
            if e_lim > STRUCT_TOL:
                problems.append(f"{tj.name}: limits [{sj.lower:.4g}, {sj.upper:.4g}] != twin [{tj.lower:.4g}, {tj.upper:.4g}]")
        extra = set(joints) - {norm(j.name) for j in tw.movable_joints}
        if extra:
            problems.append(f"joints not in the twin: {sorted(extra)}")
    if other is not None:
        oj = {norm(j.name): j for j in _movable(other.joints())}
        if set(oj) != set(joints):
            problems.append(f"joints differ from {other.name}: {sorted(set(oj) ^ set(joints))}")
        for n in set(oj) & set(joints):
            a, b = joints[n], oj[n]
            e = max(float(np.abs(np.asarray(a.axis) - b.axis).max()), abs(a.lower - b.lower), abs(a.upper - b.upper))
            worst = max(worst, e)
            if a.type != b.type or e > STRUCT_TOL or (norm(a.parent), norm(a.child)) != (norm(b.parent), norm(b.child)):
                problems.append(f"{n}: disagrees with {other.name}")
    against = "the twin" if ref.twin is not None else (other.name if other else "itself")
    report.add(Check("structure", sim.name, "fail" if problems else "pass", worst, STRUCT_TOL, "max |diff|",
                     "; ".join(problems)[:400] if problems else f"{len(bodies)} bodies, {len(joints)} joints match {against}"))


def check_ranges(sim: Simulator, ref: Reference, report: Report) -> None:
    problems = []
    worst = 0.0
    for j in _movable(sim.joints()):
        span = j.upper - j.lower
        if not (math.isfinite(j.lower) and math.isfinite(j.upper)) or span <= 0:
            problems.append(f"{j.name}: range [{j.lower:.4g}, {j.upper:.4g}] (need lower < upper, finite)")
            continue
        cap = 2 * math.pi if j.type == "revolute" else ref.size
        if span > cap + 1e-6:
            problems.append(f"{j.name}: range {span:.4g} {'rad' if j.type == 'revolute' else 'm'} is more than "
                            f"{cap:.3g} ({'2 pi' if j.type == 'revolute' else 'the object size'})")
        for s, cfg in ref.states.items():
            q = cfg.get(j.name, cfg.get(norm(j.name)))
            if q is None:
                continue
            out = max(j.lower - q, q - j.upper, 0.0)
            worst = max(worst, out)
            if out > 1e-9:
                problems.append(f"{j.name}: state {s} = {q:.4g} outside [{j.lower:.4g}, {j.upper:.4g}]")
    report.add(Check("joint_ranges", sim.name, "fail" if problems else "pass", worst, 0.0, "beyond range",
                     "; ".join(problems)[:400] if problems else "ranges ordered, sane, states inside"))


def _expected_poses(ref: Reference, cfg: dict[str, float], link_origins: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    parts = ref.twin.part_poses(cfg)
    out = {}
    for name, T in parts.items():
        L = np.eye(4)
        L[:3, 3] = link_origins[norm(name)]
        out[norm(name)] = T @ L
    return out


def check_replay(sim: Simulator, ref: Reference, other: Simulator | None, link_origins, report: Report) -> None:
    if not ref.states:
        report.add(Check("replay", sim.name, "skip", detail="no observed states (no --twin, no manifest, no keyframes)"))
        return
    worst_p, worst_r, where = 0.0, 0.0, ""
    for s, cfg in ref.states.items():
        got = {norm(k): v for k, v in sim.link_poses(cfg).items()}
        if ref.twin is not None:
            origins = link_origins or {k: v[:3, 3] for k, v in
                                       {norm(a): b for a, b in sim.link_poses({}).items()}.items()}
            want = _expected_poses(ref, {j.name: cfg.get(j.name, 0.0) for j in ref.twin.joints}, origins)
        elif other is not None:
            want = {norm(k): v for k, v in other.link_poses(cfg).items()}
        else:
            report.add(Check("replay", sim.name, "skip", detail="nothing to compare with (give --twin)"))
            return
        for b, W in want.items():
            G = got.get(b)
            if G is None:
                worst_p, where = math.inf, f"{b} missing"
                continue
            ep, er = float(np.linalg.norm(G[:3, 3] - W[:3, 3])), geodesic_angle(G[:3, :3], W[:3, :3])
            if ep > worst_p or er > worst_r:
                where = f"{b} at {s}"
            worst_p, worst_r = max(worst_p, ep), max(worst_r, er)
    against = "the twin" if ref.twin is not None else other.name
    report.add(measured("replay", sim.name, worst_p, POSE_TOL_M, "m", f"link frames vs {against} at "
                        f"{', '.join(ref.states)}; worst {where}"))
    report.add(measured("replay_rotation", sim.name, worst_r, POSE_TOL_RAD, "rad", f"vs {against}"))


def check_geometry(sim: Simulator, ref: Reference, report: Report) -> None:
    """Visual geometry where the twin's part meshes are, at each observed state (catches misplaced meshes)."""
    if ref.twin is None or not ref.states:
        return
    worst, where = 0.0, ""
    for s, cfg in ref.states.items():
        pts = sim.visual_points(cfg)
        if pts is None:
            return
        pts = {norm(k): v for k, v in pts.items()}
        posed = ref.twin.posed_meshes({j.name: cfg.get(j.name, 0.0) for j in ref.twin.joints})
        for name, mesh in posed.items():
            got = pts.get(norm(name))
            if got is None:
                worst, where = math.inf, f"{name}: no visual geometry"
                continue
            e = float(np.linalg.norm(got.mean(0) - np.asarray(mesh.vertices).mean(0)))
            e = max(e, float(np.abs(got.min(0) - mesh.bounds[0]).max()), float(np.abs(got.max(0) - mesh.bounds[1]).max()))
            if e > worst:
                worst, where = e, f"{name} at {s}"
    report.add(measured("geometry", sim.name, worst, POSE_TOL_M, "m",
                        f"visual mesh centroid and bounds vs the twin's posed meshes; worst {where}"))


def check_depth(sim, capture, report: Report) -> None:
    """Posed visual geometry against the captured depth (back-projected points to surface)."""
    from twin.deps import open3d

    o3d = open3d()
    for state in ("start", "end"):
        cfg = capture["states"].get(state)
        if cfg is None:
            continue
        meshes = sim.visual_meshes(cfg)
        scene = o3d.t.geometry.RaycastingScene()
        for m in meshes:
            scene.add_triangles(o3d.core.Tensor(np.asarray(m.vertices, np.float32)),
                                o3d.core.Tensor(np.asarray(m.faces, np.uint32)))
        pts = capture["points"][state]
        d = scene.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
        med, p95 = float(np.median(d)), float(np.percentile(d, 95))
        report.add(measured("depth_median", sim.name, med, DEPTH_MEDIAN_TOL, "m",
                            f"{state}: {len(pts)} captured depth points to the posed visual meshes"))
        report.add(measured("depth_p95", sim.name, p95, DEPTH_P95_TOL, "m", f"{state}: 95th percentile"))


def check_stability(sim: Simulator, ref: Reference, seed: int, report: Report) -> None:
    joints = _movable(sim.joints())
    start = dict(ref.states.get("start", {})) or {j.name: 0.5 * (j.lower + j.upper) for j in joints
                                                  if math.isfinite(j.lower) and math.isfinite(j.upper)}
    try:
        r = sim.rollout(start, ROLLOUT_S, seed)
    except Exception as exc:  # noqa: BLE001 - a simulator that cannot step the asset fails the check
        report.add(Check("stability:nan", sim.name, "fail", detail=f"rollout raised: {exc}"[:300]))
        return
    if r is None:
        return
    report.add(Check("stability:nan", sim.name, "pass" if r.finite else "fail", detail=f"{ROLLOUT_S:g} s passive "
                     f"rollout with random joint pushes ({r.seconds:.2f} s wall)" if r.finite else "NaN/inf in the state"))
    if r.warnings or sim.name.startswith("mujoco"):
        n = float(sum(r.warnings.values()))
        report.add(Check("stability:warnings", sim.name, "fail" if n else "pass", n, 0.0, "warnings",
                         ", ".join(f"{k} x{v}" for k, v in r.warnings.items()) or "no simulator warnings"))
    jt = {j.name: j.type for j in joints}
    slack = LIMIT_SLACK.get(jt.get(r.limit_violation[1], "revolute"), LIMIT_SLACK["revolute"])
    report.add(measured("stability:limits", sim.name, r.limit_violation[0], slack,
                        "m" if jt.get(r.limit_violation[1]) == "prismatic" else "rad",
                        f"worst beyond a limit: {r.limit_violation[1] or 'none'}"))
    report.add(measured("stability:speed", sim.name, r.max_speed, MAX_SPEED, "m/s", "fastest body"))
    if sim.name.startswith(("mujoco", "pybullet")):
        report.add(measured("stability:energy", sim.name, r.energy_gain / r.energy_scale, ENERGY_TOL, "x m g h",
                            f"energy rise beyond the work put in ({r.energy_gain:.3g} J; scale {r.energy_scale:.3g} J)"))
    if sim.name.startswith("newton"):
        report.add(measured("stability:drift", sim.name, r.drift, DRIFT_TOL, "m", "bodies off their joints"))


def check_contacts(sim: Simulator, ref: Reference, report: Report) -> None:
    """Deepest overlap between parts that collide in simulation, at the observed states.

    Pairs the simulator does not collide (MJCF exclusions and MuJoCo's parent filter, PyBullet's
    parent rule) are reported in the detail but not held against the threshold.
    """
    states = ref.states or {"zero": {}}
    worst, where, worst_j, where_j = 0.0, "", 0.0, ""
    for s, cfg in states.items():
        res = sim.penetration(cfg)
        if res is None:
            return
        for pair, depth in res.items():
            if not sim.collides(*pair):
                if depth > worst_j:
                    worst_j, where_j = depth, f"{pair[0]} / {pair[1]} at {s}"
            elif depth > worst:
                worst, where = depth, f"{pair[0]} / {pair[1]} at {s}"
    detail = f"deepest overlap between colliding parts: {where}" if where else "no overlap between colliding parts"
    if where_j:
        detail += f"; parts this simulator does not collide overlap up to {worst_j * 1000:.1f} mm ({where_j})"
    report.add(measured("contacts", sim.name, worst, PENETRATION_TOL, "m", detail))


def _subtree(joints, body: str) -> set[str]:
    """``body`` and every body below it, from (parent, child) of ``joints``."""
    out, todo = set(), [body]
    while todo:
        b = todo.pop()
        out.add(b)
        todo += [j.child for j in joints if j.parent == b and j.child not in out]
    return out


def _sweep_values(j) -> np.ndarray:
    """(n,) joint values from ``j.lower`` to ``j.upper``, both included."""
    n = int(min(MAX_SWEEP_SAMPLES, max(2, math.ceil((j.upper - j.lower) / SWEEP_STEP[j.type]) + 1)))
    return np.linspace(j.lower, j.upper, n)


def _bounded(joints):
    return [j for j in _movable(joints) if math.isfinite(j.lower) and math.isfinite(j.upper) and j.upper > j.lower]


def check_sweep(sim: Simulator, report: Report, only: set[str] | None = None) -> None:
    """Deepest overlap between colliding parts while each joint (of ``only``, when given) runs through its range."""
    joints = sim.joints()
    worst, where, samples = 0.0, "", 0
    for j in _bounded(joints):
        if only is not None and j.name not in only:
            continue
        moving = _subtree(joints, j.child)
        for q in _sweep_values(j):
            res = sim.contact_depths({j.name: float(q)}, moving)
            if res is None:
                return
            samples += 1
            for pair, depth in res.items():
                if depth > worst:
                    unit = "deg" if j.type == "revolute" else "m"
                    val = math.degrees(q) if j.type == "revolute" else q
                    worst, where = depth, f"{pair[0]} / {pair[1]} with {j.name} at {val:.3g} {unit}"
    if not samples:
        return
    report.add(measured("sweep", sim.name, worst, PENETRATION_TOL, "m",
                        f"deepest overlap over {samples} poses along the joint ranges: {where}" if where
                        else f"no overlap between colliding parts over {samples} poses along the joint ranges"))


def report_collision_pieces(sim: Simulator, report: Report) -> None:
    counts = sim.collision_pieces()
    if counts:
        worst = max(counts, key=counts.get)
        report.add(Check("collision_pieces", sim.name, "pass", float(counts[worst]), None, "pieces",
                         f"most on {worst}; " + ", ".join(f"{b} {n}" for b, n in counts.items())))


def check_push(sim: Simulator, report: Report, only: set[str] | None = None) -> None:
    """Each bounded joint (of ``only``, when given) pushed from its upper limit to its lower one (a drawer
    closed, a door swung through its whole range); the worst shortfall, per joint type."""
    worst: dict[str, tuple[float, str]] = {}
    for j in _bounded(sim.joints()):
        if only is not None and j.name not in only:
            continue
        short = sim.push({j.name: j.upper}, j.name, j.lower, PUSH_ACCEL[j.type], PUSH_SPEED[j.type], PUSH_S)
        if short is None:
            return
        if short >= worst.get(j.type, (-1.0, ""))[0]:
            worst[j.type] = (short, f"{j.name} to its lower limit")
    for kind, (short, what) in sorted(worst.items()):
        unit = "rad" if kind == "revolute" else "m"
        report.add(measured(f"push:{kind}", sim.name, short, PUSH_TOL[kind], unit,
                            f"worst: {what} falls short by {short:.3g} {unit} after a {PUSH_S:g} s push"
                            if short > PUSH_TOL[kind] else f"every {kind} joint reaches its lower limit (worst {what})"))


def check_mass(sim: Simulator, report: Report) -> None:
    props = sim.mass_properties()
    if props is None:
        return
    joints = sim.joints()
    moving = {j.child for j in _movable(joints)}
    problems, lightest = [], math.inf
    for b, (m, I) in props.items():
        I = np.sort(np.asarray(I, float))
        if b in moving:
            lightest = min(lightest, m)
            if not (m >= MIN_MASS):
                problems.append(f"{b}: mass {m:.3g} kg")
        if b in moving or m > 0:
            if not np.all(np.isfinite(I)) or I[0] <= 0:
                problems.append(f"{b}: inertia {I} not positive")
            elif I[0] + I[1] < I[2] * (1 - 1e-6):
                problems.append(f"{b}: inertia {I} violates A + B >= C")
    report.add(Check("mass", sim.name, "fail" if problems else "pass", None if lightest == math.inf else lightest,
                     MIN_MASS, "kg (lightest moving)", "; ".join(problems)[:400] or "masses positive, inertias valid"))
