"""Output folders twin owns: written whole or not at all, replaced only when they hold what twin wrote.

Every folder written through :func:`atomic_directory` gets a manifest, ``.twin-files.json``, listing
each file twin put there. A folder may be replaced (``--out`` given again) only when it is empty or
when every file in it is accounted for: listed in its manifest, or inside a sub-folder that is itself
replaceable by the same rule (``twin export`` writes ``export/`` into a twin folder). Anything else --
a user's file, a symlink, a folder from another tool -- makes twin refuse and name it, so a typo in
``--out`` can never erase a home folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from twin.errors import InputError

MANIFEST = ".twin-files.json"
_SHOWN = 3  # unaccounted files named in a refusal


def _listed_files(folder: Path) -> set[str] | None:
    """The relative paths in ``folder``'s manifest, or None when it has no readable manifest."""
    path = folder / MANIFEST
    if not path.is_file() or path.is_symlink():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    files = data.get("files") if isinstance(data, dict) else None
    if data.get("written_by") != "twin" or not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return set(files)


def unaccounted(folder: Path, listed: set[str] | None = None, prefix: str = "") -> list[str]:
    """Entries under ``folder`` (paths relative to it) that no manifest accounts for; [] when it may be replaced.

    A folder with a manifest is judged by it; one without is judged by the nearest manifest above it
    (``listed``, whose paths start with ``prefix``), and with none above, nothing in it is accounted for.
    """
    own = _listed_files(folder)
    if own is not None:
        listed, prefix = own, ""
    elif listed is None:
        return sorted(p.name for p in folder.iterdir())
    out = []
    for entry in sorted(folder.iterdir()):
        rel = prefix + entry.name
        if own is not None and entry.name == MANIFEST:
            continue
        if entry.is_symlink():
            out.append(entry.name)
        elif entry.is_dir():
            out += [f"{entry.name}/{r}" for r in unaccounted(entry, listed, rel + "/")]
        elif rel not in listed:
            out.append(entry.name)
    return out


def check_replaceable(target: str | Path, option: str = "--out") -> None:
    """Raise :class:`InputError` unless ``target`` is absent, an empty folder, or a folder twin wrote whole."""
    target = Path(target)
    if target.is_symlink():
        raise InputError(target, "is a symbolic link; give the folder itself", option)
    if not target.exists():
        return
    if not target.is_dir():
        raise InputError(target, "exists and is not a folder", option)
    extra = unaccounted(target)
    if not extra:
        return
    if _listed_files(target) is None:
        why = f"exists, is not empty and was not written by twin (no {MANIFEST})"
    else:
        shown = ", ".join(extra[:_SHOWN]) + (f" and {len(extra) - _SHOWN} more" if len(extra) > _SHOWN else "")
        why = f"holds files twin did not write ({shown})"
    raise InputError(target, f"{why}; choose another {option} or remove it yourself", option)


def check_not_input(target: str | Path, *inputs: str | Path | None, option: str = "--out") -> None:
    """Refuse an output folder that is, or holds, one of the command's inputs: replacing it would erase them."""
    for inp in inputs:
        if inp is not None and confined(target, Path(inp).resolve()) is not None:
            raise InputError(target, f"holds the input {inp}; replacing it would erase the input. Choose another {option}",
                             option)


def write_manifest(folder: Path, command: str = "") -> None:
    """List every file now under ``folder`` (symlinks excluded) in its manifest."""
    files = sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")
                   if p.is_file() and not p.is_symlink() and p.name != MANIFEST)
    (folder / MANIFEST).write_text(json.dumps({"written_by": "twin", "command": command, "files": files}, indent=1) + "\n")


def add_to_manifest(path: Path) -> None:
    """Record a file twin wrote into a folder that has a manifest (``twin report`` into a twin folder)."""
    folder = path.parent
    listed = _listed_files(folder)
    if listed is None:
        return
    data = json.loads((folder / MANIFEST).read_text())
    data["files"] = sorted(listed | {path.name})
    atomic_write_text(folder / MANIFEST, json.dumps(data, indent=1) + "\n")


def confined(root: str | Path, path: str | Path) -> Path | None:
    """``path`` (relative to ``root``) with symlinks resolved, or None when it leads outside ``root``."""
    root_r = Path(root).resolve()
    full = (root_r / Path(path)).resolve()
    return full if full == root_r or root_r in full.parents else None


@contextlib.contextmanager
def atomic_directory(target: str | Path, overwrite: bool = True, command: str = "") -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it gets a manifest and replaces ``target``; on any error or
    interruption it is removed and ``target`` is left as it was.

    The temporary folder sits next to ``target`` so the final rename stays on one file system.
    """
    target = Path(target).absolute()
    if target.exists() and not overwrite:
        raise InputError(target, "already exists; pass --overwrite to replace it")
    check_replaceable(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    try:
        yield tmp
        write_manifest(tmp, command)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    backup = None
    if target.exists():
        backup = target.parent / f".{target.name}.old-{os.getpid()}"
        shutil.rmtree(backup, ignore_errors=True)
        os.replace(target, backup)
    os.replace(tmp, target)
    if backup is not None:
        shutil.rmtree(backup, ignore_errors=True)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write a text file through a temporary sibling and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
