"""Carving results cached by everything they depend on, beside the CoACD cache.

Carving (:func:`export.asset._carve_overlaps`) cuts every pair of parts' convex pieces at many
relative poses and takes seconds to tens of seconds on a reconstructed twin; its result depends only
on the pieces, the part tree, the relative poses and the clearances, so an export of an unchanged
twin reads it back. The key hashes those inputs and :data:`VERSION` (raise it when the carving
rules change).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import trimesh

VERSION = 1


def carve_key(pieces: dict[str, list[trimesh.Trimesh]], parent_of: dict[str, str], poses: list,
              settings: dict) -> str:
    """Hash of the inputs of a carving: each part's pieces (in part order), the tree, the relative
    poses (any nesting of 4x4 arrays) and the settings (JSON-serialisable)."""
    h = hashlib.sha256(f"carve-{VERSION}".encode())
    for name, hulls in pieces.items():
        h.update(f"{name}|{parent_of.get(name)}|{len(hulls)}".encode())
        for p in hulls:
            h.update(np.ascontiguousarray(p.vertices, np.float64).tobytes())
            h.update(np.ascontiguousarray(p.faces, np.int64).tobytes())
    h.update(np.round(np.asarray(poses, np.float64), 9).tobytes())
    h.update(json.dumps(settings, sort_keys=True).encode())
    return h.hexdigest()[:32]


def path_for(cache_dir: Path | None, key: str) -> Path | None:
    return None if cache_dir is None else Path(cache_dir) / f"carve-{key}.npz"


def load(path: Path | None) -> tuple[dict[str, list[trimesh.Trimesh]], list[str]] | None:
    """The cached pieces per part and the carving notes, or None (absent or unreadable: recomputed)."""
    from export.collision import load_pieces

    if path is None or not path.exists():
        return None
    try:
        flat, extra = load_pieces(path)
        index = json.loads(str(extra["index"]))
        return {name: [flat[k] for k in ks] for name, ks in index["pieces"].items()}, list(index["notes"])
    except Exception:  # noqa: BLE001 - a corrupt entry is recomputed
        return None


def store(path: Path | None, pieces: dict[str, list[trimesh.Trimesh]], notes: list[str]) -> None:
    """Write the entry (atomically, :func:`export.collision.save_pieces`)."""
    from export.collision import save_pieces

    if path is None:
        return
    flat, index = [], {"pieces": {}, "notes": notes}
    for name, hulls in pieces.items():
        index["pieces"][name] = list(range(len(flat), len(flat) + len(hulls)))
        flat += hulls
    save_pieces(path, flat, index=json.dumps(index))
