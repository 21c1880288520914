"""Mesh utilities shared by model intake, reconstruction and export."""

from __future__ import annotations

import numpy as np
import trimesh

from twin.deps import open3d


def simplify(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    """Quadric-decimate ``mesh`` to at most ``max_faces`` triangles, keeping vertex colours (a copy)."""
    if len(mesh.faces) <= max_faces:
        return mesh.copy()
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
