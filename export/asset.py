"""The format-neutral asset every writer (URDF, MJCF, USD) serialises, built once from a twin.

Link frames: every link frame keeps the world's orientation at the canonical configuration (all
joints 0). The root link's frame is the world origin, so the asset sits in the twin's (the
capture's) world frame. A revolute child's frame sits on its joint axis, at the point of the axis
closest to the part's centre; a prismatic child's frame at the centre of its part's bounding box.
Meshes and collision pieces are stored in their link's frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
import trimesh

from export.collision import Decomposition, carve_pieces, decompose_all
from twin.texture import Atlas, has_vertex_colors, vertex_color_atlas
from export.mass import MassProperties, check, from_pieces, from_surface, regularised
from export.options import ExportOptions, JointDynamics, resolve_dynamics
from twin.errors import InputError
from twin.meshes import repaired
from twin.model import Twin


@dataclass
class LinkSpec:
    """One link: geometry and mass in its own frame.

    Attributes:
        origin: (3,) the link frame's origin in the world at the canonical configuration (m).
        visual: the part's visual mesh in the link frame (vertex colours kept where present).
        color: (3,) RGB in [0, 1] for formats that take one colour.
        texture: the visual mesh's texture: the twin's own, else its vertex colours baked (None: neither).
        collision: convex pieces in the link frame.
        inertial: mass properties in the link frame.
    """

    name: str
    origin: np.ndarray
    visual: trimesh.Trimesh
    color: tuple[float, float, float]
    collision: list[trimesh.Trimesh]
    inertial: MassProperties
    decomposition: Decomposition
    texture: Atlas | None = None


@dataclass
class JointSpec:
    """One joint in parent-link terms.

    Attributes:
        xyz: (3,) child frame origin in the parent frame at the canonical configuration (m).
        axis: (3,) unit axis in the parent (= child, = world at canonical) orientation.
        lower, upper: limits (rad or m).
    """

    name: str
    type: str
    parent: str
    child: str
    xyz: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    dynamics: JointDynamics


@dataclass
class Asset:
    """Links in tree order (root first), joints in the same order, and the observed states."""

    name: str
    links: list[LinkSpec]
    joints: list[JointSpec]
    states: dict[str, dict[str, float]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)  # s per export step (decompose, carve, mass, writers)

    def link(self, name: str) -> LinkSpec:
        return next(lk for lk in self.links if lk.name == name)

    @property
    def root(self) -> LinkSpec:
        return self.links[0]

    def world_link_poses(self, config: dict[str, float]) -> dict[str, np.ndarray]:
        """(4,4) world pose of every link frame at joint values ``config`` (missing: 0)."""
        from twin.geometry import joint_motion

        poses = {self.root.name: np.eye(4)}
        poses[self.root.name][:3, 3] = self.root.origin
        for j in self.joints:
            T = poses[j.parent].copy()
            T[:3, 3] = T[:3, :3] @ j.xyz + T[:3, 3]
            # Joint motion about the child frame's origin along the (parent-frame) axis.
            M = joint_motion(j.type, np.zeros(3), j.axis, float(config.get(j.name, 0.0)))
            poses[j.child] = T @ M
        return poses


def link_origins(twin: Twin) -> dict[str, np.ndarray]:
    """World position (3,) of every link frame at the canonical configuration (see module doc)."""
    origins = {twin.root.name: np.zeros(3)}
    for j in twin.joints:
        bounds = twin.mesh(j.child).bounds
        centre = bounds.mean(axis=0)
        if j.type == "revolute":
            d = j.axis / np.linalg.norm(j.axis)
            origins[j.child] = j.origin + np.dot(centre - j.origin, d) * d
        else:
            origins[j.child] = centre
    return origins


SIBLING_CLEARANCE = 0.005  # m left between two parts that are not parent and child
# m left between a part and its parent: the joint holds the child, so contact between the two is
# only friction, and faces that touch exactly (a drawer on its carved shelf) jam it in MuJoCo.
PARENT_CLEARANCE = 0.002
# A revolute sweep is cut as the hulls of poses this far apart: the chord hull lies within
# r (1 - cos(step / 2)) of the arc, 0.4 % of the radius (2 mm on a 60 cm door).
SWEEP_STEP_REVOLUTE = np.radians(10.0)
MAX_SWEEP_SEGMENTS = 18  # per revolute joint (180 degrees at the step; longer ranges get longer steps)


def carving_poses(twin: Twin) -> list[list[dict[str, float]]]:
    """Groups of joint configurations whose hull each part's pieces must leave free: rest and each
    observed state (one configuration each), and each movable joint's whole range (the others at
    rest) as segments of consecutive positions.

    A convex piece's hull at the two ends of a prismatic range is exactly what it sweeps, so a
    drawer is one segment. Sampled positions alone leave what a thin wall passes between two
    samples uncut: a drawer's back, 1.5 cm thick, ran into the cabinet hulls 1 cm out of its closed
    position. Real models' hinges are approximate (a PartNet-Mobility door's edge sweeps 2 cm
    through its cabinet's side panel on the way to 90 degrees); free only at rest, such a door is
    jammed by the first push in a simulator that collides it with its parent (MuJoCo loading a
    URDF does).
    """
    zero = twin.zero_config()
    groups = [[zero]] + [[twin.state_config(s)] for s in twin.observed_states
                         if any(s in j.states for j in twin.movable_joints)]
    for j in twin.movable_joints:
        if j.type == "prismatic":
            qs = [j.lower, j.upper]
        else:
            n = int(min(MAX_SWEEP_SEGMENTS, max(1, np.ceil((j.upper - j.lower) / SWEEP_STEP_REVOLUTE))))
            qs = np.linspace(j.lower, j.upper, n + 1)
        groups += [[{**zero, j.name: float(a)}, {**zero, j.name: float(b)}] for a, b in zip(qs[:-1], qs[1:])]
    return groups


def _carve_overlaps(twin: Twin, decomp: dict[str, Decomposition], origins: dict[str, np.ndarray],
                    cache_dir=None) -> list[str]:
    """Cut convex pieces where they overlap another part's pieces, at rest and at the observed states.

    A per-part decomposition fills concavities a little: the hulls of a cabinet fill part of the
    cavity its drawer slides in, and a reconstruction's neighbouring doors can bleed into each other.
    Simulators that collide such pairs (MuJoCo loading a URDF collides parts on the fixed base with
    it; PyBullet with self-collision collides siblings) would start with parts jammed together. A
    parent is cut by its child; of two other parts, the larger is cut by the smaller. The cuts are
    made with each piece's hull over every group of :func:`carving_poses`. The result is cached in
    ``cache_dir`` (:mod:`export.carve_cache`).
    """
    import itertools

    from export import carve_cache
    from export.collision import MAX_CUTTER_PLANES, hull_mesh

    notes = []
    groups = [[{n: T @ _translation(origins[n]) for n, T in twin.part_poses(cfg).items()} for cfg in g]
              for g in carving_poses(twin)]
    parent_of = {j.child: j.parent for j in twin.joints}
    names = [p.name for p in twin.parts]
    key = carve_cache.carve_key({n: decomp[n].hulls for n in names}, parent_of,
                                [[F[n] for n in names] for frames in groups for F in frames],
                                {"sibling": SIBLING_CLEARANCE, "parent": PARENT_CLEARANCE, "planes": MAX_CUTTER_PLANES})
    entry = carve_cache.path_for(cache_dir, key)
    hit = carve_cache.load(entry)
    if hit is not None:
        for n, pieces in hit[0].items():
            decomp[n].hulls = pieces
        return hit[1]
    for a, b in itertools.combinations(names, 2):
        if parent_of.get(b) == a:
            target, tool = a, b
        elif parent_of.get(a) == b:
            target, tool = b, a
        else:
            target, tool = (a, b) if decomp[a].volume >= decomp[b].volume else (b, a)
        cutters, seen = [], set()
        for frames in groups:
            # tool link frame -> target link frame at each configuration of the group
            Ts = [np.linalg.inv(F[target]) @ F[tool] for F in frames]
            key = tuple(sorted({tuple(np.round(T[:3], 9).ravel()) for T in Ts}))
            if key in seen:  # a group that moves neither part relative to the other cuts nothing new
                continue
            seen.add(key)
            for piece in decomp[tool].hulls:
                if len(key) == 1:
                    c = piece.copy()
                    c.apply_transform(Ts[0])
                else:
                    c = hull_mesh(np.vstack([piece.vertices @ T[:3, :3].T + T[:3, 3] for T in Ts]))
                cutters.append(c)
        before = decomp[target].volume
        sibling = parent_of.get(a) != b and parent_of.get(b) != a
        pieces, n = carve_pieces(decomp[target].hulls, cutters, clearance=SIBLING_CLEARANCE if sibling else PARENT_CLEARANCE)
        if n and pieces:
            decomp[target].hulls = pieces
            notes.append(f"part {target!r}: carved {n} collision overlaps with {tool!r} "
                         f"({(before - decomp[target].volume) * 1e6:.0f} cm^3 removed)")
    carve_cache.store(entry, {n: decomp[n].hulls for n in names}, notes)
    return notes


def _subtree(twin: Twin, part: str) -> list[str]:
    out, todo = [], [part]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += [j.child for j in twin.joints if j.parent == p]
    return out


def _joint_load(twin: Twin, joint, axis: np.ndarray, links: dict[str, "LinkSpec"]) -> tuple[float, float, float]:
    """What a joint moves: effective inertia at rest, largest gravity load, and weight x lever.

    Revolute: kg m^2 about the axis; the gravity torque about the axis (N m), largest over rest and
    the observed states; m g times the centre-of-mass distance to the axis (N m).
    Prismatic: the moving mass (kg); the weight's component along the axis (N); the weight (N).
    """
    g = np.array([0.0, 0.0, -9.81])
    names = _subtree(twin, joint.child)
    inertia, lever = 0.0, 0.0
    for name in names:
        lk = links[name]
        m, com = lk.inertial.mass, lk.origin + lk.inertial.com  # link frames are world-aligned at rest
        if joint.type == "prismatic":
            inertia += m
            lever += m * 9.81
        else:
            r = float(np.linalg.norm(np.cross(com - joint.origin, axis)))
            inertia += float(axis @ lk.inertial.inertia @ axis) + m * r * r
            lever += m * 9.81 * r
    configs = [twin.zero_config()] + [twin.state_config(s) for s in twin.observed_states
                                      if s in joint.states]
    load = 0.0
    for cfg in configs:
        poses = twin.part_poses(cfg)
        # The joint axis moves with the joint's parent.
        Rp, tp = poses[joint.parent][:3, :3], poses[joint.parent][:3, 3]
        a, o = Rp @ axis, Rp @ joint.origin + tp
        total = 0.0
        for name in names:
            lk = links[name]
            com = poses[name][:3, :3] @ (lk.origin + lk.inertial.com) + poses[name][:3, 3]
            f = lk.inertial.mass * g
            total += float(np.cross(com - o, f) @ a) if joint.type == "revolute" else float(f @ a)
        load = max(load, abs(total))
    return inertia, load, lever


def _translation(t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    return T


def _inertials(twin: Twin, meshes: dict[str, trimesh.Trimesh], decomp: dict[str, Decomposition],
               opts: ExportOptions) -> dict[str, MassProperties]:
    """Each part's mass properties: its surface as walls (``mass_model`` shell) or its collision pieces as
    solids, at its density; then the masses given per part and the total mass applied."""
    densities = {p.name: opts.part_density.get(p.name, p.density or opts.density) for p in twin.parts}
    inertials = {}
    for p in twin.parts:
        if opts.mass_model == "shell":
            mp = from_surface(repaired(meshes[p.name]), densities[p.name], opts.wall_thickness, opts.max_wall)
        else:
            mp = from_pieces(decomp[p.name].hulls, densities[p.name])
        target = opts.part_mass.get(p.name, p.mass)
        if target is not None:
            mp = mp.scaled(target / mp.mass)
        inertials[p.name] = mp
    if opts.total_mass is not None:
        fixed = sum(inertials[n].mass for n in inertials if n in opts.part_mass or twin.part(n).mass is not None)
        free = sum(inertials[n].mass for n in inertials) - fixed
        if opts.total_mass <= fixed or free <= 0:
            raise InputError(None, f"total mass {opts.total_mass:g} kg is not more than the parts given a mass "
                                   f"({fixed:g} kg)", "--total-mass")
        factor = (opts.total_mass - fixed) / free
        for n in inertials:
            if not (n in opts.part_mass or twin.part(n).mass is not None):
                inertials[n] = inertials[n].scaled(factor)
    return inertials


def build_asset(twin: Twin, opts: ExportOptions | None = None,
                progress: Callable[[str, Decomposition], None] | None = None) -> Asset:
    """Decompose, weigh and arrange every part of ``twin`` for the writers."""
    opts = opts or ExportOptions()
    twin.validate(twin.root_dir)
    for option, named, known in (("part_density", opts.part_density, [p.name for p in twin.parts]),
                                 ("part_mass", opts.part_mass, [p.name for p in twin.parts]),
                                 ("joint_dynamics", opts.joint_dynamics, [j.name for j in twin.joints])):
        unknown = sorted(set(named) - set(known))
        if unknown:
            raise InputError(None, f"names {unknown} that the twin does not have; it has {known}", option)
    origins = link_origins(twin)
    meshes = {}
    for p in twin.parts:
        m = twin.mesh(p)
        if not np.all(np.isfinite(m.vertices)):
            raise InputError(twin.root_dir, f"mesh of part {p.name!r} has non-finite vertices", f"parts[{p.name}].mesh")
        local = m.copy()
        local.apply_translation(-origins[p.name])
        meshes[p.name] = local
    copts = opts.collision
    if (twin.provenance or {}).get("source") == "twin reconstruct" and not copts.scanned:
        copts = replace(copts, scanned=True)
    t0 = time.perf_counter()
    decomp = decompose_all(meshes, copts, progress)
    timings = {"decompose": time.perf_counter() - t0}
    notes = []
    if opts.carve_overlaps:
        t0 = time.perf_counter()
        notes += _carve_overlaps(twin, decomp, origins, copts.cache_dir)
        timings["carve"] = time.perf_counter() - t0
    t_mass = time.perf_counter()
    inertials = _inertials(twin, meshes, decomp, opts)
    timings["mass"] = time.perf_counter() - t_mass
    t_tex = time.perf_counter()
    visuals = {}
    for p in twin.parts:
        v = twin.visual_mesh(p).copy()
        v.apply_translation(-origins[p.name])
        visuals[p.name] = v
    links = []
    order = [twin.root.name] + [j.child for j in twin.joints_in_tree_order()]
    for name in order:
        p = twin.part(name)
        mp = regularised(inertials[name], opts.min_inertia)
        check(mp, name, opts.min_mass, opts.min_inertia)
        d = decomp[name]
        if d.method == "hull-fallback":
            notes.append(f"part {name!r}: {d.note}; used its convex hull instead")
        visual = visuals[name]
        texture = None
        if opts.textures:  # the twin's own texture, else its varying vertex colours baked
            texture = twin.visual_atlas(p) or (vertex_color_atlas(visual) if has_vertex_colors(visual) else None)
        links.append(LinkSpec(name=name, origin=origins[name], visual=visual, color=p.color,
                              collision=d.hulls, inertial=mp, decomposition=d, texture=texture))
    timings["texture"] = time.perf_counter() - t_tex
    joints = []
    by_name = {lk.name: lk for lk in links}
    for j in twin.joints_in_tree_order():
        axis = j.axis / np.linalg.norm(j.axis)
        dyn = opts.dynamics(j.name, j.type)
        if j.type != "fixed":
            inertia, load, lever = _joint_load(twin, j, axis, by_name)
            dyn = resolve_dynamics(dyn, j.type, inertia, load, lever)
        joints.append(JointSpec(name=j.name, type=j.type, parent=j.parent, child=j.child,
                                xyz=origins[j.child] - origins[j.parent], axis=axis,
                                lower=j.lower, upper=j.upper, dynamics=dyn))
    states = {s: {j.name: float(j.states[s]) for j in twin.joints if s in j.states} for s in twin.observed_states}
    return Asset(name=twin.name, links=links, joints=joints, states=states, notes=notes, timings=timings)
