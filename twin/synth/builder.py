"""Assembling a procedural articulated object into a :class:`twin.model.Twin`.

Objects are modelled with the front facing -Y and Z up; :meth:`ObjectBuilder.build` then turns the
whole object by a random yaw and stands it on z = 0, so that joint axes point in arbitrary
horizontal directions. Every joint opens for positive values; 0 is the closed (rest) configuration.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import manifold3d as mf
import numpy as np
import trimesh

from twin.geometry import make_transform, rotation_about_axis, transform_points
from twin.meshes import paint
from twin.model import Joint, Part, Twin
from twin.synth.shapes import Solid


@dataclass
class Cell:
    """A front-facing compartment of a cabinet body: x/z extent of the opening and its depth range."""

    x0: float
    x1: float
    z0: float
    z1: float
    y_front: float
    y_back: float
    divider: float  # wall thickness around the opening


class ObjectBuilder:
    """Collects parts and joints in the modelling frame, then builds the twin."""

    def __init__(self, category: str, rng: np.random.Generator):
        self.category = category
        self.rng = rng
        self.parts: list[tuple[str, trimesh.Trimesh]] = []
        self.joints: list[Joint] = []
        self._hue0 = rng.uniform(0, 1)

    # ------------------------------------------------------------------ parts and joints
    def add_part(self, name: str, solid: Solid | trimesh.Trimesh) -> str:
        mesh = solid.mesh() if isinstance(solid, Solid) else solid
        names = {n for n, _ in self.parts}
        base, k = name, 1
        while name in names:
            name = f"{base}_{k}"
            k += 1
        self.parts.append((name, mesh))
        return name

    def revolute(self, child: str, origin, free_dir, open_dir, upper: float, parent: str = "base") -> None:
        """A hinge at ``origin`` that swings the part's free edge (``free_dir``) towards ``open_dir``."""
        axis = np.cross(np.asarray(free_dir, float), np.asarray(open_dir, float))
        self.revolute_axis(child, origin, axis, upper, parent)

    def revolute_axis(self, child: str, origin, axis, upper: float, parent: str = "base") -> None:
        axis = np.asarray(axis, float)
        self.joints.append(Joint(name=f"joint_{child}", type="revolute", parent=parent, child=child,
                                 origin=np.asarray(origin, float), axis=axis / np.linalg.norm(axis),
                                 lower=0.0, upper=float(upper)))

    def prismatic(self, child: str, axis, upper: float, parent: str = "base") -> None:
        axis = np.asarray(axis, float)
        self.joints.append(Joint(name=f"joint_{child}", type="prismatic", parent=parent, child=child,
                                 origin=np.zeros(3), axis=axis / np.linalg.norm(axis), lower=0.0, upper=float(upper)))

    # ------------------------------------------------------------------ colours
    def colour(self, index: int) -> tuple[float, float, float]:
        """Well-separated colours: golden-ratio hue steps from a random start."""
        h = (self._hue0 + 0.61803398875 * index) % 1.0
        s = 0.35 + 0.35 * ((index * 0.37) % 1.0)
        v = 0.55 + 0.35 * ((index * 0.73 + 0.2) % 1.0)
        return tuple(float(c) for c in colorsys.hsv_to_rgb(h, s, v))

    # ------------------------------------------------------------------ build
    def build(self, name: str, yaw: float | None = None) -> Twin:
        if yaw is None:
            yaw = float(self.rng.uniform(0, 2 * np.pi))
        R = rotation_about_axis(np.array([0.0, 0.0, 1.0]), yaw)
        all_v = np.vstack([m.vertices for _, m in self.parts]) @ R.T
        lo, hi = all_v.min(0), all_v.max(0)
        shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
        T = make_transform(R, shift)
        parts = []
        for i, (pname, mesh) in enumerate(self.parts):
            m = mesh.copy()
            m.apply_transform(T)
            col = self.colour(i)
            paint(m, col)
            parts.append(Part(name=pname, mesh=f"meshes/{pname}.ply", color=col, label=i, trimesh=m))
        joints = []
        for j in self.joints:
            origin = transform_points(T, j.origin[None])[0] if j.type == "revolute" else np.zeros(3)
            joints.append(Joint(name=j.name, type=j.type, parent=j.parent, child=j.child, origin=origin,
                                axis=R @ j.axis, lower=j.lower, upper=j.upper))
        twin = Twin(name=name, parts=parts, joints=joints, canonical_state="rest")
        twin.validate()
        return twin


# ---------------------------------------------------------------------- interpenetration
def _manifold(mesh: trimesh.Trimesh) -> mf.Manifold:
    return mf.Manifold(mf.Mesh(vert_properties=np.asarray(mesh.vertices, np.float32),
                               tri_verts=np.asarray(mesh.faces, np.uint32)))


def interpenetrations(twin: Twin, config: dict[str, float], min_volume: float = 1e-8) -> list[tuple[str, str, float]]:
    """Pairs of parts whose volumes overlap by more than ``min_volume`` m^3 at ``config``."""
    posed = twin.posed_meshes(config)
    names = list(posed)
    bounds = {n: posed[n].bounds for n in names}
    solids: dict[str, mf.Manifold] = {}
    out = []
    for a_i, a in enumerate(names):
        for b in names[a_i + 1:]:
            (alo, ahi), (blo, bhi) = bounds[a], bounds[b]
            if np.any(alo > bhi) or np.any(blo > ahi):
                continue
            for n in (a, b):
                if n not in solids:
                    solids[n] = _manifold(posed[n])
            vol = (solids[a] ^ solids[b]).volume()
            if vol > min_volume:
                out.append((a, b, float(vol)))
    return out
