"""Export a twin (or a plain URDF) to URDF, MJCF and USD with convex collision and real inertials.

Python API::

    from export import export_twin, to_mjcf
    result = export_twin(twin_or_dir, "out/", formats=("urdf", "mjcf", "usd"))
    xml_path = to_mjcf(twin, "out/mjcf")

Each format goes into its own self-contained folder (the asset file, its meshes, and
``twin_export.json`` recording the observed states and link frames). ``export_twin`` writes the
output folder whole -- every format and ``export.json`` -- or, interrupted or failing, nothing. An
export of an unchanged twin folder with unchanged options is copied from the cache
(:mod:`export.result_cache`).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable

import numpy as np

from export import result_cache
from export.options import CollisionOptions, ExportOptions, JointDynamics
from twin.atomic import atomic_directory, check_replaceable, confined
from twin.errors import InputError
from twin.model import Twin

if TYPE_CHECKING:  # the asset builder (trimesh, CoACD) is imported when an export is built, not for a cached one
    from export.asset import Asset
    from export.collision import Decomposition

FORMATS = ("urdf", "mjcf", "usd")
MANIFEST = "twin_export.json"
OVERLAP_EXCLUDE_DEPTH = 1e-3  # m: sibling collision pieces overlapping deeper than this get a contact exclusion

__all__ = ["export_twin", "to_urdf", "to_mjcf", "to_usd", "load_source", "ExportOptions", "CollisionOptions",
           "JointDynamics", "ExportResult", "FORMATS"]


@dataclass
class ExportResult:
    """What was written: ``files[format]`` is the asset file; ``asset`` the built asset, or None when
    the export was copied from the cache (then ``cached_summary`` is its ``export.json``)."""

    asset: Asset | None
    files: dict[str, Path] = field(default_factory=dict)
    seconds: float = 0.0
    excluded_pairs: list[tuple[str, str]] = field(default_factory=list)
    cached_summary: dict | None = None

    def summary(self) -> dict:
        if self.asset is None:
            return self.cached_summary
        a = self.asset
        return {
            "name": a.name,
            "files": {k: str(v) for k, v in self.files.items()},
            "seconds": round(self.seconds, 3),
            "timings_s": {k: round(v, 3) for k, v in a.timings.items()},
            "parts": [{"name": lk.name, "mass_kg": lk.inertial.mass, "material_volume_m3": lk.inertial.volume,
                       "convex_pieces": len(lk.collision), "decomposition": lk.decomposition.method,
                       "decomposition_s": round(lk.decomposition.seconds, 3), "cached": lk.decomposition.cached}
                      for lk in a.links],
            "joints": [{"name": j.name, "type": j.type, "parent": j.parent, "child": j.child,
                        "axis": [float(v) for v in j.axis], "lower": j.lower, "upper": j.upper} for j in a.joints],
            "total_mass_kg": float(sum(lk.inertial.mass for lk in a.links)),
            "states": a.states,
            "contact_exclusions": [list(p) for p in self.excluded_pairs],
            "notes": a.notes,
            "from_cache": False,
        }


def load_source(source: Twin | str | Path) -> Twin:
    """A twin object, a twin directory, or a ``.urdf`` file."""
    if isinstance(source, Twin):
        return source
    p = Path(source)
    if p.suffix.lower() == ".urdf":
        from twin.urdf_import import load_urdf

        return load_urdf(p)
    return Twin.load(p)


def _manifest(asset: Asset, fmt: str, file: Path, qpos_order: list[str] | None = None) -> dict:
    poses = asset.world_link_poses({})
    return {"format": fmt, "file": file.name, "name": asset.name, "units": {"length": "m", "angle": "rad"},
            "states": asset.states, "joints": [j.name for j in asset.joints], "qpos_order": qpos_order,
            "link_frames_at_zero": {lk.name: poses[lk.name][:3, 3].tolist() for lk in asset.links},
            "root": asset.root.name}


def _write_format_into(asset: Asset, fmt: str, folder: Path, exclude: list[tuple[str, str]]) -> Path:
    """Write one format's asset file, meshes and manifest into ``folder`` (created); returns the asset file."""
    from export import mjcf, urdf, usd

    folder.mkdir(parents=True, exist_ok=True)
    qpos = None
    if fmt == "urdf":
        f = urdf.write_urdf(asset, folder)
    elif fmt == "mjcf":
        f = mjcf.write_mjcf(asset, folder, exclude)
        qpos = mjcf.mjcf_tree(asset, exclude)[1]
    else:
        f = usd.write_usd(asset, folder)
    if confined(folder, f) is None:  # names are validated, so this holds; a writer must never leave its folder
        raise InputError(f, f"{fmt} writer produced a file outside {folder}")
    (folder / MANIFEST).write_text(json.dumps(_manifest(asset, fmt, f, qpos), indent=2) + "\n")
    return f


def contact_exclusions(asset: Asset, depth: float = OVERLAP_EXCLUDE_DEPTH,
                       overlapping: list[tuple[str, str]] | None = None) -> list[tuple[str, str]]:
    """MJCF contact exclusions: the static root with each of its children, and overlapping pairs.

    MuJoCo filters parent-child contacts except when the parent is welded to the world, which the
    static root is; URDF loaders and UsdPhysics joints disable them by default, so the MJCF says so
    explicitly. Other pairs whose collision pieces overlap deeper than ``depth`` at rest or at an
    observed state are excluded too (and reported), or the simulation would start by pushing them
    apart. ``overlapping``: those pairs when already known (:func:`_overlapping_pairs`).
    """
    root_pairs = {tuple(sorted((j.parent, j.child))) for j in asset.joints if j.parent == asset.root.name}
    if overlapping is None:
        overlapping = _overlapping_pairs(asset, depth)
    return sorted(root_pairs | set(overlapping))


def _overlapping_pairs(asset: Asset, depth: float) -> list[tuple[str, str]]:
    """Body pairs whose collision pieces overlap deeper than ``depth`` at rest or at an observed state."""
    import tempfile

    import mujoco

    from export import mjcf

    with tempfile.TemporaryDirectory(prefix="twin-mjcf-") as tmp:
        path = mjcf.write_mjcf(asset, Path(tmp), visual=False)
        model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    pairs: set[tuple[str, str]] = set()
    configs = [dict()] + list(asset.states.values())
    for cfg in configs:
        for j in asset.joints:
            if j.type != "fixed":
                data.qpos[model.jnt_qposadr[model.joint(j.name).id]] = cfg.get(j.name, 0.0)
        mujoco.mj_forward(model, data)
        for c in data.contact[: data.ncon]:
            if c.dist < -depth:
                b1 = model.body(model.geom_bodyid[c.geom1]).name
                b2 = model.body(model.geom_bodyid[c.geom2]).name
                pairs.add(tuple(sorted((b1, b2))))
    return sorted(pairs)


def export_twin(source: Twin | str | Path, out_dir: str | Path, formats: Iterable[str] = FORMATS,
                options: ExportOptions | None = None,
                progress: Callable[[str, Decomposition], None] | None = None) -> ExportResult:
    """Write ``out_dir/{urdf,mjcf,usd}/`` for ``source`` (a twin, a twin directory or a URDF file).

    Nothing is written before every part has been decomposed and checked, and ``out_dir`` is replaced
    whole (all formats and ``export.json``) or not at all; it must be absent, empty, or a folder twin
    wrote (:func:`twin.atomic.check_replaceable`).
    """
    formats = list(dict.fromkeys(formats))
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise InputError(None, f"unknown format(s) {bad}; choose from {', '.join(FORMATS)} or all", "--format")
    t0 = time.perf_counter()
    check_replaceable(out_dir)  # before the decomposition's minutes, not after
    out_dir = Path(out_dir)
    options = options or ExportOptions()
    entry = _cache_entry(source, formats, options)
    cached = _from_cache(entry, out_dir, t0)
    if cached is not None:
        return cached
    from export.asset import build_asset

    twin = load_source(source)
    asset = build_asset(twin, options, progress)
    overlapping = _overlapping_pairs(asset, OVERLAP_EXCLUDE_DEPTH)
    exclude = contact_exclusions(asset, overlapping=overlapping)
    overlaps = [p for p in overlapping if p not in {tuple(sorted((j.parent, j.child))) for j in asset.joints}]
    if overlaps:
        asset.notes.append(f"collision pieces of these part pairs overlap (contacts excluded in MJCF): {overlaps}")
    result = ExportResult(asset=asset, excluded_pairs=exclude)
    with atomic_directory(out_dir, command="twin export") as tmp:
        for fmt in formats:
            t_fmt = time.perf_counter()
            f = _write_format_into(asset, fmt, tmp / fmt, exclude)
            asset.timings[f"write_{fmt}"] = time.perf_counter() - t_fmt
            result.files[fmt] = out_dir / fmt / f.name
        result.seconds = time.perf_counter() - t0
        summary = result.summary()
        (tmp / "export.json").write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    result_cache.store(entry, out_dir)
    return result


def _cache_entry(source, formats: list[str], options: ExportOptions) -> Path | None:
    """Where an export of ``source`` is cached: twin folders only (a twin object may have been changed
    in memory; a URDF names meshes anywhere)."""
    if isinstance(source, Twin) or Path(source).suffix.lower() == ".urdf" or not Path(source).is_dir():
        return None
    return result_cache.path_for(options.collision.cache_dir, result_cache.export_key(Path(source), formats, options))


def _from_cache(entry: Path | None, out_dir: Path, t0: float) -> ExportResult | None:
    """The cached export copied into ``out_dir`` (replaced whole, as a fresh export would), or None."""
    if not result_cache.available(entry):
        return None
    try:
        with atomic_directory(out_dir, command="twin export") as tmp:
            summary = result_cache.load_into(entry, tmp)
            files = {fmt: out_dir / fmt / Path(f).name for fmt, f in summary["files"].items()}
            seconds = time.perf_counter() - t0
            cold = summary.get("cold_seconds", summary["seconds"])
            summary.update(files={k: str(v) for k, v in files.items()}, seconds=round(seconds, 3), from_cache=True,
                           cold_seconds=cold, notes=list(summary.get("notes", [])) + [
                               f"copied from the export cache: the twin and the options are unchanged since an "
                               f"export that took {cold:.1f} s (--no-cache exports afresh)"])
            (tmp / "export.json").write_text(json.dumps(summary, indent=2) + "\n")
    except result_cache.Unreadable:
        return None
    return ExportResult(asset=None, files=files, seconds=seconds, cached_summary=summary,
                        excluded_pairs=[tuple(p) for p in summary.get("contact_exclusions", [])])


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _single(fmt: str, source, out_dir, options) -> Path:
    from export.asset import build_asset

    twin = load_source(source)
    asset = build_asset(twin, options)
    exclude = contact_exclusions(asset) if fmt == "mjcf" else []
    out_dir = Path(out_dir)
    with atomic_directory(out_dir, command=f"twin export --format {fmt}") as tmp:
        f = _write_format_into(asset, fmt, tmp, exclude)
    return out_dir / f.name


def to_urdf(source: Twin | str | Path, out_dir: str | Path, options: ExportOptions | None = None) -> Path:
    """Write ``out_dir/NAME.urdf`` with ``out_dir/meshes/``; returns the URDF path."""
    return _single("urdf", source, out_dir, options)


def to_mjcf(source: Twin | str | Path, out_dir: str | Path, options: ExportOptions | None = None) -> Path:
    """Write ``out_dir/NAME.xml`` with ``out_dir/meshes/``; returns the MJCF path."""
    return _single("mjcf", source, out_dir, options)


def to_usd(source: Twin | str | Path, out_dir: str | Path, options: ExportOptions | None = None) -> Path:
    """Write ``out_dir/NAME.usda``; returns its path."""
    return _single("usd", source, out_dir, options)
