"""Parts carried by a moving part (a knob on a door), hung below it in the kinematic tree.

A small part mounted on a moving part moves with it. What it does on its own -- a round knob's turn
about its axis -- often leaves its surface where it was, so the two states show it only as its
carrier's motion; a joint on the body would then describe a knob that swings through the air when
the door is opened in a simulator. A part is carried by a moving part when

* it is small beside it (its extent at most ``size_ratio`` of the carrier's),
* it touches it in the canonical state (a point within ``contact`` of the carrier's surface), and
* its own motion, with the carrier's taken out, leaves it in place: its centroid moves less than
  ``in_place`` of its extent (what is left is a motion of the part about itself) and of the way the
  carrier's motion takes it (the carrier's motion explains the part's; a part beside a door that
  barely moved is not taken for its load).

Its joint is then a turn about the normal of the carrier's face it stands on (a mounted knob, dial
or lever turns about it), through its centroid, by the turn its motion shows about that normal
(none, for a round knob: that turn cannot be seen).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from recon.metrics import sample_surface
from twin.geometry import invert, make_transform


@dataclass(frozen=True)
class CarryRule:
    """When a part is carried by another (``ReconConfig.carry_*``)."""

    size_ratio: float = 0.3  # 0: never
    contact: float = 0.015  # m: a bit over twice the meshes' shell (each lies mesh_shell outside its surface)
    in_place: float = 0.25
    face_cone_deg: float = 10.0  # the face it stands on: the carrier's triangles this near the normal beside it
    samples: int = 5000  # surface points per part (seeded: the same meshes give the same tree)


@dataclass(frozen=True)
class Carried:
    """A carried part's joint: its ``carrier`` (part index), the turn's unit ``axis`` (3,) and a point
    ``origin`` (3,) on it (world, canonical state, m), and its ``value`` canonical -> other (rad)."""

    carrier: int
    axis: np.ndarray
    origin: np.ndarray
    value: float


def extent(points: np.ndarray) -> float:
    """Diagonal (m) of the (N,3) ``points``' bounding box."""
    return float(np.linalg.norm(points.max(0) - points.min(0))) if len(points) else 0.0


def face_normal(carrier: trimesh.Trimesh, samples: np.ndarray, point: np.ndarray, radius: float,
                cone_deg: float) -> np.ndarray:
    """Unit (3,) normal, towards ``point`` (3,), of the face of the ``carrier`` mesh that the point
    stands on. The plane of the carrier's surface ``samples`` (N,3) within ``radius`` (m) of the
    point (the nearest ``radius`` x 2^i that holds three) says which face; its normal is then the
    area-weighted mean of the carrier's triangle normals within ``cone_deg`` of it (twice): the
    whole face, not the patch beside the part, which the part hides from the cameras."""
    dist = np.linalg.norm(samples - point, axis=1)
    while np.count_nonzero(dist <= radius) < 3:
        radius *= 2.0
    near = samples[dist <= radius]
    c = near.mean(0)
    n = np.linalg.eigh((near - c).T @ (near - c))[1][:, 0]
    n = n if n @ (point - c) >= 0 else -n
    normals, areas = np.asarray(carrier.face_normals), np.asarray(carrier.area_faces)
    for _ in range(2):
        on = normals @ n >= math.cos(math.radians(cone_deg))
        if not on.any():
            break
        n = (areas[on, None] * normals[on]).sum(0)
        n = n / np.linalg.norm(n)
    return n


def turn_about(R: np.ndarray, axis: np.ndarray) -> float:
    """The turn (rad, in (-pi, pi]) of the (3,3) rotation ``R`` about the unit ``axis``: its twist in
    the swing-twist split."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return float(2.0 * math.atan2(np.dot([x, y, z], axis), w) + math.pi) % (2 * math.pi) - math.pi


def carried_parts(meshes: list[trimesh.Trimesh], R: np.ndarray, T: np.ndarray, static: int,
                  rule: CarryRule = CarryRule()) -> dict[int, Carried]:
    """The carried parts among the parts' ``meshes`` (canonical state, m) moved by ``R`` (P,3,3) and
    ``T`` (P,3) canonical -> other; ``static``: the body's index.

    Returns {part: :class:`Carried`}; a carrier is never itself carried (the tree is one level below
    the body's children), and of several carriers the one that leaves the part most in place wins.
    """
    if rule.size_ratio <= 0:
        return {}
    points = [sample_surface(m, rule.samples) if len(m.faces) else np.zeros((0, 3)) for m in meshes]
    moving = [k for k in range(len(points)) if k != static and len(points[k])]
    size = {k: extent(points[k]) for k in moving}
    motion = {k: make_transform(R[k], T[k]) for k in moving}
    trees = {k: cKDTree(points[k]) for k in moving}
    centre = {k: points[k].mean(0) for k in moving}
    found: dict[int, tuple[float, int, np.ndarray]] = {}  # part: (shift, carrier, motion relative to it)
    for k in moving:
        c = centre[k]
        for p in moving:
            if p == k or size[k] > rule.size_ratio * size[p]:
                continue
            if trees[p].query(points[k], distance_upper_bound=rule.contact)[0].min() > rule.contact:
                continue
            rel = invert(motion[p]) @ motion[k]
            shift = float(np.linalg.norm(rel[:3, :3] @ c + rel[:3, 3] - c))
            carried = float(np.linalg.norm(motion[p][:3, :3] @ c + motion[p][:3, 3] - c))
            if shift <= rule.in_place * min(size[k], carried) and (k not in found or shift < found[k][0]):
                found[k] = (shift, p, rel)
    carriers = {p for _, p, _ in found.values()}
    out = {}
    for k, (_, p, rel) in found.items():
        if k in carriers:
            continue
        axis = face_normal(meshes[p], points[p], centre[k], size[k], rule.face_cone_deg)
        out[k] = Carried(carrier=p, axis=axis, origin=centre[k], value=turn_about(rel[:3, :3], axis))
    return out
