"""What every simulator adapter offers the checks, in one vocabulary.

Poses are (4,4) world transforms of *link frames* (URDF link / MJCF body / USD body prim frames,
not inertial frames). Joint values are radians / metres, by joint name.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

# Random joint accelerations every adapter shakes a model with (rad/s^2 or m/s^2 per unit effective inertia).
SHAKE_ANGULAR = 2.0
SHAKE_LINEAR = 0.2


@dataclass
class JointInfo:
    """A joint as a simulator sees it: world axis at q = 0, limits in rad / m."""

    name: str
    type: str  # revolute, prismatic, fixed
    parent: str
    child: str
    axis: np.ndarray
    lower: float
    upper: float
    effort: float | None = None
    anchor: np.ndarray | None = None  # (3,) a world point on the axis at q = 0 (m), where the simulator gives one


@dataclass
class Rollout:
    """What a passive rollout showed.

    Attributes:
        finite: no NaN / inf in the state at any step.
        warnings: simulator warnings by name and count.
        limit_violation: worst excursion beyond a joint limit (rad or m) and the joint.
        max_speed: fastest body point speed seen (m/s).
        energy_gain: most the mechanical energy rose above its start plus the work put in (J).
        energy_scale: a typical energy of the object (J), to judge ``energy_gain`` against.
        drift: worst distance between a body and where its joints say it is (m); for
            maximal-coordinate simulators, 0 otherwise.
    """

    finite: bool
    warnings: dict[str, int] = field(default_factory=dict)
    limit_violation: tuple[float, str] = (0.0, "")
    max_speed: float = 0.0
    energy_gain: float = 0.0
    energy_scale: float = 1.0
    drift: float = 0.0
    seconds: float = 0.0


class Simulator(abc.ABC):
    """Base class: subclasses fill in what their simulator can do; the optional rest reports ``None``."""

    name = "?"

    @abc.abstractmethod
    def bodies(self) -> list[str]:
        """Body (link) names."""

    @abc.abstractmethod
    def joints(self) -> list[JointInfo]:
        """Every joint (fixed ones too, where the simulator keeps them)."""

    @abc.abstractmethod
    def link_poses(self, config: dict[str, float]) -> dict[str, np.ndarray]:
        """World (4,4) pose of every body's link frame at joint values ``config`` (missing: 0)."""

    def visual_points(self, config: dict[str, float]) -> dict[str, np.ndarray] | None:
        """World (N,3) vertices of every body's visual geometry at ``config`` (None: not available)."""
        return None

    def mass_properties(self) -> dict[str, tuple[float, np.ndarray]] | None:
        """Per body: mass (kg) and principal moments of inertia (3,) (kg m^2)."""
        return None

    def rollout(self, start: dict[str, float], seconds: float, seed: int) -> Rollout | None:
        return None

    def penetration(self, config: dict[str, float], moving: set[str] | None = None) -> dict[tuple[str, str], float] | None:
        """Deepest overlap (m, positive) of collision geometry per overlapping body pair at ``config``;
        with ``moving``, only the pairs that hold one of those bodies."""
        return None

    def contact_depths(self, config: dict[str, float], moving: set[str]) -> dict[tuple[str, str], float] | None:
        """Like :meth:`penetration`, for the pairs this simulator collides only."""
        res = self.penetration(config, moving=moving)
        return None if res is None else {pair: d for pair, d in res.items() if self.collides(*pair)}

    def collision_pieces(self) -> dict[str, int] | None:
        """Collision geoms (convex pieces) per body."""
        return None

    def push(self, start: dict[str, float], joint: str, target: float, accel: float, speed: float,
             seconds: float) -> float | None:
        """Push ``joint`` from ``start`` towards ``target`` (rad or m) under gravity for ``seconds``.

        The push is a generalised force worth ``accel`` (m/s^2 or rad/s^2) on the joint's
        effective inertia at the start, plus its joint friction, applied while the joint moves
        slower than ``speed`` (m/s or rad/s) towards the target -- a hand or a gripper closing a
        drawer, not a blow; the joint's gravity load is held throughout and the other joints are
        passive. Returns how far short of ``target`` the joint stayed at its closest (>= 0; 0 once
        it got there): what the collision geometry or the dynamics kept it from.
        """
        return None

    def collides(self, a: str, b: str) -> bool:
        """Whether this simulator makes bodies ``a`` and ``b`` collide (its contact filters applied)."""
        return True


def shortfall(q0: float, target: float, steps: int, step: Callable[[], float]) -> float:
    """How far short of ``target`` (rad or m, >= 0) a joint that starts at ``q0`` stays at its closest over
    ``steps`` calls of ``step`` (which advances the simulation one time step and returns the joint's value);
    0 as soon as it gets there, inf if its value turns non-finite. What :meth:`Simulator.push` returns."""
    sign = 1.0 if target >= q0 else -1.0
    best = abs(target - q0)
    for _ in range(steps):
        q = step()
        if not np.isfinite(q):
            return float("inf")
        best = min(best, max(0.0, sign * (target - q)))
        if best == 0.0:
            break
    return float(best)


def random_forces(rng: np.random.Generator, steps: int, n: int, smooth: int = 25) -> np.ndarray:
    """(steps, n) zero-mean random signals of unit std, low-pass filtered like menagerie's noisy controls."""
    raw = rng.normal(size=(steps + smooth, n))
    kernel = np.ones(smooth) / smooth
    out = np.stack([np.convolve(raw[:, i], kernel, mode="valid")[:steps] for i in range(n)], axis=1) if n else raw[:steps, :0]
    std = out.std(axis=0, keepdims=True) if n else 1.0
    return out / np.where(std > 0, std, 1.0)
