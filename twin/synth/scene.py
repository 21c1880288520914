"""A room around the object, as real frames show one: the floor it stands on and a box beside it.

`twin synth --scene` adds them to every view's colour and depth (ray-traced analytically: a plane and
an axis-aligned box), leaving the alpha channel the object's own silhouette (ground truth for the
crop that `twin import` runs on recordings without masks). Where the box stands in front of the
object, the object is hidden there (alpha 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.camera import Camera

CHECKER = 0.1  # m: the floor's checker tile
FLOOR_GREYS = (0.32, 0.5)
BOX_COLOUR = (0.2, 0.3, 0.6)


@dataclass
class Scene:
    """What surrounds the object (world frame, z up).

    Attributes:
        floor_z: the floor's height (m); box_lo, box_hi: (3,) corners of the box standing on it (m).
    """

    floor_z: float
    box_lo: np.ndarray
    box_hi: np.ndarray


def make_scene(points: np.ndarray, rng: np.random.Generator) -> Scene:
    """A floor under ``points`` (N,3) (the object in all its states) and a box of 15-30 cm beside it,
    0.2-0.5 m from the object's footprint in a random direction."""
    lo, hi = points.min(0), points.max(0)
    floor = float(lo[2]) - 5e-4
    size = rng.uniform(0.15, 0.3, size=3)
    ang = rng.uniform(0, 2 * np.pi)
    d = np.array([np.cos(ang), np.sin(ang)])
    reach = np.abs(d) @ ((hi - lo)[:2] / 2) + rng.uniform(0.2, 0.5) + size[:2].max() / 2
    c = (lo[:2] + hi[:2]) / 2 + d * reach
    return Scene(floor, np.array([c[0] - size[0] / 2, c[1] - size[1] / 2, floor]),
                 np.array([c[0] + size[0] / 2, c[1] + size[1] / 2, floor + size[2]]))


def _box_depth(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(H,W) z-depth of each ray's first hit on the box (slab test), inf where it misses."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d, (hi - o) / d
    tn = np.nanmax(np.minimum(t1, t2), -1)
    tf = np.nanmin(np.maximum(t1, t2), -1)
    return np.where((tf >= tn) & (tn > 0), tn, np.inf)


def add_scene(scene: Scene, camera: Camera, rgb: np.ndarray, alpha: np.ndarray, depth: np.ndarray):
    """The view's ``rgb`` (H,W,3), ``alpha`` (H,W) and z-depth ``depth`` (H,W, m, 0 = none) with the floor
    and the box drawn wherever they are nearer than the object (or where there is no object)."""
    o, d = camera.pixel_rays()
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = (scene.floor_z - o[..., 2]) / d[..., 2]
    t_floor = np.where(np.isfinite(t_floor) & (t_floor > 0), t_floor, np.inf)
    t_box = _box_depth(o, d, scene.box_lo, scene.box_hi)
    t_obj = np.where((alpha >= 0.5) & (depth > 0), depth, np.inf)
    nearest = np.minimum(np.minimum(t_floor, t_box), t_obj)
    floor_px = np.isfinite(t_floor) & (t_floor <= nearest)
    box_px = np.isfinite(t_box) & (t_box <= nearest) & ~floor_px
    p = o + np.where(floor_px, t_floor, 0.0)[..., None] * d
    tile = (np.floor(p[..., 0] / CHECKER) + np.floor(p[..., 1] / CHECKER)) % 2
    out_rgb = rgb.copy()
    out_rgb[floor_px] = np.asarray(FLOOR_GREYS)[tile[floor_px].astype(int)][:, None]
    out_rgb[box_px] = BOX_COLOUR
    out_depth = depth.copy()
    out_depth[floor_px] = t_floor[floor_px]
    out_depth[box_px] = t_box[box_px]
    out_alpha = np.where(floor_px | box_px, 0.0, alpha).astype(np.float32)
    return out_rgb.astype(np.float32), out_alpha, out_depth.astype(np.float32)
