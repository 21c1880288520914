"""Object from scene: a recording without masks shows the floor, the table and the room; keep the object.

Rule, per recording (its own world frame; metres):

1. ``up`` is the cameras' mean up direction (a hand-held or tripod camera is held upright), the
   *gaze point* the least-squares meeting point of their optical axes (the cameras look at the object).
2. The support plane: planes are found by RANSAC on the fused depth (open3d), up to
   ``CropOptions.planes``; the one the object stands on is, of those within ``up_deg`` of level,
   below the gaze point and reaching out beyond what stands on them (footprint ``spread`` x theirs),
   the one with the most points (a floor or a table top fills the frames' lower half). Depth already
   cropped to the object has no such plane and is kept whole.
3. Everything on or under it (within ``plane_tol``) goes; what is left is split into clusters of
   points no further apart than ``cluster_gap`` (DBSCAN), and the object is the biggest cluster that
   comes within ``near_gaze`` x the camera distance of the gaze point (a chair at the image edge is a
   smaller or farther cluster), with every cluster inside its box (its interior, seen through an
   opening, can be apart from its walls).
4. Each view's mask is its depth pixels above the plane that fall in the object's voxels (``voxel``,
   grown by ``cluster_gap``: what a view alone sees at a grazing angle stays), plus the pixels without
   depth that the silhouette encloses (sensor holes); depth outside it is dropped.

Where this rule does not fit (the object on a table with more floor than table top in view, or
touching a wall), give a world box instead (``--bbox``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.capture import View
from twin.deps import open3d
from twin.errors import CaptureError


@dataclass
class CropOptions:
    """Thresholds of the crop (lengths in metres)."""

    voxel: float = 0.01  # the object's occupancy grid and the clouds' sampling
    plane_tol: float = 0.015  # a point this close to the support plane (or under it) is the plane's
    up_deg: float = 25.0  # the support plane is level to within this of the cameras' up
    planes: int = 4  # planes tried, largest first
    cluster_gap: float = 0.04  # points closer than this belong to one cluster
    near_gaze: float = 0.25  # x median camera distance: the object's cluster comes this close to the gaze point
    points_per_view: int = 20000
    spread: float = 1.5  # the support plane's footprint is at least this x that of what stands on it


@dataclass
class CropReport:
    """What :func:`crop_views` found: the support plane (unit normal (3,) pointing up, offset: n.x + offset = 0),
    the object's bounding box (2,3), its share of the depth pixels and the depth noise s (sigma = s z^2, 1/m)
    measured on the plane."""

    plane: tuple[np.ndarray, float] | None
    box: np.ndarray
    kept: float
    noise: float = 0.0

    def summary(self) -> dict:
        return {"support_plane": None if self.plane is None else [*np.round(self.plane[0], 5).tolist(), round(self.plane[1], 5)],
                "object_box_m": np.round(self.box, 4).tolist(), "kept_depth_share": round(self.kept, 4),
                "depth_noise_mm_at_1m": round(1000 * self.noise, 2)}


def gaze_point(c2w: np.ndarray) -> np.ndarray:
    """(3,) the point nearest (least squares) to every camera's optical axis; ``c2w`` (V,4,4) OpenCV."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for T in c2w:
        z = T[:3, 2] / np.linalg.norm(T[:3, 2])
        P = np.eye(3) - np.outer(z, z)
        A += P
        b += P @ T[:3, 3]
    return np.linalg.lstsq(A + 1e-9 * np.eye(3), b, rcond=None)[0]


def _fused(views: list[View], n: int, rng: np.random.Generator) -> np.ndarray:
    out = []
    for v in views:
        pts = v.points()[0]
        if len(pts) > n:
            pts = pts[rng.choice(len(pts), n, replace=False)]
        out.append(pts)
    return np.vstack(out) if out else np.zeros((0, 3))


def support_plane(pc, up: np.ndarray, gaze: np.ndarray, opts: CropOptions, seed: int):
    """(normal (3,) pointing up, offset) of the support plane of the open3d cloud ``pc``, or None."""
    o3d = open3d()
    best, rest = None, pc
    for k in range(opts.planes):
        if len(rest.points) < 100:
            break
        o3d.utility.random.seed(seed + k)
        (a, b, c, d), idx = rest.segment_plane(opts.plane_tol, 3, 1000)
        n = np.array([a, b, c])
        s = np.linalg.norm(n)
        n, d = n / s, d / s
        if n @ up < 0:
            n, d = -n, -d
        level = n @ up >= np.cos(np.radians(opts.up_deg))
        if (level and n @ gaze + d > opts.plane_tol and (best is None or len(idx) > best[2])
                and _spreads_beyond(np.asarray(rest.points), idx, n, d, opts)):
            best = (n, float(d), len(idx))
        rest = rest.select_by_index(idx, invert=True)
    return None if best is None else best[:2]


def _spreads_beyond(P: np.ndarray, idx, n: np.ndarray, d: float, opts: CropOptions) -> bool:
    """A support plane reaches out beyond what stands on it: its points' footprint (5-95 % box in the
    plane) is ``spread`` x the area of the points above it. A shelf or the bottom of a drawer inside the
    object, or the object's own base in depth that is already cropped, does not."""
    e1 = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    on = np.zeros(len(P), bool)
    on[np.asarray(idx, int)] = True
    above = ~on & (P @ n + d > opts.plane_tol)
    if above.sum() < 10:
        return False

    def area(Q):
        uv = np.stack([Q @ e1, Q @ e2], -1)
        lo, hi = np.percentile(uv, [5, 95], axis=0)
        return float(np.prod(hi - lo))

    return area(P[on]) >= opts.spread * area(P[above])


def crop_views(views: list[View], opts: CropOptions | None = None, seed: int = 0,
               file=None) -> tuple[list[View], CropReport]:
    """The recording's views with alpha = the object and depth only on it (see the module docstring).
    ``views``: one recording (train and test), alpha = where depth was measured."""
    o3d = open3d()
    opts = opts or CropOptions()
    rng = np.random.default_rng([seed, 3])
    c2w = np.stack([v.camera.c2w for v in views])
    up = -c2w[:, :3, 1].mean(0)
    up /= np.linalg.norm(up)
    gaze = gaze_point(c2w)
    dist = float(np.median(np.linalg.norm(c2w[:, :3, 3] - gaze, axis=1)))
    pts = _fused(views, opts.points_per_view, rng)
    if len(pts) < 100:
        raise CaptureError(file, "too little depth to find the object in (fewer than 100 points)")
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(opts.voxel)
    plane = support_plane(pc, up, gaze, opts, seed)
    noise = plane_noise(views, plane, opts)
    above = [_above(v, plane, noise, opts) for v in views]
    P = np.vstack([v.points(a)[0][:: max(1, int(a.sum()) // opts.points_per_view)] for v, a in zip(views, above)])
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P)).voxel_down_sample(opts.voxel)
    pc, _ = pc.remove_radius_outlier(4, opts.cluster_gap)  # lone noise points do not bridge clusters
    P = np.asarray(pc.points)
    labels = np.asarray(pc.cluster_dbscan(opts.cluster_gap, 4)) if len(P) else np.zeros(0, int)
    best, size = None, 0
    for k in set(labels.tolist()) - {-1}:
        Q = P[labels == k]
        if np.linalg.norm(Q - gaze, axis=1).min() <= opts.near_gaze * dist and len(Q) > size:
            best, size = Q, len(Q)
    if best is None:
        raise CaptureError(file, "no object found where the cameras look: nothing stands on the support plane "
                                 "near their gaze point (give --bbox)")
    lo, hi = best.min(0) - opts.cluster_gap, best.max(0) + opts.cluster_gap
    inner = [P[labels == k] for k in set(labels.tolist()) - {-1}]
    best = np.vstack([best] + [Q for Q in inner if np.all((Q >= lo) & (Q <= hi)) and len(Q) != size])
    grid = Occupancy(best, opts.voxel, opts.cluster_gap)
    out = [_masked(v, grid, a) for v, a in zip(views, above)]
    kept = sum(int((o.depth > 0).sum()) for o in out) / max(1, sum(int((v.depth > 0).sum()) for v in views))
    return out, CropReport(plane, np.stack([best.min(0), best.max(0)]), kept, noise)


def plane_noise(views: list[View], plane, opts: CropOptions) -> float:
    """The depth noise ``s`` (1/m) of the recording, sigma(z) = s z^2, from the support plane's points:
    the robust spread of their distances to the plane over their squared depth."""
    if plane is None:
        return 0.0
    r, z = [], []
    for v in views:
        pts, pix = v.points()
        d = pts @ plane[0] + plane[1]
        near = np.abs(d) < 4 * opts.plane_tol
        r.append(d[near])
        z.append(v.depth[pix[near, 0], pix[near, 1]])
    r, z = np.concatenate(r), np.concatenate(z)
    if len(r) < 100:
        return 0.0
    return float(1.4826 * np.median(np.abs(r) / np.maximum(z, 0.1) ** 2))


def _above(v: View, plane, noise: float, opts: CropOptions) -> np.ndarray:
    """(H,W) bool: depth pixels above the support plane by ``plane_tol`` and three noise stds at their depth."""
    ok = v.depth > 0
    if plane is None:
        return ok
    pts, pix = v.points()
    z = v.depth[pix[:, 0], pix[:, 1]]
    keep = pts @ plane[0] + plane[1] > opts.plane_tol + 3 * noise * z ** 2
    out = np.zeros_like(ok)
    out[pix[keep, 0], pix[keep, 1]] = True
    return out


class Occupancy:
    """The voxels (edge ``voxel`` m) of ``points`` (N,3), grown by ``grow`` m: the object's space."""

    def __init__(self, points: np.ndarray, voxel: float, grow: float):
        from scipy.ndimage import binary_dilation

        r = int(np.ceil(grow / voxel))
        self.voxel, self.lo = voxel, points.min(0) - (r + 1) * voxel
        cells = np.floor((points - self.lo) / voxel).astype(np.int64)
        self.grid = np.zeros(cells.max(0) + r + 2, bool)
        self.grid[tuple(cells.T)] = True
        i, j, k = np.mgrid[-r:r + 1, -r:r + 1, -r:r + 1]
        self.grid = binary_dilation(self.grid, i * i + j * j + k * k <= r * r)

    def contains(self, x: np.ndarray) -> np.ndarray:
        """(N,) bool for points ``x`` (N,3)."""
        c = np.floor((x - self.lo) / self.voxel).astype(np.int64)
        ok = np.all((c >= 0) & (c < self.grid.shape), axis=1)
        out = np.zeros(len(x), bool)
        out[ok] = self.grid[tuple(c[ok].T)]
        return out


def _masked(v: View, grid: Occupancy, above: np.ndarray) -> View:
    """The view with alpha = its depth pixels in the object's space ``grid`` (and ``above`` the plane), plus
    the pixels without depth that the object's silhouette encloses (sensor holes, not background)."""
    import cv2

    pts, pix = v.points(above)
    inside = grid.contains(pts)
    mask = np.zeros(v.depth.shape, np.uint8)
    mask[pix[inside, 0], pix[inside, 1]] = 1
    # Pixels without depth that are not reached from the image border through other such pixels or
    # background are enclosed by the object: holes in its depth.
    free = ((mask == 0) & (v.depth <= 0)).astype(np.uint8)
    n, comp = cv2.connectedComponents(free, connectivity=4)
    border = np.unique(np.concatenate([comp[0], comp[-1], comp[:, 0], comp[:, -1]]))
    enclosed = (free > 0) & ~np.isin(comp, border)
    mask = (mask > 0) | enclosed
    depth = np.where(mask, v.depth, 0.0).astype(np.float32)
    return View(name=v.name, state=v.state, split=v.split, camera=v.camera, rgb=v.rgb,
                alpha=mask.astype(np.float32), depth=depth, labels=v.labels, path=v.path)
