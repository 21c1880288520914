"""``twin validate`` on a scene folder (``twin scene``'s output, marked by ``twin_scene.json``).

Checks, each with its figure and threshold in the report:

1. ``load`` / ``names``: the MJCF compiles without warnings; no two elements of one kind share a
   name and every body, joint and actuator sits under its item's prefix (``NAME/``).
2. ``scene_contacts``: at the scene's rest pose nothing of one item overlaps another item, a table
   or the floor by more than ``Thresholds.scene_contact`` (2 mm) (MuJoCo's own contact pass).
3. ``sweep`` / ``push:*``: each twin's joints still run through their whole range in the scene
   (a door that now swings into a table fails), as for a single export.
4. ``stability:*``: a 2 s passive rollout with small random joint pushes stays calm.
5. USD: the stage opens in usd-core, each item's prim references its USD file (no copy), the
   reference resolves, there is one active physics scene, and UsdPhysics finds one articulation
   per referenced twin.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from sim_tests.report import Check, Report, measured
from twin.errors import InputError

MANIFEST = "twin_scene.json"
# Element kind -> MjModel's count of it (names must be unique within a kind).
NAMED = {"body": "nbody", "joint": "njnt", "geom": "ngeom", "site": "nsite", "mesh": "nmesh", "material": "nmat",
         "texture": "ntex", "actuator": "nu", "sensor": "nsensor", "tendon": "ntendon", "camera": "ncam",
         "light": "nlight", "key": "nkey", "equality": "neq"}


def scene_manifest(path: Path) -> dict | None:
    """The scene manifest at ``path`` (the folder or the file itself), or None when it is not a scene."""
    path = Path(path)
    m = path / MANIFEST if path.is_dir() else (path if path.name == MANIFEST else None)
    if m is None or not m.is_file():
        return None
    try:
        return {**json.loads(m.read_text()), "_root": str(m.parent)}
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(m, f"cannot read the scene manifest: {exc}") from None


def check_names(model, items: list[str], report: Report) -> None:
    """Unique names per element kind; every body, joint and actuator under an item's prefix."""
    dups, strays = [], []
    for kind, count in NAMED.items():
        n = getattr(model, count)
        names = [getattr(model, kind)(i).name for i in range(n)]
        named = [x for x in names if x]
        dups += [f"{kind} {x}" for x in sorted(set(named)) if named.count(x) > 1]
        if kind in ("body", "joint", "actuator"):
            strays += [f"{kind} {x}" for x in named if x != "world" and x.split("/", 1)[0] not in items]
    problems = dups + [f"{s} is under no item's prefix" for s in strays]
    report.add(Check("names", "mujoco/mjcf", "fail" if problems else "pass", float(len(problems)), 0.0, "problems",
                     "; ".join(problems)[:400] or f"every name unique; bodies, joints, actuators under {', '.join(items)}"))


def check_scene_contacts(sim, report: Report, tol: float) -> None:
    """Deepest contact at rest between bodies of different items (the world's floor and tables included)."""
    owner = {b: b.split("/", 1)[0] for b in sim.bodies()}
    res = sim.contact_depths({}, set(owner))
    worst, where = 0.0, ""
    for (a, b), depth in res.items():
        if owner.get(a, a) != owner.get(b, b) and depth > worst:
            worst, where = depth, f"{a} / {b}"
    report.add(measured("scene_contacts", sim.name, worst, tol, "m",
                        f"deepest overlap between items at rest: {where}" if where else "no item touches another at rest"))


def check_usd_scene(path: Path, manifest: dict, report: Report) -> None:
    """The stage opens; each item references its USD file, which resolves; one physics scene; one
    articulation per referenced twin."""
    from pxr import UsdPhysics

    from sim_tests.usd_sim import usd_static_report

    try:
        static = usd_static_report(path)
    except ValueError as exc:
        report.add(Check("load", "usd-core/usd", "fail", detail=str(exc)[:300]))
        return
    stage, errs = static["stage"], static["errors"]
    report.add(Check("load", "usd-core/usd", "pass", detail=path.name))
    report.add(Check("usd_validation", "usd-core/usd", "fail" if errs else "pass", float(len(errs)), 0.0, "errors",
                     "; ".join(errs)[:400] or f"{path.name}: all pxr.UsdValidation validators"))
    problems = []
    with_usd = [i for i in manifest["items"] if i.get("usd")]
    for item in with_usd:
        prim = stage.GetPrimAtPath(f"/World/{item['name']}")
        refs = prim.GetMetadata("references") if prim else None
        assets = [r.assetPath for r in (refs.prependedItems if refs else [])]
        if not prim or not assets:
            problems.append(f"/World/{item['name']}: no reference")
        elif not (path.parent / assets[0]).resolve().is_file():
            problems.append(f"/World/{item['name']}: reference {assets[0]} does not resolve")
        elif not list(prim.GetChildren()):
            problems.append(f"/World/{item['name']}: the referenced asset composes to nothing")
    scenes = [p for p in stage.Traverse() if p.IsA(UsdPhysics.Scene)]
    if len(scenes) != 1:
        problems.append(f"{len(scenes)} active physics scenes (want 1)")
    twins = [i for i in with_usd if i["kind"] == "twin"]
    roots = {f"/World/{i['name']}" for i in twins}
    arts = [p for p in static["parsed"].get("Articulation", []) if p in roots or p.rsplit("/", 1)[0] in roots]
    if len(arts) < len(twins):
        problems.append(f"UsdPhysics finds {len(arts)} articulations for {len(twins)} twins")
    report.add(Check("usd_scene", "usd-core/usd", "fail" if problems else "pass", float(len(problems)), 0.0,
                     "problems", "; ".join(problems)[:400] or
                     f"{len(with_usd)} items referenced ({', '.join(i['usd'] for i in with_usd)}), "
                     f"{len(arts)} articulations, one physics scene"))


def validate_scene(path: str | Path, seed: int = 0, tol=None) -> Report:
    """Validate a ``twin scene`` folder (see the module doc); ``tol``: :class:`sim_tests.checks.Thresholds`."""
    from sim_tests.checks import DEFAULT, Reference, check_push, check_stability, check_sweep

    tol = tol or DEFAULT
    from sim_tests.mujoco_sim import MujocoSim

    t0 = time.perf_counter()
    manifest = scene_manifest(path)
    if manifest is None:
        raise InputError(path, f"holds no {MANIFEST}: not a `twin scene` folder")
    root = Path(manifest["_root"])
    report = Report(target=str(path))
    xml, usd = root / "scene.xml", root / "scene.usda"
    report.assets = [str(p) for p in (xml, usd) if p.exists()]
    items = [i["name"] for i in manifest["items"]] + [t["name"] for t in manifest.get("tables", [])]
    try:
        sim = MujocoSim(xml, "mjcf")
    except Exception as exc:  # noqa: BLE001 - a scene MuJoCo cannot load is a failed check, reported
        report.add(Check("load", "mujoco/mjcf", "fail", detail=" ".join(str(exc).split())[:300]))
        sim = None
    if sim is not None:
        warns = sim.compile_warnings
        report.add(Check("load", sim.name, "fail" if warns else "pass", float(len(warns)), 0.0, "warnings",
                         "; ".join(warns)[:300] or xml.name))
        check_names(sim.model, items, report)
        check_scene_contacts(sim, report, tol.scene_contact)
        twin_joints = {j.name for j in sim.joints()
                       if j.name.split("/", 1)[0] in {i["name"] for i in manifest["items"] if i["kind"] == "twin"}}
        check_sweep(sim, report, only=twin_joints, tol=tol)
        check_push(sim, report, only=twin_joints, tol=tol)
        ref = Reference(twin=None, states={}, size=float(np.inf))
        check_stability(sim, ref, seed, report, tol)
    if usd.exists():
        check_usd_scene(usd, manifest, report)
    report.seconds = time.perf_counter() - t0
    return report
