"""Mass properties from convex collision pieces, and the checks every simulator's loader applies."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import trimesh

from twin.errors import TwinError


class InertiaError(TwinError):
    """Mass properties a simulator would reject or that would make it unstable."""


@dataclass
class MassProperties:
    """Rigid-body mass properties in a link frame.

    Attributes:
        mass: kg.
        com: (3,) centre of mass, metres, link frame.
        inertia: (3,3) inertia tensor about the centre of mass, kg m^2, link-frame axes.
        volume: m^3 of the pieces the mass came from.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray
    volume: float

    def scaled(self, factor: float) -> "MassProperties":
        return MassProperties(self.mass * factor, self.com.copy(), self.inertia * factor, self.volume)

    def principal(self) -> tuple[np.ndarray, np.ndarray]:
        """Principal moments (3,) and axes (3,3) as columns of a proper rotation.

        Of the 24 equivalent orderings and sign choices of the axes, the one closest to the
        identity is returned, so an axis-aligned part gets (nearly) zero rpy.
        """
        w, V = np.linalg.eigh(self.inertia)
        best = None
        for perm in itertools.permutations(range(3)):
            for signs in itertools.product((1.0, -1.0), repeat=3):
                R = V[:, perm] * np.array(signs)
                if np.linalg.det(R) < 0:
                    continue
                score = np.trace(R)  # larger trace = smaller rotation angle
                if best is None or score > best[0]:
                    best = (score, w[list(perm)], R)
        return best[1], best[2]


def from_pieces(pieces: list[trimesh.Trimesh], density: float) -> MassProperties:
    """Mass, centre of mass and inertia of a union of convex pieces of uniform ``density`` (kg/m^3).

    Overlapping pieces count twice, exactly as a simulator that sums its geoms would count them.
    """
    if not pieces:
        raise InertiaError("no collision pieces to compute mass properties from")
    masses, coms, inertias = [], [], []
    for p in pieces:
        vol = float(p.volume)
        if vol <= 0:
            raise InertiaError(f"collision piece has non-positive volume {vol:.3g} m^3 (misoriented triangles)")
        masses.append(density * vol)
        coms.append(np.asarray(p.center_mass, float))
        inertias.append(np.asarray(p.moment_inertia, float) * density)  # trimesh: unit density, about the piece's COM
    m = np.array(masses)
    M = float(m.sum())
    com = (m[:, None] * np.array(coms)).sum(0) / M
    I = np.zeros((3, 3))
    for mi, ci, Ii in zip(m, coms, inertias):
        d = ci - com
        I += Ii + mi * (np.dot(d, d) * np.eye(3) - np.outer(d, d))  # parallel axis theorem
    return MassProperties(M, com, 0.5 * (I + I.T), float(sum(p.volume for p in pieces)))


def regularised(mp: MassProperties, min_inertia: float) -> MassProperties:
    """Raise principal moments below ``min_inertia`` (thin plates and rods) to it, keeping the axes."""
    w, V = mp.principal()
    if w.min() >= min_inertia:
        return mp
    w = np.maximum(w, min_inertia)
    return MassProperties(mp.mass, mp.com, V @ np.diag(w) @ V.T, mp.volume)


def check(mp: MassProperties, name: str, min_mass: float, min_inertia: float) -> None:
    """Raise :class:`InertiaError` naming the part if a simulator would reject or misbehave on it."""
    if not np.isfinite(mp.mass) or mp.mass < min_mass:
        raise InertiaError(f"part {name!r}: mass {mp.mass:.3g} kg is below the minimum {min_mass:g} kg")
    if not np.all(np.isfinite(mp.com)) or not np.all(np.isfinite(mp.inertia)):
        raise InertiaError(f"part {name!r}: centre of mass or inertia is not finite")
    if not np.allclose(mp.inertia, mp.inertia.T, atol=1e-12):
        raise InertiaError(f"part {name!r}: inertia tensor is not symmetric")
    w = np.linalg.eigvalsh(mp.inertia)
    if w.min() < min_inertia * (1 - 1e-6):
        raise InertiaError(f"part {name!r}: principal inertia {w.min():.3g} kg m^2 is below {min_inertia:g} "
                           "(not positive definite or too small)")
    a, b, c = np.sort(w)
    if a + b < c * (1 - 1e-9):
        raise InertiaError(f"part {name!r}: principal inertias {a:.3g}, {b:.3g}, {c:.3g} violate A + B >= C")
