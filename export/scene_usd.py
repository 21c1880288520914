"""A scene's USD stage: each item a prim that references its USD file, placed by its transform."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from export.scene import FLOOR_RGBA, FLOOR_SIZE, TABLE_RGBA


def _box(stage, path: str, size, centre, rgba) -> None:
    """A static box collider: ``size`` (3,) m full extents, ``centre`` (3,) m."""
    from pxr import Gf, UsdGeom, UsdPhysics

    cube = UsdGeom.Cube.Define(stage, path)
    cube.CreateSizeAttr(1.0)
    cube.AddTranslateOp().Set(Gf.Vec3d(*map(float, centre)))
    cube.AddScaleOp().Set(Gf.Vec3f(*map(float, size)))
    cube.CreateDisplayColorAttr([Gf.Vec3f(*rgba[:3])])
    UsdPhysics.CollisionAPI.Apply(cube.GetPrim())


def _reanchor(stage, root, pos: np.ndarray, quat: np.ndarray) -> None:
    """Under the referenced ``root``: deactivate physics scenes (the stage has one) and move every joint
    tied to the world (no body0) to the placement, so the twin's base stays where it was put."""
    from pxr import Gf, Usd, UsdPhysics

    rot = Rotation.from_quat([quat[1], quat[2], quat[3], quat[0]])
    for prim in Usd.PrimRange(root):
        if prim.IsA(UsdPhysics.Scene):
            prim.SetActive(False)
            continue
        if not prim.IsA(UsdPhysics.Joint):
            continue
        joint = UsdPhysics.Joint(prim)
        if joint.GetBody0Rel().GetTargets():
            continue
        p0 = np.array(joint.GetLocalPos0Attr().Get() or (0, 0, 0), float)
        r0 = joint.GetLocalRot0Attr().Get() or Gf.Quatf(1, 0, 0, 0)
        r0 = Rotation.from_quat([*r0.GetImaginary(), r0.GetReal()])
        x, y, z, w = (rot * r0).as_quat()
        joint.CreateLocalPos0Attr().Set(Gf.Vec3f(*map(float, rot.apply(p0) + pos)))
        joint.CreateLocalRot0Attr().Set(Gf.Quatf(float(w), float(x), float(y), float(z)))


def scene_usd(scene, out: Path, here: Path) -> Path:
    """Write ``here/scene.usda``; asset paths are relative to ``out`` (``here`` is ``out`` or a sibling)."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

    path = here / "scene.usda"
    stage = Usd.Stage.Open(Sdf.Layer.CreateNew(str(path)))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    physics = UsdPhysics.Scene.Define(stage, "/World/physicsScene")
    physics.CreateGravityDirectionAttr(Gf.Vec3f(0, 0, -1))
    physics.CreateGravityMagnitudeAttr(9.81)
    if scene.floor:
        _box(stage, "/World/floor", (2 * FLOOR_SIZE, 2 * FLOOR_SIZE, 0.02), (0, 0, -0.01), FLOOR_RGBA)
    for t in scene.tables:
        _box(stage, f"/World/{t.name}", t.size, (t.pos[0], t.pos[1], t.size[2] / 2), TABLE_RGBA)
    for item in scene.items:
        if item.usd is None:
            continue
        prim = stage.DefinePrim(f"/World/{item.name}", "Xform")
        prim.GetReferences().AddReference(os.path.relpath(item.usd, out))
        xf = UsdGeom.Xformable(prim)
        xf.ClearXformOpOrder()
        xf.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*map(float, item.pos)))
        xf.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Quatd(*map(float, item.quat)))
        _reanchor(stage, prim, item.pos, item.quat)
    stage.GetRootLayer().Save()
    return path
