"""Whole exports cached by everything they depend on, beside the CoACD and carving caches.

An export of a twin folder is a pure function of the folder's files (``twin.json`` and the meshes and
textures it names), the formats, the export options and the exporter itself. So when all of those
are unchanged, :func:`export.export_twin` copies the finished output from the cache instead of
decomposing, carving, weighing and writing again (tens of seconds on a reconstructed twin).

The key hashes: :data:`VERSION`; the source of the exporter (every ``.py`` file of the ``export``
package and the ``twin`` modules it reads twins with); the versions of the libraries that shape the
output; the formats; every export option except where the cache lives and how many jobs run; and the
bytes of ``twin.json`` and of each file a part names. A twin given as an object, or a URDF, is not
cached here (its parts' CoACD and carving results still are).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from dataclasses import asdict
from importlib import metadata
from pathlib import Path

VERSION = 1
LIBRARIES = ("coacd", "trimesh", "numpy", "scipy", "mujoco", "usd-core", "manifold3d", "open3d", "pillow")
# Options that change where or how fast an export runs, never what it writes.
IGNORED_OPTIONS = ("cache_dir", "jobs", "timeout_s")
_PACKAGE_ROOT = Path(__file__).resolve().parent.parent


def _code_fingerprint() -> str:
    h = hashlib.sha256()
    files = sorted((_PACKAGE_ROOT / "export").glob("*.py")) + sorted((_PACKAGE_ROOT / "twin").glob("*.py"))
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    for lib in LIBRARIES:
        try:
            h.update(f"{lib}={metadata.version(lib)}".encode())
        except metadata.PackageNotFoundError:
            h.update(f"{lib}=absent".encode())
    return h.hexdigest()


def _options_json(options) -> str:
    d = asdict(options)
    for k in IGNORED_OPTIONS:
        d.get("collision", {}).pop(k, None)
    return json.dumps(d, sort_keys=True, default=str)


def twin_files(twin_dir: Path) -> list[Path] | None:
    """``twin.json`` and every file its parts name (mesh, visual, texture), or None when the folder
    is not a readable twin or names a file outside itself (then nothing is read or cached here; the
    export reports the real error)."""
    from twin.atomic import confined

    try:
        doc = json.loads((twin_dir / "twin.json").read_text())
        names = [p[k] for p in doc["parts"] for k in ("mesh", "visual", "texture") if p.get(k)]
        inside = [confined(twin_dir, n) for n in names if isinstance(n, str)]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    if len(inside) < len(names) or any(f is None for f in inside):
        return None
    files = [twin_dir / "twin.json"] + [twin_dir / n for n in names]
    return files if all(f.is_file() for f in files) else None


def export_key(twin_dir: Path, formats: list[str], options) -> str | None:
    """Hash of everything an export of ``twin_dir`` depends on (see the module docs), or None when
    the folder cannot be fingerprinted."""
    files = twin_files(twin_dir)
    if files is None:
        return None
    h = hashlib.sha256(f"export-{VERSION}|{_code_fingerprint()}|{','.join(formats)}|{_options_json(options)}".encode())
    for f in files:
        h.update(f.relative_to(twin_dir).as_posix().encode())
        h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()[:32]


def path_for(cache_dir: Path | None, key: str | None) -> Path | None:
    return None if cache_dir is None or key is None else Path(cache_dir) / f"export-{key}"


class Unreadable(Exception):
    """A cache entry that could not be read back (the export is then made afresh)."""


def available(entry: Path | None) -> bool:
    """An entry is there and whole (entries appear by one rename, with their ``export.json``)."""
    return entry is not None and (entry / "export.json").is_file()


def load_into(entry: Path, folder: Path) -> dict:
    """Copy a cached export into ``folder`` (a fresh folder) and return its ``export.json`` summary;
    raises :class:`Unreadable` when the entry cannot be read."""
    summary = load_summary(entry)
    if summary is None:
        raise Unreadable(entry)
    try:
        shutil.copytree(entry, folder, dirs_exist_ok=True)
    except OSError:
        raise Unreadable(entry) from None
    return summary


def load_summary(entry: Path) -> dict | None:
    """The entry's ``export.json``, or None when it cannot be read or is not an export summary."""
    try:
        summary = json.loads((entry / "export.json").read_text())
    except (OSError, ValueError):
        return None
    return summary if isinstance(summary, dict) and isinstance(summary.get("files"), dict) else None


def store(entry: Path | None, folder: Path) -> None:
    """Copy a finished export ``folder`` into the cache as ``entry``, atomically (a reader sees the
    whole entry or none); an unreadable entry is replaced; a cache that cannot be written is
    skipped (the export itself stands)."""
    if entry is None or load_summary(entry) is not None:
        return
    tmp = entry.with_name(f".{entry.name}.{os.getpid()}.tmp")
    try:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(folder, tmp)
        shutil.rmtree(entry, ignore_errors=True)
        os.replace(tmp, entry)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
