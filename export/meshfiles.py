"""Mesh files the writers put beside an asset, with safe and unique names."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from export.asset import Asset, LinkSpec
from export.texture import Atlas
from twin.imageio import write_png
from twin.names import safe_name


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


def visual_file(link: LinkSpec) -> str:
    return f"{safe_name(link.name)}_visual.obj"


def texture_file(link: LinkSpec) -> str | None:
    """The visual mesh's texture image beside it, or None for a link without one."""
    return None if link.texture is None else f"{safe_name(link.name)}_visual.png"


def collision_files(link: LinkSpec) -> list[str]:
    return [f"{safe_name(link.name)}_collision_{k}.obj" for k in range(len(link.collision))]


def write_meshes(asset: Asset, folder: Path, visual: bool = True) -> None:
    """Every link's visual mesh (unless not ``visual``) and convex pieces as OBJ files in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for link in asset.links:
        if visual:
            write_obj(link.visual, folder / visual_file(link), link.texture)
        for piece, fname in zip(link.collision, collision_files(link)):
            write_obj(piece, folder / fname)
