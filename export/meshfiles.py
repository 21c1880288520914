"""Mesh files the writers put beside an asset, with safe and unique names."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from export.asset import Asset, LinkSpec
from twin.names import safe_name


def write_obj(mesh: trimesh.Trimesh, path: Path) -> None:
    """Plain Wavefront OBJ (positions and triangles only), full float precision, one object."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64) + 1
    lines = [f"# {len(v)} vertices, {len(f)} triangles; metres\n", f"o {path.stem}\n"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in v]
    lines += [f"f {a} {b} {c}\n" for a, b, c in f]
    path.write_text("".join(lines))


def visual_file(link: LinkSpec) -> str:
    return f"{safe_name(link.name)}_visual.obj"


def collision_files(link: LinkSpec) -> list[str]:
    return [f"{safe_name(link.name)}_collision_{k}.obj" for k in range(len(link.collision))]


def write_meshes(asset: Asset, folder: Path) -> None:
    """Every link's visual mesh and convex pieces as OBJ files in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for link in asset.links:
        write_obj(link.visual, folder / visual_file(link))
        for piece, fname in zip(link.collision, collision_files(link)):
            write_obj(piece, folder / fname)
