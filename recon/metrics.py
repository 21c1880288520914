"""The field's articulation and geometry metrics, as every peer computes them (``docs/FORMATS.md``).

Pure functions on numpy arrays and ``trimesh.Trimesh`` meshes; no file I/O (that is
:mod:`recon.evaluate`). Motions are rigid ``x' = R x + t`` (or the (4,4) ``[R t; 0 1]``), lengths in
scene units (metres), angles in radians inside and degrees in reported errors.

Reported units (the peers' tables):

* Axis Ang: degrees, ``min(theta, 180 - theta)`` (an axis and its opposite are the same axis).
* Axis Pos: distance between the two axis *lines* x :data:`AXIS_POS_SCALE` (= 10, i.e. in units
  of 0.1 scene unit). :func:`line_distance` is the unscaled distance.
* Part Motion: revolute, the geodesic angle of ``R_p R_g^T`` in degrees; prismatic,
  ``||t_p - t_g||`` in scene units.
* CD: squared-distance Chamfer, both directions, x :data:`CD_SCALE` (= 1000).
  :func:`chamfer_points` is the unscaled value.

Component filter (:func:`filter_small_components`): the size of a connected component is its
**surface area** (sum of its triangle areas), not its vertex count -- a vertex count depends on the
tessellation (a flat wall of two triangles would lose to a finely meshed knob), an area does not.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from twin.geometry import geodesic_angle, screw_from_motion

AXIS_POS_SCALE = 10.0
CD_SCALE = 1000.0
N_SAMPLES = 10_000
PARALLEL_EPS = 1e-6
MIN_COMPONENT_FRACTION = 0.1

REVOLUTE = "revolute"
PRISMATIC = "prismatic"
_KIND_ALIASES = {"revolute": REVOLUTE, "rotate": REVOLUTE, "prismatic": PRISMATIC, "translate": PRISMATIC}


def joint_kind(kind: str) -> str:
    """Normalise a joint type name: ``revolute``/``rotate`` -> ``revolute``, ``prismatic``/``translate``
    -> ``prismatic`` (the twin's names and the peers' ``trans.json`` names)."""
    try:
        return _KIND_ALIASES[kind]
    except KeyError:
        raise ValueError(f"unknown joint type {kind!r}; expected revolute/rotate or prismatic/translate") from None


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"axis direction {v.tolist()} has no direction (zero length)")
    return v / n


def _split(T: np.ndarray, t: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) from either a (4,4) transform or a (3,3) rotation plus a (3,) translation."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape == (4, 4):
        return T[:3, :3], T[:3, 3]
    if T.shape == (3, 3):
        return T, (np.zeros(3) if t is None else np.asarray(t, dtype=np.float64).reshape(3))
    raise ValueError(f"expected a (4,4) transform or a (3,3) rotation, got shape {T.shape}")


# ------------------------------------------------------------------------------------- axes
def axis_angle_error(d_p, d_g) -> float:
    """Axis Ang in degrees: ``arccos(|d_p . d_g| / (|d_p| |d_g|))``, i.e. ``min(theta, 180 - theta)``."""
    c = abs(float(_unit(d_p) @ _unit(d_g)))
    return float(np.degrees(np.arccos(np.clip(c, 0.0, 1.0))))


def line_distance(o_p, d_p, o_g, d_g) -> float:
    """Distance between the lines ``(o_p, d_p)`` and ``(o_g, d_g)`` in scene units (the peers' formula).

    ``n = d_p x d_g``; if ``|n| < 1e-6``: ``|(o_g - o_p) x d_p|``, else ``|n . (o_p - o_g)| / |n|``.
    Directions are normalised first, so the threshold is on the sine of the angle between the lines.
    """
    d_p, d_g = _unit(d_p), _unit(d_g)
    o_p = np.asarray(o_p, dtype=np.float64).reshape(3)
    o_g = np.asarray(o_g, dtype=np.float64).reshape(3)
    n = np.cross(d_p, d_g)
    nn = float(np.linalg.norm(n))
    if nn < PARALLEL_EPS:
        return float(np.linalg.norm(np.cross(o_g - o_p, d_p)))
    return float(abs(n @ (o_p - o_g)) / nn)


def axis_position_error(o_p, d_p, o_g, d_g) -> float:
    """Axis Pos as reported: :func:`line_distance` x 10 (units of 0.1 scene unit)."""
    return AXIS_POS_SCALE * line_distance(o_p, d_p, o_g, d_g)


# ------------------------------------------------------------------------------------- motions
def rotation_error_deg(R_p, R_g) -> float:
    """Geodesic angle ``arccos((tr(R_p R_g^T) - 1) / 2)`` in degrees."""
    return float(np.degrees(geodesic_angle(np.asarray(R_p, dtype=np.float64), np.asarray(R_g, dtype=np.float64))))


def translation_error(t_p, t_g) -> float:
    """``||t_p - t_g||`` in scene units."""
    return float(np.linalg.norm(np.asarray(t_p, dtype=np.float64).reshape(3) - np.asarray(t_g, dtype=np.float64).reshape(3)))


def part_motion_error(T_p: np.ndarray, T_g: np.ndarray, kind: str) -> float:
    """Part Motion between a predicted and a true start-to-end motion (each (4,4)).

    ``kind`` is the *true* joint's type: revolute -> degrees of ``R_p R_g^T``; prismatic -> metres
    of ``t_p - t_g``.
    """
    R_p, t_p = _split(T_p)
    R_g, t_g = _split(T_g)
    if joint_kind(kind) == REVOLUTE:
        return rotation_error_deg(R_p, R_g)
    return translation_error(t_p, t_g)


def joint_from_motion(R, t=None, kind: str = REVOLUTE) -> tuple[np.ndarray, np.ndarray, float]:
    """The joint (axis d, origin o, amount) that produces the rigid motion ``x' = R x + t``.

    ``R`` may also be a (4,4) transform (then ``t`` is ignored).

    Revolute: ``d`` and the angle (radians, in [0, pi]) from the rotation vector of ``R``; ``o`` the
    least-squares solution of ``(I - R) o = t`` ((I - R) has rank 2), moved to the point of the
    axis closest to the world origin. Prismatic: ``d = t / ||t||``, ``o = 0``, amount ``||t||``.

    Raises ValueError when the motion does not determine the axis (no rotation for a revolute
    joint, no translation for a prismatic one); callers fall back to the joint's declared axis.
    """
    R, t = _split(R, t)
    kind = joint_kind(kind)
    if kind == REVOLUTE:
        angle = float(np.linalg.norm(Rotation.from_matrix(R).as_rotvec()))
        if angle < 1e-9:
            raise ValueError("the motion has no rotation: a revolute axis is undefined")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        # screw_from_motion solves (I - R) o = t_perp by least squares; the component of t along d
        # lies in the left null space of (I - R), so this is the least-squares solution of
        # (I - R) o = t, and it projects o onto the point closest to the origin.
        d, o, angle, _ = screw_from_motion(T)
        return d, o, angle
    dist = float(np.linalg.norm(t))
    if dist < 1e-12:
        raise ValueError("the motion has no translation: a prismatic axis is undefined")
    return t / dist, np.zeros(3), dist


# ------------------------------------------------------------------------------------- meshes
def sample_surface(mesh, n: int = N_SAMPLES, seed: int = 0) -> np.ndarray:
    """(n,3) points uniform on the surface of ``mesh`` (area-weighted faces, uniform barycentrics).

    The stream is ``numpy.random.default_rng(seed)``, fresh for every mesh: the same mesh with the
    same seed always gives the same points, whatever it is compared with.
    """
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    if len(F) == 0:
        raise ValueError("cannot sample a mesh with no triangles")
    tri = V[F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = float(area.sum())
    if not np.isfinite(total) or total <= 0:
        raise ValueError("cannot sample a mesh of zero surface area")
    rng = np.random.default_rng(seed)
    cdf = np.cumsum(area) / total
    face = np.minimum(np.searchsorted(cdf, rng.random(n), side="right"), len(F) - 1)
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    a = tri[face, 0]
    return a + u[:, None] * (tri[face, 1] - a) + v[:, None] * (tri[face, 2] - a)


def chamfer_points(P: np.ndarray, G: np.ndarray, tree_p: cKDTree | None = None,
                   tree_g: cKDTree | None = None) -> float:
    """Unscaled Chamfer: ``mean_p min_g ||p - g||^2 + mean_g min_p ||g - p||^2`` (scene units^2)."""
    tree_p = cKDTree(P) if tree_p is None else tree_p
    tree_g = cKDTree(G) if tree_g is None else tree_g
    workers = -1 if len(P) + len(G) >= 10_000 else 1  # threads only pay off on big queries
    d_pg, _ = tree_g.query(P, workers=workers)
    d_gp, _ = tree_p.query(G, workers=workers)
    return float(np.mean(d_pg ** 2) + np.mean(d_gp ** 2))


def chamfer_distance(mesh_p, mesh_g, n_samples: int = N_SAMPLES, seed: int = 0) -> float:
    """CD as reported (x1000) between two meshes, ``n_samples`` points on each (see :func:`sample_surface`).

    No component filter here: apply :func:`filter_small_components` to a predicted mesh first.
    """
    return CD_SCALE * chamfer_points(sample_surface(mesh_p, n_samples, seed), sample_surface(mesh_g, n_samples, seed))


def component_labels(mesh) -> np.ndarray:
    """(F,) connected-component id of every face.

    Vertices at identical positions are merged first (PLY files often store each triangle's
    corners separately); faces sharing a vertex are connected.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    if len(F) == 0:
        return np.zeros(0, dtype=np.int64)
    _, merged = np.unique(V, axis=0, return_inverse=True)
    merged = merged.reshape(-1)
    Fm = merged[F]
    rows = np.concatenate([Fm[:, 0], Fm[:, 1]])
    cols = np.concatenate([Fm[:, 1], Fm[:, 2]])
    n = int(merged.max()) + 1
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, vlabel = connected_components(graph, directed=False)
    return vlabel[Fm[:, 0]]


def filter_small_components(mesh, min_fraction: float = MIN_COMPONENT_FRACTION):
    """A copy of ``mesh`` without the connected components whose surface area is below
    ``min_fraction`` (10%) of the largest component's (the peers' clean-up of predicted meshes)."""
    labels = component_labels(mesh)
    out = mesh.copy()
    if len(labels) == 0:
        return out
    area = np.bincount(labels, weights=np.asarray(mesh.area_faces, dtype=np.float64))
    keep = area[labels] >= min_fraction * float(area.max())
    if keep.all():
        return out
    out.update_faces(keep)
    out.remove_unreferenced_vertices()
    return out

