"""A scene's MJCF: every item attached under its own frame and name prefix (``mujoco.MjSpec.attach``)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

from export.scene import FLOOR_RGBA, FLOOR_SIZE, TABLE_RGBA
from twin.errors import InputError
from twin.stdio import captured_stderr, no_mujoco_log


def _resolve(folder: Path, name: str) -> Path:
    """A file a model names, from its folder; ``package://PKG/rest`` (ROS URDFs) is looked up as ``rest``
    and ``PKG/rest`` beside the model, the usual layout of a robot description package."""
    if not name.startswith("package:"):
        return (folder / name).resolve()
    rest = Path(name[len("package:"):].lstrip("/"))
    tries = [folder / rest, folder / Path(*rest.parts[1:])] if len(rest.parts) > 1 else [folder / rest]
    tries += [folder.parent / rest]
    return next((t.resolve() for t in tries if t.is_file()), tries[0].resolve())


def _child(path: Path, out: Path, here: Path):
    """``path``'s spec with every file it names (meshes, textures, height fields) made relative to the
    scene folder ``out``; ``here`` is where the spec is compiled from (``out`` or its temporary sibling)."""
    import mujoco

    try:
        child = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise InputError(path, f"MuJoCo cannot read it: {' '.join(str(exc).split())}") from None
    folders = {"meshes": child.meshdir, "textures": child.texturedir, "hfields": child.meshdir}
    for kind, sub in folders.items():
        for asset in getattr(child, kind):
            if asset.file:
                asset.file = os.path.relpath(_resolve(path.parent / sub, asset.file), out)
    child.meshdir = ""
    child.texturedir = ""
    child.modelfiledir = str(here) + os.sep
    return child


def scene_mjcf(scene, out: Path, here: Path) -> tuple[str, list[str]]:
    """The scene's MJCF text and notes. ``out``: the scene folder (file paths are relative to it);
    ``here``: the folder the spec is compiled from (a sibling of ``out``, so the same paths resolve)."""
    import mujoco

    spec = mujoco.MjSpec()
    spec.modelname = scene.name
    spec.compiler.degree = False
    spec.option.timestep = scene.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.modelfiledir = str(here) + os.sep
    world = spec.worldbody
    world.add_light(name="light", pos=[0, 0, 4], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    if scene.floor:
        world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[FLOOR_SIZE, FLOOR_SIZE, 0.05],
                       rgba=list(FLOOR_RGBA))
    for t in scene.tables:
        lx, ly, h = t.size
        world.add_geom(name=t.name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[lx / 2, ly / 2, h / 2],
                       pos=[t.pos[0], t.pos[1], h / 2], rgba=list(TABLE_RGBA))
    no_mujoco_log()
    with warnings.catch_warnings(record=True) as caught, captured_stderr():
        warnings.simplefilter("always")
        for item in scene.items:
            if item.mjcf is None:
                continue
            frame = world.add_frame(pos=item.pos.tolist(), quat=item.quat.tolist())
            spec.attach(_child(item.mjcf, out, here), prefix=f"{item.name}/", frame=frame)
        try:
            spec.compile()
        except ValueError as exc:
            raise InputError(None, f"the scene does not compile in MuJoCo: {' '.join(str(exc).split())}", "items") from None
        xml = spec.to_xml()
    # An item's own global settings (timestep, gravity, ...) give way to the scene's: MuJoCo says so per item.
    notes = sorted({" ".join(str(w.message).split()) for w in caught})
    notes += [f"{i.name}: no MJCF or URDF file; the MJCF scene leaves it out" for i in scene.items if i.mjcf is None]
    return xml, notes
