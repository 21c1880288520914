"""The static body's square frame, and a joint axis snapped onto it.

Furniture is built square: a drawer slides along its cabinet's sides, a door turns about a line
along one of its body's edges. A part's registered axis carries the registration's noise -- a
slide's direction its lateral error over its travel (1.5 mm over a 6 cm slide is 1.4 deg) --
while the body's large flat faces, each fitted to thousands of depth points, fix the directions
of its frame to a few tenths of a degree. So an axis within ``snap_deg`` of a direction of the
frame is taken to be that direction (:func:`recon.refine.register_part` refits the motion under
that constraint); an axis further from all of them (an oblique hinge; a body with no flat faces
has no frame) is kept as measured.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

from recon.pose_pairs import robust_scale, tukey_weights
from twin.geometry import perpendiculars


@dataclass(frozen=True)
class AxisSnap:
    """Settings of the body frame and of snapping axes onto it (``ReconConfig.axis_*``)."""

    snap_deg: float = 2.0  # an axis within this of a frame direction is taken to be it (0: never)
    slide_reach: float = 0.003  # m: a slide within this sideways over its travel of one, too (a short slide's direction is poor)
    face_share: float = 0.03  # a face holds at least this share of the body's (thinned) points
    max_faces: int = 8  # faces looked for, largest first
    square_deg: float = 10.0  # a face whose normal lies within this of a frame direction counts towards it ...
    agree_deg: float = 1.0  # ... and is dropped if, once the frame is fitted, it lies further than this off it
    outline_fill: float = 0.9  # a face's outline is a rectangle where its hull fills this share of the smallest round it
    tries: int = 300  # RANSAC samples per face
    seed: int = 0  # RANSAC's random stream (the frame is the same on every run)


@dataclass(frozen=True)
class Face:
    """A flat face of the body: its unit ``normal`` (3,), the information its points give about the
    normal's tilt (rad^-2, the weaker in-plane direction: spread over noise), and its point count."""

    normal: np.ndarray
    weight: float
    points: int
    outline: np.ndarray | None = None  # (3,) unit, in its plane: an edge of its rectangular outline (:func:`outline`)


def thin(points: np.ndarray, voxel: float) -> np.ndarray:
    """(M,) indices of one point per occupied ``voxel`` (m) cell of the (N,3) ``points``, in their order."""
    if len(points) == 0:
        return np.zeros(0, int)
    _, first = np.unique(np.floor(points / voxel).astype(np.int64), axis=0, return_index=True)
    return np.sort(first)


def faces(points: np.ndarray, eyes: np.ndarray, voxel: float, snap: AxisSnap) -> list[Face]:
    """The flat faces of the body's (N,3) depth points (m), each seen from the camera centre in
    ``eyes`` (N,3) (m), largest first.

    The points are thinned to one per ``voxel`` cell (so a face's share is its area's, not how
    often it was seen); each face is the RANSAC plane with most points within 2 ``voxel`` of it,
    of those the ones seen from its busier side (a thin wall's two faces lie within that band, one
    seen from outside, the other from inside; fitted together, where each was seen tilts the
    plane), refitted by Tukey-weighted least squares (:func:`refit`); they leave the search. A plane
    whose points bow by more than ``voxel`` across it (:func:`bow`: a strip of a round surface,
    which any direction of a cylinder's side would give) is not a face.
    """
    points = np.asarray(points, float)
    keep = thin(points, voxel)
    P, E = points[keep], np.asarray(eyes, float)[keep]
    rng = np.random.default_rng(snap.seed)
    need = max(10, snap.face_share * len(P))
    tol = 2 * voxel
    left = np.ones(len(P), bool)
    out = []
    for _ in range(snap.max_faces):
        Q, QE = P[left], E[left]
        if len(Q) < need:
            break
        n, c = _ransac(Q, tol, snap.tries, rng)
        front = np.sum((QE - Q) * n, 1) > 0
        near = np.abs((Q - c) @ n) < tol
        near &= front if (near & front).sum() >= (near & ~front).sum() else ~front
        if near.sum() < need:
            break
        n, c, weight = refit(Q[near], n, c, voxel / 4)
        left[np.flatnonzero(left)[near & (np.abs((Q - c) @ n) < tol)]] = False
        if bow(Q[near], n, c, tol) <= voxel:
            out.append(Face(n, weight, int(near.sum()), outline(Q[near], n, c, voxel, snap)))
    return out


def outline(X: np.ndarray, n: np.ndarray, c: np.ndarray, voxel: float, snap: AxisSnap) -> np.ndarray | None:
    """Unit (3,) in-plane direction of an edge of the rectangle that outlines the (N,3) points ``X`` of
    a face (unit normal ``n``, point ``c``), or None where their outline is no rectangle (their hull
    fills less than ``snap.outline_fill`` of the smallest rectangle round it: a round top).

    The smallest-area rectangle round their hull gives the edges roughly (to a pixel over the
    face); then a line is fitted to the points within 2 ``voxel`` (m) of each side, twice, and the
    sides' turns, each weighed by its points and length squared, turn the rectangle.
    """
    u, v = perpendiculars(n)
    Y = np.column_stack([(X - c) @ u, (X - c) @ v])
    if len(Y) < 10:
        return None
    try:
        hull = ConvexHull(Y)
    except QhullError:  # all on a line
        return None
    H = Y[hull.vertices]
    edges = np.diff(np.vstack([H, H[:1]]), axis=0)
    best, theta = np.inf, 0.0
    for a in np.arctan2(edges[:, 1], edges[:, 0]):
        rot = _in_axes(H, a)
        area = float(np.prod(rot.max(0) - rot.min(0)))
        if area < best:
            best, theta = area, float(a)
    if hull.volume < snap.outline_fill * best:  # a 2-D hull's volume is its area
        return None
    for _ in range(2):
        rot = _in_axes(Y, theta)
        turns, weights = [], []
        for axis in (0, 1):  # sides across axis 0 (x' = const), then across axis 1
            along = rot[:, 1 - axis]
            for edge in (rot[:, axis].min(), rot[:, axis].max()):
                side = np.abs(rot[:, axis] - edge) < 2 * voxel
                if side.sum() < 10:
                    continue
                t, o = along[side], rot[side, axis]
                slope = np.polyfit(t, o, 1)[0]  # the side's offset across, against where along it
                turns.append(np.arctan(slope) * (1 if axis == 1 else -1))
                weights.append(side.sum() * np.ptp(t) ** 2)
        if not weights:
            break
        theta += float(np.average(turns, weights=weights))
    return np.cos(theta) * u + np.sin(theta) * v


def _in_axes(Y: np.ndarray, a: float) -> np.ndarray:
    """The (N,2) points ``Y`` in the axes turned by ``a`` (rad): their coordinates along
    (cos a, sin a) and (-sin a, cos a)."""
    return Y @ np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def bow(X: np.ndarray, n: np.ndarray, c: np.ndarray, tol: float) -> float:
    """How far (m) the (N,3) points ``X`` near the plane (unit normal ``n``, point ``c``) bow away
    from it: the range (2nd to 98th percentile) over them of the quadratic part of a quadric fitted
    to their offsets within ``tol`` (m) of the plane. About 0 for a flat face however noisy; a
    strip of a cylinder's side bows by about the strip's depth."""
    u, v = perpendiculars(n)
    r = (X - c) @ n
    X, r = X[np.abs(r) < tol], r[np.abs(r) < tol]
    if len(X) < 10:
        return 0.0
    a, b = (X - c) @ u, (X - c) @ v
    A = np.stack([a * a, a * b, b * b, a, b, np.ones_like(a)], 1)
    coef = np.linalg.lstsq(A, r, rcond=None)[0]
    q = A[:, :3] @ coef[:3]
    lo, hi = np.percentile(q, [2, 98])
    return float(hi - lo)


def _ransac(Q: np.ndarray, tol: float, tries: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The unit normal (3,) and a point (3,) of the plane through three of the (N,3) points ``Q``
    that has most of them within ``tol`` (m)."""
    idx = rng.integers(0, len(Q), (tries, 3))
    a, b, c = Q[idx[:, 0]], Q[idx[:, 1]], Q[idx[:, 2]]
    n = np.cross(b - a, c - a)
    size = np.linalg.norm(n, axis=1)
    ok = size > 1e-12
    n, a = n[ok] / size[ok, None], a[ok]
    best, count = 0, -1
    for i in range(0, len(n), 32):  # 32 planes against all points at a time
        hits = (np.abs((Q[None] - a[i:i + 32, None]) @ n[i:i + 32, :, None])[..., 0] < tol).sum(1)
        j = int(np.argmax(hits))
        if hits[j] > count:
            best, count = i + j, int(hits[j])
    return n[best], a[best]


def refit(X: np.ndarray, n: np.ndarray, c: np.ndarray, floor: float, iterations: int = 10) -> tuple[np.ndarray, np.ndarray, float]:
    """The plane of the (N,3) points ``X`` (m) by Tukey-weighted least squares from the plane (unit
    normal ``n``, point ``c``): unit normal (3,), centre (3,), and the normal's information (rad^-2).

    The weights shrink onto the densest sheet: points of a parallel surface close by (a wall's
    other side, a frame's edge) or flying pixels tilt a plain least-squares fit.
    ``floor`` (m): the smallest Tukey scale.
    """
    for _ in range(iterations):
        r = (X - c) @ n
        r = r - np.median(r)
        scale = robust_scale(r, floor)
        w = tukey_weights(r, scale)
        c = (w[:, None] * X).sum(0) / w.sum()
        Y = (X - c) * np.sqrt(w)[:, None]
        vals, vecs = np.linalg.eigh(Y.T @ Y)
        n = vecs[:, 0] * np.sign(vecs[:, 0] @ n or 1.0)
    return n, c, float(vals[1] / (scale / 4.685) ** 2)


def body_frame(found: list[Face], snap: AxisSnap) -> np.ndarray:
    """(K,3) unit directions of the body's square frame from its ``found`` faces.

    The frame is fitted to the faces (:func:`_square_fit`); a face more than ``agree_deg`` off its
    direction is dropped (the worst first) and the frame fitted again, until every face left agrees.
    K = 3 where faces on two square directions agree with it, or where they all lie on one direction
    and two or more of them have rectangular outlines that agree (a window frame's front and back, a
    table's top: the outlines' edges give the other two, :func:`_outlines_edge`); 1 where they all
    lie on one direction and no such outlines say how the frame turns about it; 0 for none.
    """
    frame = _faces_frame(found, snap)
    if len(frame) == 1:
        along = [f for f in found if f.outline is not None
                 and abs(f.normal @ frame[0]) >= np.cos(np.radians(snap.square_deg))]
        edge = _outlines_edge(along, frame[0], snap)
        if edge is not None:
            frame = np.stack([frame[0], edge, np.cross(frame[0], edge)])
    return frame


def _outlines_edge(along: list[Face], n: np.ndarray, snap: AxisSnap) -> np.ndarray | None:
    """Unit (3,) edge direction, square to ``n``, that the outlines of the faces ``along`` it agree
    on: their in-plane angles (modulo a quarter turn) averaged by point count, the one furthest off
    dropped while it lies more than ``agree_deg`` from the mean; None unless two agree (one
    outline alone is one unchecked measurement)."""
    if len(along) < 2:
        return None
    u, v = perpendiculars(n)
    angle = np.array([np.arctan2(f.outline @ v, f.outline @ u) for f in along])
    angle = (angle - angle[0] + np.pi / 4) % (np.pi / 2) - np.pi / 4 + angle[0]  # onto the first's quarter
    weight = np.array([float(f.points) for f in along])
    keep = np.ones(len(along), bool)
    while keep.sum() >= 2:
        mean = float(np.average(angle[keep], weights=weight[keep]))
        off = np.where(keep, np.abs(angle - mean), -1.0)
        worst = int(np.argmax(off))
        if off[worst] <= np.radians(snap.agree_deg):
            return np.cos(mean) * u + np.sin(mean) * v
        keep[worst] = False
    return None


def _faces_frame(found: list[Face], snap: AxisSnap) -> np.ndarray:
    """:func:`body_frame` from the faces' normals alone: (3,3), (1,3) or (0,3)."""
    faces = sorted(found, key=lambda f: -f.weight)
    frame = np.zeros((0, 3))
    while faces:
        frame = _square_fit(faces, snap)
        cos = np.abs(np.array([f.normal for f in faces]) @ frame.T)  # (F,K)
        nearest, off = cos.argmax(1), np.degrees(np.arccos(np.clip(cos.max(1), -1.0, 1.0)))
        square = off <= snap.square_deg  # faces slanted to every direction do not count
        worst = int(np.argmax(np.where(square, off, -1.0)))
        if not square[worst] or off[worst] <= snap.agree_deg:
            if len(frame) == 3 and len(set(nearest[square].tolist())) < 2:
                frame = frame[nearest[square][:1]]
            return frame
        faces.pop(worst)
    return frame


def _square_fit(faces: list[Face], snap: AxisSnap) -> np.ndarray:
    """(3,3) or (1,3): the first face's normal, the first face square to it (within ``square_deg``)
    and their cross product, fitted to every face within ``square_deg`` of one of them, each
    weighed by its information; or, with no face square to the first, the weighted mean of the
    normals along it."""
    d1 = faces[0].normal
    square = [f for f in faces[1:] if abs(f.normal @ d1) < np.sin(np.radians(snap.square_deg))]
    if not square:
        near = [f for f in faces if abs(f.normal @ d1) > np.cos(np.radians(snap.square_deg))]
        mean = sum(f.weight * np.sign(f.normal @ d1) * f.normal for f in near)
        return (mean / np.linalg.norm(mean))[None]
    d2 = square[0].normal - (square[0].normal @ d1) * d1
    d2 /= np.linalg.norm(d2)
    frame = np.stack([d1, d2, np.cross(d1, d2)])
    for _ in range(3):
        seen, basis, weights = [], [], []
        for f in faces:
            cos = frame @ f.normal
            k = int(np.argmax(np.abs(cos)))
            if abs(cos[k]) >= np.cos(np.radians(snap.square_deg)):
                seen.append(np.sign(cos[k]) * f.normal)
                basis.append(np.eye(3)[k])
                weights.append(f.weight)
        # the rotation taking the unit axes onto the faces' normals, weighed by their information
        R = Rotation.align_vectors(np.array(seen), np.array(basis), weights=np.array(weights))[0]
        frame = R.as_matrix().T
    return frame


def nearest_direction(direction: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray | None, float]:
    """The direction of the (K,3) ``frame`` nearest the (3,) ``direction`` (sign taken from it), and
    the angle between them (deg); (None, inf) for an empty frame or a zero direction."""
    size = float(np.linalg.norm(direction))
    if len(frame) == 0 or size < 1e-12:
        return None, float("inf")
    d = direction / size
    cos = frame @ d
    k = int(np.argmax(np.abs(cos)))
    return np.sign(cos[k]) * frame[k], float(np.degrees(np.arccos(min(1.0, abs(cos[k])))))
