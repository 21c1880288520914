"""Part meshes: every part's observed surface, gathered from all views of both states into the
part's canonical frame, meshed as a thin closed shell around those points.

Where the points come from (``source``):

* ``"capture"`` (default): the captured depth of the pixels that the part labels (the masks the
  training consumed: the capture's, or the part-discovery step's) give to the part, in both states,
  each other-state view moved by the inverse of the part's estimated motion (a part seen from
  camera C in the other state is the canonical part seen from C M_p, M_p the canonical -> other
  motion). The Gaussians decide the motions and hence the joints; the sensor decides the surface.
* ``"gaussians"``: the paper's route, the median depth of the whole model rendered (hard
  assignment, at each camera's state) at every training camera, split by the rendered part labels.
  At our CPU resolution (128 px) the rendered depth misses the captured one by 6-7 mm (median) and
  more than 2 cm at the 90th percentile, and the other-state-only surfaces (a drawer's inside) are
  covered by few Gaussians, so this route scores several times the CD of ``"capture"``
  (docs/reconstruction.md).

Why a shell and not a TSDF of the depth maps: the parts are thin-walled (1-3 cm) and seen from
both sides. A TSDF whose truncation is wider than a wall averages the two sides' signed distances
to a constant and the wall vanishes (a drawer lost a third of the surface the capture showed);
one narrow enough for the walls tears apart on 128 px depth, where one pixel covers 1-1.5 cm.
Here the signed field is the distance to the nearest observed point minus ``radius``: its zero set
is a closed surface ``radius`` outside the observed one, whatever the wall thickness, watertight
(which the export's convex decomposition and mass properties want), and extracted by open3d's
marching cubes (a VoxelBlockGrid over the blocks near the points only). Each depth map is first
upsampled so that the points are denser than the shell is thick. Connected components smaller than
a fraction of the largest are dropped.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from recon.data import TrainView
from recon.gaussians import ArticulatedGaussians
from recon.metrics import filter_small_components
from recon.rasterizer import rasterize
from twin.camera import Camera
from twin.deps import open3d
from twin.geometry import invert, make_transform

SOURCES = ("capture", "gaussians")
MIN_ALPHA = 0.5  # rendered pixels with less accumulated opacity are background
MIN_LABEL_SHARE = 0.75  # share of a rendered pixel's opacity its part must carry (boundary pixels mix)
BLOCK = 8  # voxels per block edge of the VoxelBlockGrid


def render_part_depths(model: ArticulatedGaussians, view: TrainView, other_state: bool
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The full model at ``view``'s state, rendered at its camera.

    Returns:
        depth: [H, W] median depth (m), 0 where the pixel is background or mixes parts.
        labels: [H, W] int part id of the pixel (-1 where depth is 0).
        color: [H, W, 3] colour in [0, 1].
    """
    labels = model.hard_labels()
    with torch.no_grad():
        means, quats = model.posed(other_state, mode="hard")
        onehot = torch.nn.functional.one_hot(labels, model.n_parts).to(model.colors.dtype)
        out = rasterize(means, quats, model.scales, model.opacities, torch.cat([model.colors, onehot], dim=-1),
                        view.viewmat, view.K, view.width, view.height, median_depth=True)
    alpha = out.alpha.cpu().numpy()
    f = out.features.cpu().numpy()
    share = f[..., 3:] / np.maximum(alpha, 1e-6)[..., None]
    ok = (alpha >= MIN_ALPHA) & (share.max(-1) >= MIN_LABEL_SHARE)
    depth = np.where(ok, out.median_depth.cpu().numpy(), 0.0).astype(np.float32)
    color = (f[..., :3] / np.maximum(alpha, 1e-6)[..., None]).clip(0, 1).astype(np.float32)
    return depth, np.where(ok, share.argmax(-1), -1), color


def upsample_depth(depth: np.ndarray, labels: np.ndarray, color: np.ndarray, K: np.ndarray, factor: int,
                   max_jump: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A labelled depth map ``factor`` times finer: bilinear inside smooth patches, none elsewhere.

    A fine pixel takes the label of its nearest coarse pixel. Its depth is bilinear in its four
    surrounding coarse pixels when all four have depth and that label and lie within ``max_jump``
    (m) of each other, so never across a depth edge or the boundary between parts; otherwise it has
    no depth (0). Filling it with its nearest coarse pixel's depth would replicate that pixel as a
    fronto-parallel facet of its footprint: off a slanted surface by up to half the footprint times
    the slope, in front of it as often as behind, and a shell built around the points bulges out by
    that much along every edge. The coarse pixels themselves are exact samples; :func:`part_points`
    back-projects them beside the fine ones.

    Args:
        depth: [H, W] metres, 0 = none. labels: [H, W] int part ids, -1 = none. color: [H, W, 3]. K: [3, 3].
    Returns:
        depth [fH, fW], labels [fH, fW], color [fH, fW, 3] (nearest), K [3, 3] scaled (pixel
        centres at j + 0.5 stay aligned).
    """
    if factor <= 1:
        return depth, labels, color, K
    h, w = depth.shape

    def coords(n):  # fine pixel centre -> coarse continuous index (coarse centres at integers)
        x = (np.arange(n * factor) + 0.5) / factor - 0.5
        i0 = np.clip(np.floor(x).astype(int), 0, n - 1)
        i1 = np.clip(i0 + 1, 0, n - 1)
        return i0, i1, np.clip(x - i0, 0.0, 1.0), np.clip(np.rint(x).astype(int), 0, n - 1)

    r0, r1, fr, rn = coords(h)
    c0, c1, fc, cn = coords(w)
    corners = [np.ix_(r0, c0), np.ix_(r0, c1), np.ix_(r1, c0), np.ix_(r1, c1)]
    nearest = np.ix_(rn, cn)
    lab = labels[nearest]
    d00, d01, d10, d11 = (depth[c] for c in corners)
    stack = np.stack([d00, d01, d10, d11])
    same = np.stack([labels[c] == lab for c in corners]).all(0)
    ok = same & (lab >= 0) & (stack > 0).all(0) & (stack.max(0) - stack.min(0) < max_jump)
    wr, wc = fr[:, None], fc[None, :]
    lin = (d00 * (1 - wr) * (1 - wc) + d01 * (1 - wr) * wc + d10 * wr * (1 - wc) + d11 * wr * wc)
    K2 = K.astype(np.float64).copy()
    K2[:2] *= factor
    return np.where(ok, lin, 0.0).astype(np.float32), lab, color[nearest], K2


def _cell_keys(cells: np.ndarray) -> np.ndarray:
    """[M] int64 keys of [M,3] integer cell coordinates (|coordinate| < 2^20)."""
    c = cells.astype(np.int64) + (1 << 20)
    return (c[:, 0] << 42) | (c[:, 1] << 21) | c[:, 2]


def _thin(points: np.ndarray, colors: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Average of the points (and colours) in each cubic cell of edge ``cell`` (m)."""
    _, inv, counts = np.unique(_cell_keys(np.floor(points / cell)), return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    mean = [np.stack([np.bincount(inv, a[:, k], len(counts)) for k in range(3)], -1) / counts[:, None]
            for a in (points, colors)]
    return mean[0], mean[1]


def shell_mesh(points: np.ndarray, colors: np.ndarray, voxel: float, radius: float,
               min_component: float = 0.1) -> trimesh.Trimesh | None:
    """A closed surface ``radius`` (m) outside a point set, on a ``voxel`` (m) grid, with colour.

    Args:
        points: [M, 3] metres. colors: [M, 3] in [0, 1].
    """
    if len(points) < 10:
        return None
    o3d = open3d()
    o3c = o3d.core
    band = radius + 2 * voxel
    block = voxel * BLOCK
    if band >= block:
        raise ValueError(f"shell radius {radius} m too large for blocks of {block} m")
    cells = np.floor(points / block).astype(np.int64)
    _, first = np.unique(_cell_keys(cells), return_index=True)
    near = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])
    grown = (cells[first][:, None, :] + near[None]).reshape(-1, 3)
    _, first = np.unique(_cell_keys(grown), return_index=True)
    keys = grown[first].astype(np.int32)
    grid = o3d.t.geometry.VoxelBlockGrid(attr_names=("tsdf", "weight", "color"),
                                         attr_dtypes=(o3c.float32, o3c.float32, o3c.float32),
                                         attr_channels=((1), (1), (3)), voxel_size=voxel, block_resolution=BLOCK,
                                         block_count=len(keys) + 16, device=o3c.Device("CPU:0"))
    grid.hashmap().activate(o3c.Tensor(keys))
    coords, index = grid.voxel_coordinates_and_flattened_indices()
    coords, index = coords.numpy(), index.numpy()
    dist, nearest = cKDTree(points).query(coords, distance_upper_bound=band, workers=-1)
    found = np.isfinite(dist)
    n_vox = grid.attribute("tsdf").reshape((-1, 1)).shape[0]
    tsdf = np.ones((n_vox, 1), np.float32)
    tsdf[index[found], 0] = np.clip((dist[found] - radius) / (2 * voxel), -1, 1)
    weight = np.zeros((n_vox, 1), np.float32)
    weight[index] = 1.0
    color = np.zeros((n_vox, 3), np.float32)
    color[index[found]] = 255.0 * colors[nearest[found]]  # the grid keeps colour in 0-255 (extraction divides by 255)
    grid.attribute("tsdf").reshape((-1, 1))[:] = o3c.Tensor(tsdf)
    grid.attribute("weight").reshape((-1, 1))[:] = o3c.Tensor(weight)
    grid.attribute("color").reshape((-1, 3))[:] = o3c.Tensor(color)
    legacy = grid.extract_triangle_mesh(weight_threshold=0.5).to_legacy()
    if len(legacy.triangles) == 0:
        return None
    vcol = np.asarray(legacy.vertex_colors) if legacy.has_vertex_colors() else None
    mesh = trimesh.Trimesh(np.asarray(legacy.vertices), np.asarray(legacy.triangles),
                           vertex_colors=None if vcol is None else (np.clip(vcol, 0, 1) * 255).astype(np.uint8),
                           process=True)
    return filter_small_components(mesh, min_component)


def observed_surface(shell: trimesh.Trimesh, radius: float) -> trimesh.Trimesh:
    """The visual surface of a part: its shell (:func:`shell_mesh`) moved ``radius`` (m) inward.

    The shell's zero set is at distance ``radius`` from the nearest observed point and its normal is
    the distance field's gradient, so each vertex moved ``radius`` against its normal lands on the
    observed surface (the captured depth), where the camera saw it; a wall seen from both sides
    becomes its two faces. Same vertices (and colours) and triangles; it may self-intersect where
    the shell is curved tighter than ``radius``, harmless for rendering, which is all it is for
    (collision and mass keep the closed shell).
    """
    v = np.asarray(shell.vertices) - radius * np.asarray(shell.vertex_normals)
    return trimesh.Trimesh(v, np.asarray(shell.faces), vertex_colors=shell.visual.vertex_colors, process=False)


class LabelSupport:
    """Which labelled pixels the trained model backs: a pixel labelled part p is kept when a
    Gaussian of p (hard labels, posed at the pixel's state) lies within ``radius`` (m) of its
    back-projected point, or no Gaussian of another part does.

    Input labels from part discovery are wrong on a fraction of a percent of pixels, and a
    mesh takes every pixel its label gives it: a door pixel labelled base puts a patch of door
    onto the base's mesh. The Gaussians' labels are fitted to all views at once, so a label that
    a few views get wrong is outvoted there. Only a contradiction removes a pixel -- no
    Gaussian of its part near it and one of another part there -- not a sparse cover: a
    drawer's inside, seen in one state only, may have no Gaussian of any part within ``radius``.
    """

    def __init__(self, model: ArticulatedGaussians, radius: float):
        self.radius = radius
        labels = model.hard_labels().cpu().numpy()
        self.trees = {}
        for moved in (False, True):
            with torch.no_grad():
                means = model.posed(moved, mode="hard")[0].cpu().numpy()
            self.trees[moved] = [cKDTree(means[labels == p]) if (labels == p).any() else None
                                 for p in range(model.n_parts)]

    def filter(self, view: TrainView, depth: np.ndarray, labels: np.ndarray, moved: bool) -> np.ndarray:
        """[H, W] labels with the unsupported pixels set to -1 (``depth`` [H, W] m at ``view``)."""
        out = labels.copy()
        for p in np.unique(labels[labels >= 0]):
            tree = self.trees[moved][p]
            if tree is None:
                out[labels == p] = -1
                continue
            pts, pix = view.camera.backproject(depth, labels == p)
            d, _ = tree.query(pts, distance_upper_bound=self.radius)
            bad = ~np.isfinite(d)
            # Removed only where another part's Gaussians lie instead: a drawer's inside, which few
            # Gaussians of any part cover, is not contradicted by their absence (storage 4p: dropping
            # those pixels took the drawers' insides off their meshes, CD-m 0.38 -> 1.55).
            if bad.any():
                other = [np.isfinite(t.query(pts[bad], distance_upper_bound=self.radius)[0])
                         for q, t in enumerate(self.trees[moved]) if q != p and t is not None]
                bad[bad] = np.any(other, 0) if other else False
            out[pix[bad, 0], pix[bad, 1]] = -1
        return out


def part_points(model: ArticulatedGaussians, views: dict[str, list[TrainView]], canonical: str, source: str,
                other_state: bool = True, upsample: int = 4, max_jump: float = 0.1, support: float = 0.0,
                ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every part's observed surface points [M,3] (canonical frame, m) and colours [M,3].

    With ``source="capture"`` the part labels are the views' own (``TrainView.labels``), not the
    rendered ones: where the model renders a surface off the captured one (a drawer's inside, seen
    only in the other state and covered by few Gaussians) its labels are least trustworthy, and
    those were the very surfaces the meshes lacked. ``support`` > 0 (m): keep only the pixels
    whose label the model backs within that distance (:class:`LabelSupport`)."""
    if source not in SOURCES:
        raise ValueError(f"mesh source must be one of {SOURCES}, not {source!r}")
    R, T = model.part_motion()
    R, T = R.detach().cpu().numpy(), T.detach().cpu().numpy()
    motions = [make_transform(R[p], T[p]) for p in range(model.n_parts)]
    check = LabelSupport(model, support) if support > 0 and source == "capture" else None
    pts: list[list[np.ndarray]] = [[] for _ in range(model.n_parts)]
    cols: list[list[np.ndarray]] = [[] for _ in range(model.n_parts)]
    for state, vs in views.items():
        moved = state != canonical
        if moved and not other_state:
            continue
        for v in vs:
            if source == "capture":
                depth = v.depth.cpu().numpy().astype(np.float32)
                lab = np.where(depth > 0, v.labels.cpu().numpy(), -1)
                color = v.rgb.cpu().numpy().astype(np.float32)
                if check is not None:
                    lab = check.filter(v, depth, lab, moved)
            else:
                depth, lab, color = render_part_depths(model, v, moved)
            K = v.K.cpu().numpy()
            w2c = v.viewmat.cpu().numpy().astype(np.float64)
            # The pixels as measured, and (upsample > 1) the bilinear fill between them.
            maps = [(depth, lab, color, K)]
            if upsample > 1:
                maps.append(upsample_depth(depth, lab, color, K, upsample, max_jump))
            for d, lb, col, Km in maps:
                for p in np.unique(lb[(lb >= 0) & (d > 0)]):
                    cam = Camera(Km, invert(w2c @ motions[p] if moved else w2c), lb.shape[1], lb.shape[0])
                    P, pix = cam.backproject(d, (lb == p) & (d > 0))
                    pts[p].append(P)
                    cols[p].append(col[pix[:, 0], pix[:, 1]])
    return [(np.concatenate(pts[p]) if pts[p] else np.zeros((0, 3)),
             np.concatenate(cols[p]) if cols[p] else np.zeros((0, 3))) for p in range(model.n_parts)]


def fuse_part_meshes(model: ArticulatedGaussians, views: dict[str, list[TrainView]], canonical: str,
                     voxel: float, radius: float, min_component: float = 0.1, other_state: bool = True,
                     source: str = "capture", upsample: int = 4, support: float = 0.0, max_cells: int = 0,
                     ) -> list[trimesh.Trimesh | None]:
    """The mesh of every part in its canonical frame, indexed by part id (None: no surface).

    Args:
        voxel: grid of the signed field (m). radius: shell offset from the observed surface (m).
        min_component: drop connected components below this fraction of the largest's area.
        other_state: also use the other state's views (else the canonical state's only).
        source, upsample, support: see :func:`part_points`.
        max_cells: a part with more surface cells than this gets a coarser grid (:func:`part_voxel`).
    """
    out = []
    for P, C in part_points(model, views, canonical, source, other_state, upsample, support=support):
        v = voxel
        if len(P):
            thin = _thin(P, C, voxel / 2)
            v = part_voxel(len(thin[0]), voxel, max_cells, radius)
            P, C = thin if v == voxel else _thin(*thin, v / 2)  # the fine cells' means, fewer than the points
        out.append(shell_mesh(P, C, v, radius, min_component))
    return out


def part_voxel(cells: int, voxel: float, max_cells: int, radius: float) -> float:
    """The grid (m) of a part whose observed surface fills ``cells`` cells of ``voxel / 2``: ``voxel``, or
    coarser so that it fills ``max_cells`` (0: no bound), but never coarser than the shell ``radius``.

    A shell has about 1-2 triangles per such cell and quadric decimation costs ~16 us per triangle, so
    the bound keeps a large part's shell and its decimation from growing with its area. The shell is
    the zero set of (distance to the points - radius), negative only in a slab 2 x radius thick around
    the surface: a grid spacing near that thickness leaves grid lines with no sample inside the slab,
    and the surface falls apart; at most the radius keeps two samples in it."""
    if max_cells <= 0 or cells <= max_cells:
        return voxel
    return max(voxel, min(voxel * math.sqrt(cells / max_cells), radius))
