"""Part meshes from the Gaussians: render each part's median depth and fuse it with a TSDF.

Each part is rendered alone (its hard-assigned Gaussians only, so other parts never occlude it)
from every training camera of the canonical state, and from the other state's cameras moved by the
inverse of the part's motion (the part seen from camera C in the other state is the canonical part
seen from C' = M^-1 C). The median depth, colour and opacity are fused in an open3d VoxelBlockGrid
(the legacy ScalableTSDFVolume returns empty meshes in open3d 0.20), and connected components
smaller than a fraction of the largest are dropped.
"""

from __future__ import annotations

import numpy as np
import torch
import trimesh

from recon.data import TrainView
from recon.gaussians import ArticulatedGaussians
from recon.metrics import filter_small_components
from recon.rasterizer import rasterize
from twin.deps import open3d


def _render_part(model: ArticulatedGaussians, keep: torch.Tensor, viewmat: torch.Tensor, K: torch.Tensor,
                 width: int, height: int):
    with torch.no_grad():
        out = rasterize(model.means[keep], model.quats[keep], model.scales[keep], model.opacities[keep],
                        model.colors[keep], viewmat, K, width, height, median_depth=True)
    return out


def fuse_part_mesh(model: ArticulatedGaussians, part: int, views: dict[str, list[TrainView]], canonical: str,
                   voxel: float, trunc: float, min_component: float = 0.1, other_state: bool = True,
                   ) -> trimesh.Trimesh | None:
    """TSDF-fused mesh of one part in the canonical frame (None if the part has no Gaussians)."""
    o3d = open3d()
    o3c = o3d.core
    keep = model.hard_labels() == part
    if int(keep.sum()) < 10:
        return None
    R, T = model.part_motion()
    M = np.eye(4)
    M[:3, :3] = R[part].detach().cpu().numpy()
    M[:3, 3] = T[part].detach().cpu().numpy()
    vbg = o3d.t.geometry.VoxelBlockGrid(attr_names=("tsdf", "weight", "color"),
                                        attr_dtypes=(o3c.float32, o3c.float32, o3c.float32),
                                        attr_channels=((1), (1), (3)), voxel_size=voxel, block_resolution=16,
                                        block_count=40000, device=o3c.Device("CPU:0"))
    integrated = 0
    for state, vs in views.items():
        if state != canonical and not other_state:
            continue
        for v in vs:
            w2c = v.viewmat.cpu().numpy().astype(np.float64)
            if state != canonical:
                w2c = w2c @ M  # camera of the other state, moved into the canonical frame of this part
            vm = torch.as_tensor(w2c, dtype=torch.float32)
            out = _render_part(model, keep, vm, v.K, v.width, v.height)
            alpha = out.alpha.cpu().numpy()
            depth = out.median_depth.cpu().numpy().astype(np.float32)
            depth[alpha < 0.5] = 0.0
            if not (depth > 0).any():
                continue
            color = (out.features.cpu().numpy() / np.maximum(alpha, 1e-6)[..., None]).clip(0, 1).astype(np.float32)
            d_img = o3d.t.geometry.Image(o3c.Tensor(depth))
            c_img = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(color)))
            K = o3c.Tensor(v.K.cpu().numpy().astype(np.float64))
            E = o3c.Tensor(w2c)
            coords = vbg.compute_unique_block_coordinates(d_img, K, E, depth_scale=1.0, depth_max=20.0,
                                                          trunc_voxel_multiplier=trunc / voxel)
            vbg.integrate(coords, d_img, c_img, K, E, depth_scale=1.0, depth_max=20.0,
                          trunc_voxel_multiplier=trunc / voxel)
            integrated += 1
    if integrated == 0:
        return None
    legacy = vbg.extract_triangle_mesh().to_legacy()
    if len(legacy.triangles) == 0:
        return None
    colors = np.asarray(legacy.vertex_colors) if legacy.has_vertex_colors() else None
    mesh = trimesh.Trimesh(np.asarray(legacy.vertices), np.asarray(legacy.triangles),
                           vertex_colors=None if colors is None else (np.clip(colors, 0, 1) * 255).astype(np.uint8),
                           process=True)
    return filter_small_components(mesh, min_component)
