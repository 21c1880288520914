"""Mesh utilities shared by model intake, reconstruction and export."""

from __future__ import annotations

from pathlib import Path

import manifold3d as mf
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from twin.deps import open3d
from twin.imageio import write_png
from twin.texture import Atlas


def simplify(mesh: trimesh.Trimesh, max_faces: int, flat_tolerance: float = 0.0) -> trimesh.Trimesh:
    """Quadric-decimate ``mesh`` to at most ``max_faces`` triangles, keeping vertex colours (a copy).

    ``flat_tolerance`` > 0 (m): a closed manifold mesh of more than twice ``max_faces`` is first thinned
    by manifold3d's edge collapses that move its surface by less than that (:func:`collapse_flat`):
    a marching-cubes shell is mostly flat walls tiled with grid-sized triangles, which that removes in
    a fraction of the quadric decimation's ~16 us per input triangle, and it keeps the mesh closed.
    """
    if len(mesh.faces) <= max_faces:
        return mesh.copy()
    if flat_tolerance > 0 and len(mesh.faces) > 2 * max_faces:
        mesh = collapse_flat(mesh, flat_tolerance)
        if len(mesh.faces) <= max_faces:
            return mesh
    o3d = open3d()
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(mesh.vertices, np.float64)),
                                  o3d.utility.Vector3iVector(np.asarray(mesh.faces, np.int32)))
    vc = getattr(mesh.visual, "vertex_colors", None)
    if vc is not None and len(vc) == len(mesh.vertices):
        m.vertex_colors = o3d.utility.Vector3dVector(np.asarray(vc)[:, :3] / 255.0)
    s = m.simplify_quadric_decimation(target_number_of_triangles=int(max_faces))
    s.remove_degenerate_triangles()
    s.remove_unreferenced_vertices()
    colours = (np.clip(np.asarray(s.vertex_colors), 0, 1) * 255).astype(np.uint8) if s.has_vertex_colors() else None
    return trimesh.Trimesh(np.asarray(s.vertices), np.asarray(s.triangles), vertex_colors=colours, process=True)


def collapse_flat(mesh: trimesh.Trimesh, tolerance: float) -> trimesh.Trimesh:
    """``mesh`` with the edges collapsed that move its surface by less than ``tolerance`` (m), by
    manifold3d (which keeps a closed mesh closed and its topology); each output vertex takes the colour
    of the nearest input vertex. A mesh manifold3d does not take as a closed manifold comes back
    unchanged (a copy)."""
    vertices = np.asarray(mesh.vertices, np.float32)
    try:
        solid = mf.Manifold(mf.Mesh(vert_properties=vertices, tri_verts=np.asarray(mesh.faces, np.uint32)))
    except mf.ManifoldError:  # not a closed manifold
        return mesh.copy()
    if solid.is_empty():
        return mesh.copy()
    out = solid.simplify(tolerance).to_mesh()
    v = np.asarray(out.vert_properties, np.float64)[:, :3]
    colours = None
    vc = getattr(mesh.visual, "vertex_colors", None)
    if vc is not None and len(vc) == len(vertices):
        colours = np.asarray(vc)[cKDTree(vertices).query(v.astype(np.float32), workers=-1)[1]]
    return trimesh.Trimesh(v, np.asarray(out.tri_verts, np.int64), vertex_colors=colours, process=False)


MERGE_DIGITS = 5  # vertices closer than 1e-5 m are one vertex (OBJ files split them at every UV seam)


def repaired(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A clean copy of a mesh as real models come: one vertex per position, no duplicated,
    degenerate or unreferenced geometry, and each connected piece consistently wound (a closed
    piece outward). Vertex colours are kept.

    Dataset meshes (PartNet-Mobility's OBJs) repeat every vertex per face, overlap shards, mix
    windings and carry zero-area faces; nothing downstream (components, ray casts, volumes) is
    meaningful before this.
    """
    m = mesh.copy()
    if not hasattr(m.visual, "vertex_colors"):
        m.visual = trimesh.visual.ColorVisuals(m)
    m.merge_vertices(digits_vertex=MERGE_DIGITS, merge_tex=True, merge_norm=True)
    m.update_faces(m.nondegenerate_faces() & m.unique_faces())
    m.remove_unreferenced_vertices()
    trimesh.repair.fix_normals(m, multibody=True)
    return m


def paint(mesh, colour) -> None:
    """Give every vertex of the trimesh ``mesh`` the RGB ``colour`` (floats in [0, 1]), opaque."""
    mesh.visual.vertex_colors = np.tile(np.array([*colour, 1.0]) * 255, (len(mesh.vertices), 1)).astype(np.uint8)


def _lines(fmt: str, rows: np.ndarray) -> str:
    """``fmt`` (one line, ending in a newline) applied to every row of ``rows`` [N, k], in one formatting call."""
    return (fmt * len(rows)) % tuple(rows.ravel().tolist()) if len(rows) else ""


def write_obj(mesh: trimesh.Trimesh, path: Path, atlas: Atlas | None = None) -> None:
    """Wavefront OBJ, full float precision, one object: positions and triangles, and with ``atlas``
    a texture coordinate per face corner, its image beside it (``NAME.png``) and a material file
    (``NAME.mtl``) that names the image, for the readers that take a texture from the MTL."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64) + 1
    parts = [f"# {len(v)} vertices, {len(f)} triangles; metres\n"]
    if atlas is not None:
        parts.append(f"mtllib {path.stem}.mtl\n")
    parts += [f"o {path.stem}\n", _lines("v %.9g %.9g %.9g\n", v)]
    if atlas is None:
        parts.append(_lines("f %d %d %d\n", f))
    else:
        parts += [_lines("vt %.7g %.7g\n", atlas.uv.reshape(-1, 2)), f"usemtl {path.stem}\n"]
        t = np.arange(1, 3 * len(f) + 1).reshape(-1, 3)
        parts.append(_lines("f %d/%d %d/%d %d/%d\n", np.stack([f, t], -1).reshape(-1, 6)))
        write_png(path.with_suffix(".png"), atlas.png)
        path.with_suffix(".mtl").write_text(f"newmtl {path.stem}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\n"
                                            f"map_Kd {path.stem}.png\n")
    path.write_text("".join(parts))
