"""Mass properties -- of a part's surface taken as walls, or of its convex collision pieces -- and the checks
every simulator's loader applies."""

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
        volume: m^3 of material the mass came from (walls, or collision pieces).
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


def _triangle_moments(tri: np.ndarray) -> np.ndarray:
    """Second moments integral of x x^T dA of each triangle, (F, 3, 3) in m^4, for ``tri`` (F, 3, 3) vertices."""
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    s = tri.sum(axis=1)
    outer = np.einsum("fvi,fvj->fij", tri, tri) + np.einsum("fi,fj->fij", s, s)
    return area[:, None, None] / 12.0 * outer


MAX_RAY_FACES = 3000  # faces a wall thickness is measured at; the others take their nearest one's


def closed_pieces(mesh: trimesh.Trimesh) -> list[tuple[np.ndarray, trimesh.Trimesh]]:
    """The mesh's closed, consistently wound connected pieces: (face indices, the piece) each."""
    comp = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(mesh.faces))
    out = []
    for k in np.unique(comp):
        faces = np.flatnonzero(comp == k)
        piece = mesh.submesh([faces], append=True)
        if piece.is_watertight and piece.is_winding_consistent:
            out.append((faces, piece))
    return out


def wall_thickness(mesh: trimesh.Trimesh, default: float, max_wall: float, min_cos: float,
                   min_gap: float, pieces: list | None = None) -> tuple[np.ndarray, np.ndarray]:
    """How much wall each face of a surface stands for: (F,) metres of material behind one side,
    and (F,) the share of it the face carries (1 / the number of copies of the surface).

    A ray is cast from each face's centre along both of its normals. Parallel surfaces (|cos| >=
    ``min_cos``) closer than ``min_gap`` are the same surface more than once (a dataset's
    duplicated shards): the face shares its material with them -- except two closed pieces' faces
    that face each other, which are two bodies touching (boards butted together), each its own
    material (the mesh repaired first, so a closed piece's faces point out; ``pieces``: its
    :func:`closed_pieces`, found here when not given). If the next surface the ray meets is
    parallel and within ``max_wall``, the two are the two sides of one wall of that thickness ``d``
    and each side carries ``d / 2``. A face with no such partner is a one-sided sheet (an
    open surface, or the outside of a body too thick to be a wall) and carries ``default``:
    hollow furniture is a shell, whatever its mesh encloses.
    """
    n_all = np.asarray(mesh.face_normals, float)
    c_all = np.asarray(mesh.triangles_center, float)
    closed = np.zeros(len(n_all), bool)
    for faces, _ in closed_pieces(mesh) if pieces is None else pieces:
        closed[faces] = True
    # Rays from at most MAX_RAY_FACES faces (a fused scan has tens of thousands); every other face
    # takes the value of the nearest one cast from (walls vary slowly across a part).
    cast = np.arange(len(n_all))
    if len(cast) > MAX_RAY_FACES:
        cast = np.sort(np.random.default_rng(0).choice(len(cast), MAX_RAY_FACES, replace=False))
    n, c = n_all[cast], c_all[cast]
    F = len(n)
    best = np.full(F, np.inf)
    copies = np.zeros(F)
    ray = mesh.ray  # Embree where embreex is installed (the lock has it), trimesh's own otherwise
    for sign in (1.0, -1.0):
        d = sign * n
        # From just behind the face, so a coincident copy on either side is met in both directions.
        loc, idx_ray, idx_tri = ray.intersects_location(c - min_gap * d, d, multiple_hits=True)
        keep = idx_tri != cast[idx_ray]  # the face itself
        loc, idx_ray, idx_tri = loc[keep], idx_ray[keep], idx_tri[keep]
        dist = np.einsum("ij,ij->i", loc - c[idx_ray], d[idx_ray])
        front = dist > -min_gap
        idx_ray, idx_tri, dist = idx_ray[front], idx_tri[front], np.abs(dist[front])
        cos = np.einsum("ij,ij->i", n[idx_ray], n_all[idx_tri])
        parallel = np.abs(cos) >= min_cos
        touching = (cos < 0) & closed[cast[idx_ray]] & closed[idx_tri]
        near = parallel & (dist < min_gap) & ~touching
        np.add.at(copies, idx_ray[near], 0.5)  # each copy is seen from both directions
        far = dist >= min_gap
        order = np.lexsort((dist[far], idx_ray[far]))
        r, dd, par = idx_ray[far][order], dist[far][order], parallel[far][order]
        first = np.ones(len(r), bool)
        first[1:] = r[1:] != r[:-1]
        wall = first & par & (dd <= max_wall)
        best[r[wall]] = np.minimum(best[r[wall]], dd[wall])
    share = 1.0 / (1.0 + np.round(copies))
    wall = np.where(np.isfinite(best), 0.5 * best, float(default)) * share
    if F == len(n_all):
        return wall, share
    from scipy.spatial import cKDTree

    _, nearest = cKDTree(c).query(c_all)
    return wall[nearest], share[nearest]


def from_surface(mesh: trimesh.Trimesh, density: float, default_wall: float, max_wall: float,
                 min_cos: float = 0.9, min_gap: float = 1e-3) -> MassProperties:
    """Mass properties of the material a surface mesh stands for: walls, not the space they enclose.

    Every face carries its area times :func:`wall_thickness` of material of ``density`` (kg/m^3),
    spread over the face (exact triangle second moments). A closed, consistently wound piece of the
    mesh is never heavier than the solid it bounds (a knob thicker than ``max_wall`` is solid, not
    a shell). The mesh should be repaired first (:func:`twin.meshes.repaired`): faces repeated on
    the same vertices would count twice (coincident copies on their own vertices are shared).
    """
    if len(mesh.faces) == 0:
        raise InertiaError("no surface to compute mass properties from")
    pieces = closed_pieces(mesh)
    w, share = wall_thickness(mesh, default_wall, max_wall, min_cos, min_gap, pieces)
    area = np.asarray(mesh.area_faces, float)
    tri = np.asarray(mesh.triangles, float)
    shift = tri.reshape(-1, 3).mean(0)  # moments about a nearby point, for precision
    tri = tri - shift
    on_surface = np.ones(len(w), bool)
    M, first, J = 0.0, np.zeros(3), np.zeros((3, 3))  # kg, kg m, kg m^2 (integral of r r^T dm)
    for faces, piece in pieces:
        if piece.volume < 0:
            piece.invert()
        part = float(np.median(share[faces]))  # a duplicated piece carries its share of the solid
        solid = float(piece.volume) * part
        if 0 < solid < float(area[faces] @ w[faces]):  # thinner than a shell of walls: a solid
            on_surface[faces] = False
            m, c = density * solid, np.asarray(piece.center_mass, float) - shift
            Ic = density * part * np.asarray(piece.moment_inertia, float)  # about its own centre of mass
            M, first = M + m, first + m * c
            J += 0.5 * np.trace(Ic) * np.eye(3) - Ic + m * np.outer(c, c)
    per_face = density * w * area * on_surface  # kg
    M += float(per_face.sum())
    first += (per_face[:, None] * tri.mean(axis=1)).sum(0)
    J += (density * (w * on_surface)[:, None, None] * _triangle_moments(tri)).sum(0)
    if not np.isfinite(M) or M <= 0:
        raise InertiaError(f"the surface carries no mass ({M:.3g} kg)")
    com = first / M
    C = J - M * np.outer(com, com)  # about the centre of mass
    inertia = np.trace(C) * np.eye(3) - C
    return MassProperties(M, com + shift, 0.5 * (inertia + inertia.T), M / density)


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
