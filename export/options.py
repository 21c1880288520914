"""Every number the exporter uses, in one place, with its unit and why it has that default."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

DEFAULT_DENSITY = 600.0  # kg/m^3: solid wood / MDF, what most furniture and appliance shells are close to


def default_cache_dir() -> Path:
    return Path(os.environ.get("TWIN_CACHE_DIR", Path.home() / ".cache" / "twin")) / "collision"


@dataclass
class CollisionOptions:
    """Per-part convex decomposition.

    Attributes:
        method: ``coacd`` (CoACD per part, the default), ``hull`` (one convex hull per part:
            fast, coarse, for previews), or ``mesh`` (the part's own, non-convex mesh: only for
            source assets such as the URDF ``twin synth`` writes, never for simulation exports).
        threshold: CoACD concavity threshold (smaller: more, tighter hulls).
        max_convex_hull: CoACD's cap on hulls per part (-1: no cap).
        preprocess: CoACD manifold pre-processing: ``auto`` uses ``off`` for closed volumes (exact
            volumes, no fattened walls) and ``on`` for open surfaces.
        resolution, mcts_iterations, mcts_nodes, mcts_max_depth: CoACD search settings.
        scan_search: settings that replace the ones above for open surfaces (a fused scan, as
            ``twin reconstruct`` writes): CoACD's manifold pre-processing turns such a mesh into a
            thin closed shell that the default search cuts into 40-50 hulls in about two minutes
            per part; this coarser search gives 15-20 hulls in about 15 s (measured on a
            reconstructed 3-part storage unit's door, 5,000 faces). ``{}`` keeps the settings above.
        scanned: the meshes are fused scans, closed or not (``twin reconstruct`` writes closed thin
            shells around the observed surface): use ``scan_search`` for every part. The default
            search cut a reconstructed 5-part storage unit's shells into 1,017 pieces in 436 s.
            ``build_asset`` sets it for twins whose provenance says ``twin reconstruct``.
        timeout_s: a part whose decomposition runs longer falls back to its convex hull (reported).
        max_input_faces: larger part meshes (a fused scan) are quadric-decimated before CoACD.
        jobs: parts decomposed at once (None: one per CPU core).
        cache_dir: decompositions cached by mesh content and settings (None: no cache).
    """

    method: Literal["coacd", "hull", "mesh"] = "coacd"
    threshold: float = 0.05
    max_convex_hull: int = -1
    preprocess: Literal["auto", "on", "off"] = "auto"
    resolution: int = 2000
    mcts_iterations: int = 150
    mcts_nodes: int = 20
    mcts_max_depth: int = 3
    seed: int = 0
    timeout_s: float = 300.0
    scanned: bool = False
    scan_search: dict = field(default_factory=lambda: {"threshold": 0.1, "preprocess_resolution": 30,
                                                        "resolution": 1000, "mcts_iterations": 40, "mcts_nodes": 10})
    max_input_faces: int = 5000  # parts are decimated to this before decomposition (CoACD time grows with it)
    jobs: int | None = None
    cache_dir: Path | None = field(default_factory=default_cache_dir)

    @classmethod
    def fast(cls, **kw) -> "CollisionOptions":
        """Coarser CoACD search (about 4x faster) for tests and previews."""
        return cls(**{"threshold": 0.1, "resolution": 800, "mcts_iterations": 30, "mcts_nodes": 8,
                      "mcts_max_depth": 2, **kw})

    def coacd_kwargs(self, closed: bool) -> dict:
        mode = self.preprocess if self.preprocess != "auto" else ("off" if closed else "on")
        kw = {"threshold": self.threshold, "max_convex_hull": self.max_convex_hull, "preprocess_mode": mode,
              "resolution": self.resolution, "mcts_iterations": self.mcts_iterations,
              "mcts_nodes": self.mcts_nodes, "mcts_max_depth": self.mcts_max_depth, "seed": self.seed}
        return kw if closed and not self.scanned else {**kw, **self.scan_search}


@dataclass
class JointDynamics:
    """Joint actuation limits and passive dynamics (SI: N or N m, m/s or rad/s, N s/m or N m s/rad, kg or kg m^2).

    A field left ``None`` is derived per joint from the moving part's effective inertia ``I``
    (kg m^2 about a revolute axis, kg along a prismatic one) and its gravity load, so a 10 g
    scissor blade and a 60 kg door behave alike (see :func:`resolve_dynamics`). Explicit numbers
    always win.
    """

    effort: float | None = None
    velocity: float | None = None
    damping: float | None = None
    friction: float | None = None
    armature: float | None = None


# Derivation of the defaults (see resolve_dynamics).
DAMPING_TIMECONST = 0.5  # s: a pushed part coasts for about this long (damping = I / tau)
ARMATURE_FRACTION = 0.1  # armature = this x I: numerical headroom without changing the motion much
# Coulomb friction = this x the largest gravity load at rest and at the observed states: the object
# was captured standing still in both states, so its joints hold their load there.
FRICTION_HOLD = 1.2
FRICTION_MIN_FRACTION = 0.02  # ... and at least this x the part's weight times its lever (no drift)
EFFORT_FACTOR = 3.0  # actuator limit = this x (gravity load + friction), so a controller can move the part
MIN_EFFORT = {"revolute": 5.0, "prismatic": 20.0}
DEFAULT_VELOCITY = {"revolute": 2.0, "prismatic": 0.5}


def resolve_dynamics(given: JointDynamics, kind: str, inertia: float, gravity_load: float,
                     weight_lever: float) -> JointDynamics:
    """Fill the ``None`` fields of ``given`` for a joint of ``kind``.

    Args:
        inertia: effective inertia, kg m^2 about a revolute axis or kg (the moving mass) along a
            prismatic one.
        gravity_load: largest gravity torque (N m) or force (N) along the joint, at rest and at the
            observed states (0 for a door on a vertical hinge or a level drawer).
        weight_lever: the moving weight times its centre-of-mass distance to the axis (N m), or the
            weight (N), whatever the joint's orientation: a scale for the minimum friction.
    """
    friction = max(FRICTION_HOLD * gravity_load, FRICTION_MIN_FRACTION * weight_lever)
    if given.friction is not None:
        friction = given.friction
    return JointDynamics(
        effort=given.effort if given.effort is not None else max(MIN_EFFORT[kind], EFFORT_FACTOR * (gravity_load + friction)),
        velocity=given.velocity if given.velocity is not None else DEFAULT_VELOCITY[kind],
        damping=given.damping if given.damping is not None else inertia / DAMPING_TIMECONST,
        friction=friction,
        armature=given.armature if given.armature is not None else ARMATURE_FRACTION * inertia,
    )


@dataclass
class ExportOptions:
    """What every writer needs besides the twin.

    Attributes:
        density: kg/m^3 for parts without their own density or mass.
        total_mass: if given (kg), densities are scaled so the whole object weighs this much.
        part_density, part_mass: per-part overrides by part name (the twin's own fields come next).
        revolute, prismatic: joint dynamics for every joint of that type (``None`` fields are
            derived from each part's inertia); ``joint_dynamics`` overrides by joint name.
        min_inertia: kg m^2 floor for principal moments of inertia (tiny pieces otherwise make
            simulators stiff or unstable).
        min_mass: kg floor for a moving part's mass.
        mass_model: ``shell`` (default): mass and inertia from the part's surface taken as walls
            (:func:`export.mass.from_surface`: two parallel sides closer than ``max_wall`` are one
            wall of their spacing; any other surface is a wall of ``wall_thickness``; a closed piece
            is never heavier than its solid), so a hollow cabinet weighs what its boards weigh.
            ``collision``: the volume of the convex collision pieces, solid throughout.
        wall_thickness: m of material behind a one-sided surface (18 mm: particleboard, MDF).
        max_wall: m; parallel sides further apart than this are not one wall.
        carve_overlaps: cut collision pieces where another part's pieces sit (at rest and at the
            observed states): a parent where its children are, the larger of two other parts where
            the smaller is, so no part starts inside another.
        textures: bake varying vertex colours of visual meshes into textures (docs/export.md,
            "Appearance"); off, every visual mesh gets its part's flat colour.
    """

    density: float = DEFAULT_DENSITY
    total_mass: float | None = None
    part_density: dict[str, float] = field(default_factory=dict)
    part_mass: dict[str, float] = field(default_factory=dict)
    revolute: JointDynamics = field(default_factory=JointDynamics)
    prismatic: JointDynamics = field(default_factory=JointDynamics)
    joint_dynamics: dict[str, JointDynamics] = field(default_factory=dict)
    collision: CollisionOptions = field(default_factory=CollisionOptions)
    min_inertia: float = 1e-8
    min_mass: float = 1e-4
    carve_overlaps: bool = True
    textures: bool = True
    mass_model: Literal["shell", "collision"] = "shell"
    wall_thickness: float = 0.018
    max_wall: float = 0.06

    def dynamics(self, joint_name: str, joint_type: str) -> JointDynamics:
        if joint_name in self.joint_dynamics:
            return self.joint_dynamics[joint_name]
        return self.revolute if joint_type == "revolute" else self.prismatic


def read_options_file(path: str | Path, opts: "ExportOptions") -> "ExportOptions":
    """``opts`` updated from a JSON file of export options (``twin export --options``); every bad field
    raises :class:`twin.errors.InputError` naming it."""
    import json

    from twin.errors import InputError, is_number

    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(path, f"cannot read export options: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(path, "expected a JSON object of export options")
    known = {"density", "total_mass", "part_density", "part_mass", "revolute", "prismatic", "joint_dynamics",
             "min_inertia", "min_mass", "carve_overlaps", "textures", "mass_model", "wall_thickness",
             "max_wall"}
    unknown = set(data) - known
    if unknown:
        raise InputError(path, f"unknown option(s) {sorted(unknown)}; known: {sorted(known)}")

    def positive(v, where):
        if not is_number(v) or v <= 0:
            raise InputError(path, f"field '{where}': expected a positive number, got {v!r}")
        return float(v)

    def per_part(d, where):
        if not isinstance(d, dict):
            raise InputError(path, f"field '{where}': expected an object of part name -> number")
        return {str(k): positive(v, f"{where}.{k}") for k, v in d.items()}

    def dyn(d, where):
        if not isinstance(d, dict):
            raise InputError(path, f"field '{where}': expected an object (fields: effort, velocity, damping, friction, armature)")
        try:
            out = JointDynamics(**d)
        except TypeError as exc:
            raise InputError(path, f"{where}: {exc} (fields: effort, velocity, damping, friction, armature)") from None
        for k, v in out.__dict__.items():  # None: derived from the part's inertia
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < float("inf")):
                raise InputError(path, f"field '{where}.{k}': expected a number >= 0, got {v!r}")
        return out

    for key in ("density", "total_mass", "min_inertia", "min_mass", "wall_thickness", "max_wall"):
        if key in data:
            data[key] = positive(data[key], key)
    for key in ("part_density", "part_mass"):
        if key in data:
            data[key] = per_part(data[key], key)
    for key in ("carve_overlaps", "textures"):
        if key in data and not isinstance(data[key], bool):
            raise InputError(path, f"field '{key}': expected true or false")
    if "mass_model" in data and data["mass_model"] not in ("shell", "collision"):
        raise InputError(path, f"field 'mass_model': expected \"shell\" or \"collision\", got {data['mass_model']!r}")

    for key in ("revolute", "prismatic"):
        if key in data:
            data[key] = dyn({**getattr(opts, key).__dict__, **data[key]}, key)
    if "joint_dynamics" in data:
        if not isinstance(data["joint_dynamics"], dict):
            raise InputError(path, "field 'joint_dynamics': expected an object of joint name -> dynamics")
        data["joint_dynamics"] = {n: dyn(d, f"joint_dynamics.{n}") for n, d in data["joint_dynamics"].items()}
    for k, v in data.items():
        setattr(opts, k, v)
    return opts
