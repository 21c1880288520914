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
        timeout_s: a part whose decomposition runs longer falls back to its convex hull (reported).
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
    jobs: int | None = None
    cache_dir: Path | None = field(default_factory=default_cache_dir)

    @classmethod
    def fast(cls, **kw) -> "CollisionOptions":
        """Coarser CoACD search (about 4x faster) for tests and previews."""
        return cls(**{"threshold": 0.1, "resolution": 800, "mcts_iterations": 30, "mcts_nodes": 8,
                      "mcts_max_depth": 2, **kw})

    def coacd_kwargs(self, closed: bool) -> dict:
        mode = self.preprocess if self.preprocess != "auto" else ("off" if closed else "on")
        return {"threshold": self.threshold, "max_convex_hull": self.max_convex_hull, "preprocess_mode": mode,
                "resolution": self.resolution, "mcts_iterations": self.mcts_iterations,
                "mcts_nodes": self.mcts_nodes, "mcts_max_depth": self.mcts_max_depth, "seed": self.seed}


@dataclass
class JointDynamics:
    """Joint actuation limits and passive dynamics (SI: N, N m, m/s, rad/s).

    Defaults keep a passive simulation calm: enough damping and armature that small pushes do not
    make light parts oscillate or explode, little enough that a robot can still move the joint.
    """

    effort: float
    velocity: float
    damping: float
    friction: float
    armature: float = 0.01


REVOLUTE_DEFAULTS = JointDynamics(effort=20.0, velocity=2.0, damping=0.2, friction=0.02)
PRISMATIC_DEFAULTS = JointDynamics(effort=100.0, velocity=0.5, damping=2.0, friction=0.2)


@dataclass
class ExportOptions:
    """What every writer needs besides the twin.

    Attributes:
        density: kg/m^3 for parts without their own density or mass.
        total_mass: if given (kg), densities are scaled so the whole object weighs this much.
        part_density, part_mass: per-part overrides by part name (the twin's own fields come next).
        revolute, prismatic: default joint dynamics; ``joint_dynamics`` overrides by joint name.
        min_inertia: kg m^2 floor for principal moments of inertia (tiny pieces otherwise make
            simulators stiff or unstable).
        min_mass: kg floor for a moving part's mass.
        carve_parents: cut a parent's collision pieces where its children's pieces sit (at rest
            and at the observed states), so no part starts inside its parent.
    """

    density: float = DEFAULT_DENSITY
    total_mass: float | None = None
    part_density: dict[str, float] = field(default_factory=dict)
    part_mass: dict[str, float] = field(default_factory=dict)
    revolute: JointDynamics = field(default_factory=lambda: REVOLUTE_DEFAULTS)
    prismatic: JointDynamics = field(default_factory=lambda: PRISMATIC_DEFAULTS)
    joint_dynamics: dict[str, JointDynamics] = field(default_factory=dict)
    collision: CollisionOptions = field(default_factory=CollisionOptions)
    min_inertia: float = 1e-8
    min_mass: float = 1e-4
    carve_parents: bool = True

    def dynamics(self, joint_name: str, joint_type: str) -> JointDynamics:
        if joint_name in self.joint_dynamics:
            return self.joint_dynamics[joint_name]
        return self.revolute if joint_type == "revolute" else self.prismatic
