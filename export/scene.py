"""Scenes: several exported twins, robots and props placed together, as one MJCF and one USD stage.

A twin's export stays usable on its own; a scene uses it as a component:

* MJCF (``scene.xml``): each item's MJCF (or URDF) is attached with ``mujoco.MjSpec.attach`` under a
  frame at its pose, every name (bodies, joints, geoms, meshes, materials, defaults, keyframes,
  actuators) prefixed ``NAME/``. The scene owns the global settings (timestep, integrator,
  gravity); mesh files are referenced where they are, by paths relative to the scene folder.
* USD (``scene.usda``): each item with a USD file is a prim ``/World/NAME`` that *references* it
  (no copy), with the placement as its transform. Each twin's own physics scene is deactivated
  (the stage has one), and a joint that ties a twin's base to the world is re-anchored at the
  placement.

Poses: position in metres, orientation as a (w, x, y, z) quaternion or a yaw about +z in radians.
``twin_scene.json`` records the items, so ``twin validate`` can check the scene as a whole.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.errors import InputError
from twin.geometry import quat_from_matrix, rotation_about_axis

MANIFEST = "twin_scene.json"
NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")  # a USD prim name and a clean MJCF prefix
FLOOR_SIZE = 10.0  # m, half-extent of the floor plane
FLOOR_RGBA = (0.55, 0.55, 0.55, 1.0)
TABLE_RGBA = (0.62, 0.48, 0.34, 1.0)


@dataclass
class Item:
    """One placed thing. ``mjcf``: its MJCF or URDF file; ``usd``: its USD file (either may be None).
    ``kind``: ``twin`` (an export of ``twin export``: its joints are checked in the scene) or ``asset``."""

    name: str
    mjcf: Path | None
    usd: Path | None
    pos: np.ndarray  # (3,) m
    quat: np.ndarray  # (4,) w, x, y, z
    kind: str = "twin"


@dataclass
class Table:
    """A box table on the floor: ``size`` (length x, width y, height z) in m, centred at ``pos`` (x, y)."""

    name: str
    size: tuple[float, float, float]
    pos: np.ndarray  # (3,) m; z is ignored: the table stands on the floor


def _quat(quat, yaw: float | None) -> np.ndarray:
    if quat is not None and yaw is not None:
        raise InputError(None, "give a quaternion or a yaw, not both", "quat")
    if quat is None:
        return quat_from_matrix(rotation_about_axis([0.0, 0.0, 1.0], 0.0 if yaw is None else float(yaw)))
    q = np.asarray(quat, float)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise InputError(None, f"expected 4 finite numbers (w, x, y, z), got {quat!r}", "quat")
    return q / np.linalg.norm(q)


def _vec3(v, what: str) -> np.ndarray:
    p = np.asarray(v, float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InputError(None, f"expected 3 finite numbers in metres, got {v!r}", what)
    return p


def find_files(path: str | Path) -> tuple[Path | None, Path | None, str]:
    """(MJCF-or-URDF, USD, kind) for ``path``: a ``twin export`` folder (``mjcf/``, ``urdf/``, ``usd/``),
    or one .xml / .urdf / .usd(a/c) file."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such export folder or asset file")
    if path.is_file():
        suffix = path.suffix.lower()
        if suffix in (".xml", ".urdf"):
            return path, None, "asset"
        if suffix in (".usd", ".usda", ".usdc"):
            return None, path, "asset"
        raise InputError(path, "expected an MJCF (.xml), URDF (.urdf) or USD (.usd/.usda/.usdc) file, or an export folder")
    mjcf = sorted((path / "mjcf").glob("*.xml")) or sorted((path / "urdf").glob("*.urdf"))
    usd = sorted(p for p in (path / "usd").glob("*.usd*") if p.suffix.lower() in (".usd", ".usda", ".usdc"))
    if not mjcf and not usd:
        raise InputError(path, "holds no mjcf/*.xml, urdf/*.urdf or usd/*.usd*: not a `twin export` folder")
    return (mjcf[0] if mjcf else None), (usd[0] if usd else None), "twin"


@dataclass
class Scene:
    """Twins, robots and tables on a floor (see the module doc). Build with :meth:`add` and
    :meth:`add_table`, or :meth:`load` a JSON spec; :meth:`write` the MJCF and the USD."""

    name: str = "scene"
    floor: bool = True
    timestep: float = 0.002  # s
    items: list[Item] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)

    def _check_name(self, name: str) -> None:
        if not isinstance(name, str) or not NAME_RE.match(name):
            raise InputError(None, f"{name!r}: expected letters, digits and _ (not starting with a digit)", "name")
        if name in {i.name for i in self.items} | {t.name for t in self.tables} | {"floor", "physicsScene"}:
            raise InputError(None, f"{name!r} is used twice in the scene", "name")

    def add(self, path: str | Path, name: str, pos=(0.0, 0.0, 0.0), yaw: float | None = None, quat=None,
            kind: str | None = None) -> Item:
        """Place a twin export folder, or an MJCF / URDF / USD file (e.g. a robot), at ``pos`` (m),
        turned by ``yaw`` (rad about +z) or ``quat`` (w, x, y, z). Every name it holds gets ``name/``."""
        self._check_name(name)
        mjcf, usd, found = find_files(path)
        item = Item(name, mjcf, usd, _vec3(pos, f"{name}.pos"), _quat(quat, yaw), kind or found)
        self.items.append(item)
        return item

    def add_table(self, name: str, size=(1.0, 0.6, 0.75), pos=(0.0, 0.0, 0.0)) -> Table:
        """A box table of ``size`` (x, y, height) m standing on the floor at ``pos`` (x, y)."""
        self._check_name(name)
        s = _vec3(size, f"{name}.size")
        if np.any(s <= 0):
            raise InputError(None, f"expected positive sizes in metres, got {size!r}", f"{name}.size")
        table = Table(name, tuple(float(v) for v in s), _vec3(pos, f"{name}.pos"))
        self.tables.append(table)
        return table

    @classmethod
    def load(cls, path: str | Path) -> "Scene":
        """A scene from a JSON spec: ``{"name", "floor", "items": [{"name", "path", "pos", "yaw" |
        "quat", "kind"}], "tables": [{"name", "size", "pos"}]}``; paths relative to the spec's folder."""
        path = Path(path)
        try:
            spec = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(path, f"cannot read the scene spec: {exc}") from None
        if not isinstance(spec, dict) or not isinstance(spec.get("items", []), list) \
                or not isinstance(spec.get("tables", []), list):
            raise InputError(path, "expected a JSON object with lists 'items' and 'tables'")
        unknown = set(spec) - {"name", "floor", "timestep", "items", "tables"}
        if unknown:
            raise InputError(path, f"unknown field(s) {sorted(unknown)}; known: floor, items, name, tables, timestep")
        scene = cls(name=str(spec.get("name", path.stem)), floor=bool(spec.get("floor", True)),
                    timestep=float(spec.get("timestep", 0.002)))
        for k, entry in enumerate(spec.get("items", [])):
            _from_entry(entry, path, f"items[{k}]", {"name", "path", "pos", "yaw", "quat", "kind"},
                        lambda e: scene.add(path.parent / str(e["path"]), e["name"], e.get("pos", (0, 0, 0)),
                                            e.get("yaw"), e.get("quat"), e.get("kind")))
        for k, entry in enumerate(spec.get("tables", [])):
            _from_entry(entry, path, f"tables[{k}]", {"name", "size", "pos"},
                        lambda e: scene.add_table(e["name"], e.get("size", (1.0, 0.6, 0.75)), e.get("pos", (0, 0, 0))))
        return scene

    def write(self, out: str | Path) -> dict[str, Path]:
        """Write ``out/scene.xml``, ``out/scene.usda`` (when any item has a USD) and ``out/twin_scene.json``;
        ``out`` is replaced whole or left as it was. Returns the files by format."""
        from export.scene_mjcf import scene_mjcf
        from export.scene_usd import scene_usd
        from twin.atomic import atomic_directory, check_not_input

        if not self.items and not self.tables:
            raise InputError(None, "the scene is empty: add a twin, an asset or a table", "items")
        out = Path(out).absolute()
        check_not_input(out, *[p for i in self.items for p in (i.mjcf, i.usd) if p is not None])
        files = {"mjcf": out / "scene.xml"}
        with atomic_directory(out, command="twin scene") as tmp:
            xml, notes = scene_mjcf(self, out, tmp)
            (tmp / "scene.xml").write_text(xml)
            if any(i.usd is not None for i in self.items):
                scene_usd(self, out, tmp)
                files["usd"] = out / "scene.usda"
            notes += [f"{i.name}: no USD file; the USD stage leaves it out" for i in self.items if i.usd is None]
            (tmp / MANIFEST).write_text(json.dumps(self.manifest(out, notes), indent=1) + "\n")
        return files

    def manifest(self, out: Path, notes: list[str]) -> dict:
        def rel(p):
            return None if p is None else os.path.relpath(p, out)

        return {"name": self.name, "floor": self.floor, "notes": notes,
                "items": [{"name": i.name, "kind": i.kind, "mjcf": rel(i.mjcf), "usd": rel(i.usd),
                           "pos": i.pos.tolist(), "quat": i.quat.tolist()} for i in self.items],
                "tables": [{"name": t.name, "size": list(t.size), "pos": t.pos.tolist()} for t in self.tables]}


def _from_entry(entry, path: Path, where: str, known: set[str], make) -> None:
    """Apply ``make`` to one spec entry; any problem names the spec file and the entry."""
    if not isinstance(entry, dict) or "name" not in entry or ("path" in known and "path" not in entry):
        need = "'name' and 'path'" if "path" in known else "'name'"
        raise InputError(path, f"expected an object with {need}", where)
    unknown = set(entry) - known
    if unknown:
        raise InputError(path, f"unknown field(s) {sorted(unknown)}; known: {sorted(known)}", where)
    if entry.get("kind") not in (None, "twin", "asset"):
        raise InputError(path, f"expected \"twin\" or \"asset\", got {entry['kind']!r}", f"{where}.kind")
    try:
        make(entry)
    except InputError as exc:
        raise InputError(path, exc.detail if exc.path is None else str(exc),
                         f"{where}.{exc.field.rsplit('.', 1)[-1]}" if exc.field and exc.path is None else where) from None
    except (TypeError, ValueError) as exc:
        raise InputError(path, str(exc), where) from None
