"""Scenes: twins and a robot composed into one MJCF and one USD stage (``twin scene``, ``twin.Scene``)."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from export import CollisionOptions, ExportOptions
from twin.app import pipeline
from twin.app.cli import main
from twin.synth.objects import make_object

# A two-link arm built here (no downloaded robot): fixed base, two limited hinges with damping and
# position actuators holding them at zero, collision capsules.
ARM = """<mujoco model="arm">
  <compiler angle="radian"/>
  <option timestep="0.01"/>
  <worldbody>
    <body name="base">
      <geom name="base" type="cylinder" size="0.06 0.05" pos="0 0 0.05"/>
      <body name="link1" pos="0 0 0.1">
        <joint name="shoulder" type="hinge" axis="0 0 1" range="-2 2" damping="2"/>
        <geom name="link1" type="capsule" fromto="0 0 0 0 0 0.3" size="0.03"/>
        <body name="link2" pos="0 0 0.3">
          <joint name="elbow" type="hinge" axis="0 1 0" range="-1.5 1.5" damping="2"/>
          <geom name="link2" type="capsule" fromto="0 0 0 0.25 0 0" size="0.025"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="shoulder" joint="shoulder" kp="50" ctrlrange="-2 2"/>
    <position name="elbow" joint="elbow" kp="50" ctrlrange="-1.5 1.5"/>
  </actuator>
</mujoco>
"""


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    """Two exported twins of different kinds (ground-truth objects, one hull per part) and the arm."""
    root = tmp_path_factory.mktemp("scene_parts")
    opts = ExportOptions(collision=CollisionOptions(method="hull", cache_dir=None))
    out = {}
    for name, (cat, parts, seed) in {"cabinet": ("storage", 3, 0), "fridge": ("fridge", 2, 1)}.items():
        tw = make_object(cat, parts, seed)
        out[name] = pipeline.export(tw, root / name, options=opts).files["mjcf"].parent.parent
    (root / "arm.xml").write_text(ARM)
    out["arm"] = root / "arm.xml"
    return out


def _digest(folder):
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _kitchen(exports):
    scene = pipeline.Scene("kitchen")
    scene.add(exports["cabinet"], "cabinet", pos=(1.5, 0.0, 0.0), yaw=math.pi)
    scene.add(exports["fridge"], "fridge", pos=(-1.5, 0.3, 0.0), yaw=0.3)
    scene.add(exports["arm"], "arm", pos=(0.0, 0.0, 0.75))
    scene.add_table("table", size=(0.6, 0.6, 0.75), pos=(0.0, 0.0, 0.0))
    return scene


def test_two_twins_and_an_arm_compose_into_one_mjcf_and_one_usd_that_validate(exports, tmp_path, monkeypatch):
    import mujoco
    from pxr import Usd, UsdPhysics

    before = {k: _digest(exports[k]) for k in ("cabinet", "fridge")}
    monkeypatch.chdir(tmp_path)
    files = _kitchen(exports).write(tmp_path / "kitchen")
    # The arm's own timestep gives way to the scene's (an attach conflict MuJoCo warns about): the
    # warning is a manifest note, and MuJoCo writes no MUJOCO_LOG.TXT into the working directory.
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    m = mujoco.MjModel.from_xml_path(str(files["mjcf"]))
    for kind, count in (("body", "nbody"), ("joint", "njnt"), ("geom", "ngeom"), ("mesh", "nmesh"),
                        ("material", "nmat"), ("actuator", "nu"), ("key", "nkey")):
        names = [getattr(m, kind)(i).name for i in range(getattr(m, count))]
        assert names, kind
        named = [n for n in names if n]
        assert len(named) == len(set(named)), kind
    bodies = {m.body(i).name for i in range(m.nbody)}
    assert {"cabinet/base", "fridge/base", "arm/link2"} <= bodies
    # Each twin's base sits where it was placed, turned by its yaw.
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    cab = m.body("cabinet/base").id
    np.testing.assert_allclose(d.xpos[cab], [1.5, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(d.xmat[cab].reshape(3, 3)[:, 0], [-1.0, 0.0, 0.0], atol=1e-6)
    # The USD stage references each twin's own USD file (no copy) and re-anchors its base joint.
    stage = Usd.Stage.Open(str(files["usd"]))
    for name in ("cabinet", "fridge"):
        prim = stage.GetPrimAtPath(f"/World/{name}")
        (ref,) = prim.GetMetadata("references").prependedItems
        assert (files["usd"].parent / ref.assetPath).resolve() == next((exports[name] / "usd").glob("*.usda")).resolve()
        assert prim.HasAPI(UsdPhysics.ArticulationRootAPI)
    assert not list((tmp_path / "kitchen").rglob("*.obj")), "the scene copies no mesh"
    assert len([p for p in stage.Traverse() if p.IsA(UsdPhysics.Scene)]) == 1
    report = pipeline.validate(tmp_path / "kitchen")
    assert report.ok, report.table()
    checks = {c.check for c in report.checks}
    assert {"names", "scene_contacts", "sweep", "push:revolute", "stability:energy", "usd_scene"} <= checks
    # The twins' own exports are untouched and still validate on their own.
    assert {k: _digest(exports[k]) for k in ("cabinet", "fridge")} == before
    from sim_tests import validate

    assert validate(exports["cabinet"], checks=("structure", "ranges", "replay", "contacts")).ok


def test_an_arm_placed_inside_the_cabinet_fails_the_scene_contacts(exports, tmp_path):
    scene = pipeline.Scene("bad")
    scene.add(exports["cabinet"], "cabinet")
    tw = make_object("storage", 3, 0)
    lo, hi = np.vstack([m.bounds for m in tw.posed_meshes({}).values()]).min(0), \
        np.vstack([m.bounds for m in tw.posed_meshes({}).values()]).max(0)
    centre = (lo + hi) / 2
    scene.add(exports["arm"], "arm", pos=(centre[0], centre[1], lo[2] + 0.02))
    scene.write(tmp_path / "bad")
    report = pipeline.validate(tmp_path / "bad")
    failed = {c.check for c in report.failures}
    assert "scene_contacts" in failed, report.table()


def test_a_table_in_a_door_s_swing_stops_the_push(exports, tmp_path):
    """The fridge's door swept through its range must be free in the scene too: a table right in front of
    it blocks the swing, which the sweep and the push report."""
    tw = make_object("fridge", 2, 1)
    (door,) = tw.movable_joints
    posed = tw.posed_meshes({door.name: door.upper})
    child = posed[door.child]
    front = child.bounds.mean(0)
    scene = pipeline.Scene("blocked")
    scene.add(exports["fridge"], "fridge")
    scene.add_table("table", size=(0.2, 0.2, float(child.bounds[1][2]) + 0.05), pos=(front[0], front[1], 0.0))
    scene.write(tmp_path / "blocked")
    report = pipeline.validate(tmp_path / "blocked")
    failed = {c.check for c in report.failures}
    assert {"sweep", "push:revolute"} & failed, report.table()


def test_twin_scene_reads_a_spec_and_refuses_a_bad_one(exports, tmp_path, capsys):
    spec = {"name": "kitchen", "items": [
        {"name": "cabinet", "path": str(exports["cabinet"]), "pos": [1.5, 0, 0], "yaw": math.pi},
        {"name": "arm", "path": str(exports["arm"]), "pos": [0, 0, 0.75], "kind": "asset"}],
        "tables": [{"name": "table", "size": [0.6, 0.6, 0.75], "pos": [0, 0, 0]}]}
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    assert main(["scene", str(tmp_path / "spec.json"), "--out", str(tmp_path / "s"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["validated"] and summary["items"] == ["cabinet", "arm"]
    manifest = json.loads((tmp_path / "s" / "twin_scene.json").read_text())
    assert [i["kind"] for i in manifest["items"]] == ["twin", "asset"]
    assert any("arm: no USD" in n for n in manifest["notes"])
    for bad, field in ((dict(spec, items=[{"name": "cabinet", "path": str(exports["cabinet"])}] * 2), "used twice"),
                       (dict(spec, items=[{"name": "x", "path": str(tmp_path / "nope")}]), "no such export"),
                       (dict(spec, items=[{"name": "x", "path": str(exports["arm"]), "pos": [0, 0]}]), "items[0].pos"),
                       (dict(spec, colour=1), "unknown field")):
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        assert main(["scene", str(tmp_path / "bad.json"), "--out", str(tmp_path / "b")]) == 2
        err = capsys.readouterr().err
        assert "bad.json" in err and field in err, err
        assert not (tmp_path / "b").exists()


def test_validate_thresholds_are_a_config_a_caller_and_the_cli_can_set(exports, tmp_path, capsys):
    from sim_tests import validate
    from sim_tests.checks import Thresholds

    assert validate(exports["cabinet"], checks=("mass",)).ok
    strict = validate(exports["cabinet"], checks=("mass",), thresholds=Thresholds(min_mass=1e6))
    assert {c.check for c in strict.failures} == {"mass"}, strict.table()
    (tmp_path / "t.json").write_text(json.dumps({"min_mass": 1e6, "push_tol": {"prismatic": 0.001}}))
    tol = Thresholds.from_file(tmp_path / "t.json")
    assert tol.min_mass == 1e6 and tol.push_tol["prismatic"] == 0.001 and tol.push_tol["revolute"] > 0.05
    assert main(["validate", str(exports["cabinet"]), "--thresholds", str(tmp_path / "t.json")]) == 1
    assert "mass" in capsys.readouterr().out
    for bad, words in (({"penetraton": 0.1}, "unknown threshold"), ({"max_speed": -1}, "max_speed"),
                       ({"push_tol": {"hinge": 1}}, "push_tol"), ([1, 2], "JSON object")):
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        assert main(["validate", str(exports["cabinet"]), "--thresholds", str(tmp_path / "bad.json")]) == 2
        err = capsys.readouterr().err
        assert "bad.json" in err and words in err, err
