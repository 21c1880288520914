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
import os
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
    if path is None or not path.exists():
        return None
    try:
        data = np.load(path)
        index = json.loads(str(data["index"]))
        pieces = {name: [trimesh.Trimesh(data[f"v{k}"], data[f"f{k}"], process=False) for k in ks]
                  for name, ks in index["pieces"].items()}
        return pieces, list(index["notes"])
    except Exception:  # noqa: BLE001 - a corrupt entry is recomputed
        return None


def store(path: Path | None, pieces: dict[str, list[trimesh.Trimesh]], notes: list[str]) -> None:
    """Write atomically (a temporary file renamed), so a reader never sees half an entry."""
    if path is None:
        return
    arrays, index, k = {}, {"pieces": {}, "notes": notes}, 0
    for name, hulls in pieces.items():
        index["pieces"][name] = []
        for p in hulls:
            arrays[f"v{k}"], arrays[f"f{k}"] = np.asarray(p.vertices), np.asarray(p.faces)
            index["pieces"][name].append(k)
            k += 1
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, index=json.dumps(index), **arrays)
    os.replace(tmp, path)
