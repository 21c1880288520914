"""Vertex colours as a texture: a per-triangle atlas for formats that colour meshes by image only.

MuJoCo colours a mesh by one material, optionally textured; it ignores vertex colours. So does a
URDF's OBJ + MTL. :func:`vertex_color_atlas` bakes a mesh's vertex colours into an image and gives
every triangle corner a texture coordinate: each triangle owns a square cell of ``cell`` x ``cell``
texels and fills its lower-left half (corners on texel centres, so bilinear filtering inside the
triangle reads its own cell only). Every texel of a cell, inside the triangle or not, holds the
triangle's colour interpolated (clamped to the triangle), so filtering at the edges reads the same
colours. Triangles are laid out in Morton order of their centroids, and cells in Morton order over
the image: a block of neighbouring cells holds neighbouring triangles, so the coarser mipmap levels a
renderer reads for a distant or small object average nearby surface colours, not unrelated ones.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import trimesh

DEFAULT_CELL = 4  # texels per cell edge: 3 corners + interior at 1 texel per few millimetres on scans
MAX_SIZE = 4096  # texels per image edge (GPU texture limits); cells shrink to fit


@dataclass
class Atlas:
    """A baked texture and its coordinates.

    Attributes:
        image: [H, W, 3] uint8 RGB, row 0 at the top.
        uv: [F, 3, 2] texture coordinates of each face's corners, in [0, 1], v up (OBJ's convention).
    """

    image: np.ndarray
    uv: np.ndarray

    @functools.cached_property
    def png(self) -> bytes:
        """The image as a PNG file, encoded once for every format that writes it."""
        from twin.imageio import encode_png

        return encode_png(self.image)


def has_vertex_colors(mesh: trimesh.Trimesh) -> bool:
    """True when the mesh carries vertex colours that vary (one colour everywhere is a flat material)."""
    if mesh.visual.kind != "vertex":
        return False
    vc = np.asarray(mesh.visual.vertex_colors)
    return len(vc) == len(mesh.vertices) and len(vc) > 0 and bool(np.any(vc[:, :3] != vc[0, :3]))


def _morton(ix: np.ndarray, bits: int, dims: int) -> np.ndarray:
    """Interleave the bits of ``dims`` integer coordinates [N, dims] into one Morton code [N]."""
    code = np.zeros(len(ix), np.int64)
    for b in range(bits):
        for d in range(dims):
            code |= ((ix[:, d] >> b) & 1).astype(np.int64) << (b * dims + d)
    return code


def _cell_positions(n: int) -> tuple[np.ndarray, int]:
    """(x, y) of cells 0..n-1 in Morton order over a square grid of side ``side`` (a power of two)."""
    side = 1 << int(np.ceil(np.log2(max(1.0, np.sqrt(n)))))
    k = np.arange(side * side, dtype=np.int64)
    xy = np.zeros((len(k), 2), np.int64)
    for b in range(int(np.log2(side)) + 1):
        xy[:, 0] |= ((k >> (2 * b)) & 1) << b
        xy[:, 1] |= ((k >> (2 * b + 1)) & 1) << b
    return xy[:n], side


def vertex_color_atlas(mesh: trimesh.Trimesh, cell: int = DEFAULT_CELL) -> Atlas:
    """Bake ``mesh``'s vertex colours into a per-triangle atlas (see the module docstring).

    Args:
        mesh: a mesh with vertex colours ([N, 4] uint8), F faces.
        cell: texels per cell edge (>= 2); smaller when the image would exceed ``MAX_SIZE``.
    """
    if not has_vertex_colors(mesh):
        raise ValueError("mesh has no vertex colours to bake")
    faces = np.asarray(mesh.faces, np.int64)
    colors = np.asarray(mesh.visual.vertex_colors, np.float64)[:, :3]
    F = len(faces)
    centroids = np.asarray(mesh.vertices)[faces].mean(1)
    lo, span = centroids.min(0), np.ptp(centroids, 0).max() or 1.0
    grid = np.clip(((centroids - lo) / span * 1023).astype(np.int64), 0, 1023)
    order = np.argsort(_morton(grid, 10, 3), kind="stable")
    xy, side = _cell_positions(F)
    while cell > 2 and side * cell > MAX_SIZE:
        cell -= 1
    size = side * cell
    # Barycentric weights of each texel of a cell [cell, cell, 3]: corners 0, 1, 2 at texel centres
    # (0, 0), (cell-1, 0), (0, cell-1) (x right, y down), clamped into the triangle.
    s, t = np.meshgrid(np.arange(cell) / (cell - 1), np.arange(cell) / (cell - 1))
    over = np.maximum(s + t, 1.0)
    s, t = s / over, t / over
    weights = np.stack([1 - s - t, s, t], -1)
    texels = np.einsum("yxk,fkc->fyxc", weights, colors[faces[order]])  # [F, cell, cell, 3]
    image = np.zeros((side, cell, side, cell, 3), np.float64)
    image[xy[:, 1], :, xy[:, 0]] = texels
    image = image.reshape(size, size, 3)
    corners = np.array([[0.5, 0.5], [cell - 0.5, 0.5], [0.5, cell - 0.5]])  # texel-centre corners, pixels
    px = xy[:, None, :] * cell + corners[None]  # [F, 3, 2] (x, y) in pixels, for faces in `order`
    uv = np.empty((F, 3, 2))
    uv[order, :, 0] = px[..., 0] / size
    uv[order, :, 1] = 1.0 - px[..., 1] / size
    return Atlas(image=np.clip(np.rint(image), 0, 255).astype(np.uint8), uv=uv)
