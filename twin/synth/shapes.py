"""Watertight solids for procedural parts: boxes and cylinders united (or cut) with manifold3d.

Every synthetic part is a closed, consistently oriented volume, so that collision decomposition,
volumes and inertias computed downstream are exact. Units are metres.

Primitives that only touch along an edge or at a corner (a table leg set against the corner of its
apron) have no volume in common, and how a boolean union treats such a contact is a choice of the
library: manifold3d 4 keeps the two solids as separate sheets that share vertex positions, which a
mesh whose coincident vertices are merged (every PLY written and read again) sees as non-manifold
edges. So every *added* primitive is grown by :data:`CONTACT_OVERLAP` on each side: contacts become
overlaps, and the union is one closed volume whatever the library's convention. Cuts are not grown,
so openings keep their size.
"""

from __future__ import annotations

import manifold3d as mf
import numpy as np
import trimesh

from twin.geometry import rotation_between

CONTACT_OVERLAP = 1e-5  # m (10 um) each added primitive grows by on every side; far below mesh precision


class Solid:
    """Accumulates primitives and returns their union as one ``trimesh.Trimesh``."""

    def __init__(self) -> None:
        self._add: list[mf.Manifold] = []
        self._cut: list[mf.Manifold] = []
        self._after: list[mf.Manifold] = []

    def box(self, lo, hi, cut: bool = False) -> "Solid":
        """Axis-aligned box between corners ``lo`` and ``hi`` (3,)."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        size = hi - lo
        if np.any(size <= 0):
            raise ValueError(f"box with non-positive size {size}")
        grow = 0.0 if cut else CONTACT_OVERLAP
        box = mf.Manifold.cube((size + 2 * grow).tolist(), False).translate((lo - grow).tolist())
        (self._cut if cut else self._add).append(box)
        return self

    def cylinder(self, p0, p1, radius: float, segments: int = 24, cut: bool = False, radius_top: float | None = None) -> "Solid":
        """Cylinder (or cone frustum) from point ``p0`` to ``p1``."""
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        axis = p1 - p0
        length = float(np.linalg.norm(axis))
        grow = 0.0 if cut else CONTACT_OVERLAP
        r_top = radius if radius_top is None else radius_top
        c = mf.Manifold.cylinder(length + 2 * grow, radius + grow, r_top + grow, segments)
        R = rotation_between(np.array([0.0, 0.0, 1.0]), axis / length)
        mat = np.hstack([R, (p0 - grow * axis / length)[:, None]])
        (self._cut if cut else self._add).append(c.transform(mat.tolist()))
        return self

    def merge(self, other: "Solid") -> "Solid":
        """Unite another finished solid (its own cuts applied) after this one's cuts."""
        self._after.append(other.manifold())
        return self

    def manifold(self) -> mf.Manifold:
        solid = mf.Manifold.batch_boolean(self._add, mf.OpType.Add)
        if self._cut:
            solid = solid - mf.Manifold.batch_boolean(self._cut, mf.OpType.Add)
        if self._after:
            solid = mf.Manifold.batch_boolean([solid, *self._after], mf.OpType.Add)
        return solid

    def mesh(self) -> trimesh.Trimesh:
        m = self.manifold().to_mesh()
        out = trimesh.Trimesh(vertices=np.asarray(m.vert_properties)[:, :3], faces=np.asarray(m.tri_verts), process=True)
        if out.volume < 0:
            out.invert()
        return out


def open_box(lo, hi, t: float, open_side: str, solid: Solid | None = None) -> Solid:
    """A hollow box (walls of thickness ``t``) with one face open: ``open_side`` in +x,-x,+y,-y,+z,-z."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    s = solid or Solid()
    s.box(lo, hi)
    ilo, ihi = lo + t, hi - t
    axis = "xyz".index(open_side[1])
    if open_side[0] == "+":
        ihi[axis] = hi[axis] + t
    else:
        ilo[axis] = lo[axis] - t
    s.box(ilo, ihi, cut=True)
    return s


def bar_handle(s: Solid, center, length: float, along: str, out_dir, depth: float = 0.03, r: float = 0.008) -> Solid:
    """A bar handle standing ``depth`` off a surface: two posts and a grip along ``along`` (x, y or z)."""
    center = np.asarray(center, float)
    out_dir = np.asarray(out_dir, float)
    a = np.zeros(3)
    a["xyz".index(along)] = 1.0
    half = a * length / 2.0
    for sgn in (-1.0, 1.0):
        base = center + sgn * half * 0.85
        s.cylinder(base - out_dir * 0.004, base + out_dir * depth, r * 0.8, segments=12)
    grip = center + out_dir * depth
    s.cylinder(grip - half, grip + half, r, segments=12)
    return s
