"""Rigid-transform helpers shared by every module (numpy, float64, metres and radians).

Conventions: 4x4 homogeneous matrices act on column vectors, ``x' = T @ [x, 1]``. Quaternions are
``(w, x, y, z)`` (USD's and MuJoCo's order), unit norm.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def rotation_about_axis(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3,3) rotation by ``angle`` radians about the unit vector ``axis`` (right-hand rule)."""
    axis = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * float(angle)).as_matrix()


def perpendiculars(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two (3,) unit vectors square to the (3,) ``axis`` and to each other (``axis``, u, v right-handed
    for a unit ``axis``)."""
    axis = np.asarray(axis, dtype=np.float64)
    u = np.cross(axis, np.eye(3)[int(np.argmin(np.abs(axis)))])
    u /= np.linalg.norm(u)
    return u, np.cross(axis / np.linalg.norm(axis), u)


def make_transform(R: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
    """(4,4) from a (3,3) rotation and a (3,) translation (either may be omitted)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def joint_motion(kind: str, origin: np.ndarray, axis: np.ndarray, q: float) -> np.ndarray:
    """(4,4) world-frame motion of a 1-DoF joint at value ``q``.

    Revolute: rotation by ``q`` radians about the line through ``origin`` along ``axis``.
    Prismatic: translation by ``q`` metres along ``axis``. Fixed: identity.
    """
    if kind == "revolute":
        R = rotation_about_axis(axis, q)
        origin = np.asarray(origin, dtype=np.float64)
        return make_transform(R, origin - R @ origin)
    if kind == "prismatic":
        axis = np.asarray(axis, dtype=np.float64)
        return make_transform(None, axis / np.linalg.norm(axis) * float(q))
    if kind == "fixed":
        return np.eye(4)
    raise ValueError(f"unknown joint type {kind!r}; expected revolute, prismatic or fixed")


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4,4) transform to (N,3) points."""
    points = np.asarray(points, dtype=np.float64)
    return points @ T[:3, :3].T + T[:3, 3]


def furthest_move(A: np.ndarray, B: np.ndarray, points: np.ndarray) -> float:
    """The furthest (m) any of the (N,3) ``points`` lands apart under the (4,4) transforms ``A`` and ``B``."""
    D = A - B
    return float(np.linalg.norm(np.asarray(points, np.float64) @ D[:3, :3].T + D[:3, 3], axis=1).max())


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (4,4) transform."""
    R, t = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -R.T @ t)


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of a (3,3) rotation, with w >= 0."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return q if q[0] >= 0 else -q


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3,3) the smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = np.linalg.norm(v)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # Opposite vectors: rotate by pi about any axis perpendicular to a.
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return rotation_about_axis(perp, np.pi)
    return rotation_about_axis(v / s, np.arctan2(s, c))


def screw_from_motion(T: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Decompose a rigid motion into a screw: (axis d, point o on the axis, angle, translation along d).

    ``o`` solves ``(I - R) o = t_perp`` by least squares ((I - R) has rank 2) and is moved to the
    point of the axis closest to the world origin. For a pure translation (angle ~ 0), ``d`` is the
    translation direction and ``o`` is zero.
    """
    R, t = T[:3, :3], T[:3, 3]
    rotvec = Rotation.from_matrix(R).as_rotvec()
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-9:
        dist = float(np.linalg.norm(t))
        d = t / dist if dist > 1e-12 else np.array([0.0, 0.0, 1.0])
        return d, np.zeros(3), 0.0, dist
    d = rotvec / angle
    along = float(d @ t)
    t_perp = t - along * d
    o = np.linalg.lstsq(np.eye(3) - R, t_perp, rcond=None)[0]
    o = o - (o @ d) * d
    return d, o, angle, along


def geodesic_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle in radians of the relative rotation ``Ra Rb^T`` (0..pi)."""
    c = (np.trace(Ra @ Rb.T) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def hinge_line_reach(point: np.ndarray, direction: np.ndarray, child: np.ndarray, parent: np.ndarray,
                     samples: int = 64, along: str = "nearest") -> tuple[float, float]:
    """How a turn's line sits on an object: (distance (m) from the line, where it spans the (N,3)
    ``child`` points, to the (K,3) ``parent`` points -- at the line's nearest point (``along="nearest"``:
    attached somewhere) or the median over its length (``"median"``: attached along it, as a hinge
    is); the child's swing radius (m), its furthest point from the line). The line passes through
    ``point`` along ``direction``."""
    from scipy.spatial import cKDTree

    u = np.asarray(direction, float) / np.linalg.norm(direction)
    rel = np.asarray(child, float) - point
    s = rel @ u
    radius = float(np.linalg.norm(rel - np.outer(s, u), axis=1).max())
    line = point + np.linspace(s.min(), s.max(), samples)[:, None] * u
    d = cKDTree(parent).query(line)[0]
    return float(d.min() if along == "nearest" else np.median(d)), radius
