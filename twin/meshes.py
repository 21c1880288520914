"""Mesh utilities shared by reconstruction and export."""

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
