"""Fault injection: every kind of broken asset `twin validate` claims to catch, it catches.

From one good export, broken copies are made (one fault each, in URDF, MJCF and USD) and each must
fail validation, naming the check that caught it. The good export itself must pass.
"""

import math
import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from export import CollisionOptions, ExportOptions, export_twin
from sim_tests import validate
from twin.synth.objects import make_object


def _good_object():
    # A storage unit with at least two drawers side by side (siblings that collide) and a door.
    for seed in range(50):
        tw = make_object("storage", 5, seed=seed)
        kinds = [j.type for j in tw.movable_joints]
        if kinds.count("prismatic") >= 2 and "revolute" in kinds:
            return tw
    raise RuntimeError("no suitable storage object")


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    tw = _good_object()
    out = tmp_path_factory.mktemp("good")
    export_twin(tw, out, options=ExportOptions(collision=CollisionOptions.fast(cache_dir=out.parent / "cache")))
    return tw, out


def _copy(good, tmp_path, fmt):
    tw, out = good
    dst = tmp_path / fmt
    shutil.copytree(out / fmt, dst)
    return tw, dst, next(p for p in dst.iterdir() if p.suffix in (".urdf", ".xml", ".usda"))


def _revolute(tw):
    return next(j for j in tw.movable_joints if j.type == "revolute")


def _drawers(tw):
    return [j for j in tw.movable_joints if j.type == "prismatic"]


# ------------------------------------------------------------------------------------------ URDF
def urdf_axis_flipped(tw, root):
    j = root.find(f"joint[@name='{_revolute(tw).name}']/axis")
    j.set("xyz", " ".join(str(-float(v)) for v in j.get("xyz").split()))


def urdf_limits_in_degrees(tw, root):
    lim = root.find(f"joint[@name='{_revolute(tw).name}']/limit")
    for k in ("lower", "upper"):
        lim.set(k, str(math.degrees(float(lim.get(k)))))


def urdf_state_outside_range(tw, root):
    j = _revolute(tw)
    root.find(f"joint[@name='{j.name}']/limit").set("upper", str(0.5 * j.states["start"]))


def urdf_zero_mass(tw, root):
    root.find(f"link[@name='{_drawers(tw)[0].child}']/inertial/mass").set("value", "0")


def urdf_inverted_inertia(tw, root):
    el = root.find(f"link[@name='{_drawers(tw)[0].child}']/inertial/inertia")
    el.set("ixx", str(-abs(float(el.get("ixx")))))


def _neighbour_offset(tw):
    a, b = _drawers(tw)[:2]
    return tw.mesh(b.child).bounds.mean(0) - tw.mesh(a.child).bounds.mean(0)


def urdf_collision_overlap(tw, root):
    off = _neighbour_offset(tw) * 0.9
    for col in root.findall(f"link[@name='{_drawers(tw)[0].child}']/collision"):
        col.find("origin").set("xyz", " ".join(f"{v:.6f}" for v in off))


def urdf_hull_in_a_drawer_s_path(tw, root):
    """A 1 cm plate on the cabinet where a drawer's back wall is when closed: the drawer is free at
    both observed states (it is open in both) but runs into the plate on the way in."""
    j = _drawers(tw)[0]
    closed = tw.part_poses({**tw.zero_config(), j.name: j.lower})[j.child]
    v = tw.mesh(j.child).vertices @ closed[:3, :3].T + closed[:3, 3]
    a = np.asarray(j.axis, float) / np.linalg.norm(j.axis)
    assert all(q - j.lower > 0.03 for q in j.states.values())  # open in both states
    s = v @ a
    centre = v.mean(0) + (s.min() + 0.006 - v.mean(0) @ a) * a
    # the plate's x along the axis, its other sides across the drawer (60 % of its width and height)
    x = a
    y = np.cross([0.0, 0.0, 1.0], x) if abs(x[2]) < 0.9 else np.cross([0.0, 1.0, 0.0], x)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    span = [0.6 * np.ptp(v @ y), 0.6 * np.ptp(v @ z)]
    rpy = Rotation.from_matrix(np.c_[x, y, z]).as_euler("xyz")
    base = root.find(f"link[@name='{j.parent}']")
    col = ET.SubElement(base, "collision", name="plate")
    ET.SubElement(col, "origin", xyz=" ".join(f"{c:.6f}" for c in centre), rpy=" ".join(f"{c:.6f}" for c in rpy))
    ET.SubElement(ET.SubElement(col, "geometry"), "box", size=f"0.01 {span[0]:.6f} {span[1]:.6f}")


def urdf_wrong_parent(tw, root):
    a, b = _drawers(tw)[:2]
    root.find(f"joint[@name='{b.name}']/parent").set("link", a.child)


URDF_FAULTS = {
    "axis flipped": (urdf_axis_flipped, {"structure", "replay"}),
    "limits in degrees": (urdf_limits_in_degrees, {"joint_ranges"}),
    "state outside the range": (urdf_state_outside_range, {"joint_ranges"}),
    "zero-mass moving link": (urdf_zero_mass, {"load", "mass"}),
    "inverted inertia": (urdf_inverted_inertia, {"load", "mass"}),
    "collision piece deep in its neighbour": (urdf_collision_overlap, {"contacts"}),
    "joint on the wrong parent": (urdf_wrong_parent, {"structure"}),
    "cabinet hull in a drawer's path": (urdf_hull_in_a_drawer_s_path, {"sweep", "push:prismatic"}),
}


# ------------------------------------------------------------------------------------------ MJCF
def _mj_joint(root, name):
    return root.find(f".//joint[@name='{name}']")


def mjcf_axis_flipped(tw, root):
    j = _mj_joint(root, _revolute(tw).name)
    j.set("axis", " ".join(str(-float(v)) for v in j.get("axis").split()))


def mjcf_limits_in_degrees(tw, root):
    j = _mj_joint(root, _revolute(tw).name)
    j.set("range", " ".join(str(math.degrees(float(v))) for v in j.get("range").split()))


def mjcf_state_outside_range(tw, root):
    j = _revolute(tw)
    _mj_joint(root, j.name).set("range", f"0 {0.5 * j.states['start']}")


def mjcf_zero_mass(tw, root):
    root.find(f".//body[@name='{_drawers(tw)[0].child}']/inertial").set("mass", "0")


def mjcf_inverted_inertia(tw, root):
    el = root.find(f".//body[@name='{_drawers(tw)[0].child}']/inertial")
    vals = [float(v) for v in el.get("fullinertia").split()]
    vals[0] = -abs(vals[0])
    el.set("fullinertia", " ".join(map(str, vals)))


def mjcf_collision_overlap(tw, root):
    off = _neighbour_offset(tw) * 0.9
    for g in root.findall(f".//body[@name='{_drawers(tw)[0].child}']/geom[@class='collision']"):
        g.set("pos", " ".join(f"{v:.6f}" for v in off))


def mjcf_wrong_parent(tw, root):
    a, b = _drawers(tw)[:2]
    body_b = root.find(f".//body[@name='{b.child}']")
    parent = root.find(f".//body[@name='{b.child}']/..")
    parent.remove(body_b)
    root.find(f".//body[@name='{a.child}']").append(body_b)


MJCF_FAULTS = {
    "axis flipped": (mjcf_axis_flipped, {"structure", "replay"}),
    "limits in degrees": (mjcf_limits_in_degrees, {"joint_ranges"}),
    "state outside the range": (mjcf_state_outside_range, {"joint_ranges"}),
    "zero-mass moving link": (mjcf_zero_mass, {"load", "mass"}),
    "inverted inertia": (mjcf_inverted_inertia, {"load", "mass"}),
    "collision piece deep in its neighbour": (mjcf_collision_overlap, {"contacts"}),
    "joint on the wrong parent": (mjcf_wrong_parent, {"structure"}),
}


def _checks_failed(report):
    return {c.check for c in report.failures}


@pytest.mark.parametrize("fault", list(URDF_FAULTS))
def test_urdf_fault_is_caught(good, tmp_path, fault):
    tw, folder, f = _copy(good, tmp_path, "urdf")
    tree = ET.parse(f)
    URDF_FAULTS[fault][0](tw, tree.getroot())
    tree.write(f)
    report = validate(folder, twin=tw)
    assert not report.ok, f"{fault} not caught:\n{report.table()}"
    assert _checks_failed(report) & URDF_FAULTS[fault][1], report.table()


@pytest.mark.parametrize("fault", list(MJCF_FAULTS))
def test_mjcf_fault_is_caught(good, tmp_path, fault):
    tw, folder, f = _copy(good, tmp_path, "mjcf")
    tree = ET.parse(f)
    MJCF_FAULTS[fault][0](tw, tree.getroot())
    tree.write(f)
    report = validate(folder, twin=tw)
    assert not report.ok, f"{fault} not caught:\n{report.table()}"
    assert _checks_failed(report) & MJCF_FAULTS[fault][1], report.table()


@pytest.mark.parametrize("fmt", ["urdf", "mjcf"])
def test_missing_mesh_file_is_caught(good, tmp_path, fmt):
    tw, folder, _ = _copy(good, tmp_path, fmt)
    next((folder / "meshes").glob(f"{_drawers(tw)[0].child}_collision_0.obj")).unlink()
    report = validate(folder, twin=tw)
    assert not report.ok and "load" in _checks_failed(report), report.table()


# ------------------------------------------------------------------------------------------ USD
def _usd_edit(f, fn):
    from pxr import Usd

    stage = Usd.Stage.Open(str(f))
    fn(stage)
    stage.GetRootLayer().Save()


def _usd_joint(stage, name):
    return next(p for p in stage.Traverse() if p.GetName() == name)


def usd_axis_flipped(tw, stage):
    from pxr import Gf

    prim = _usd_joint(stage, _revolute(tw).name)
    flip = Gf.Quatf(0.0, Gf.Vec3f(0, 1, 0))  # 180 deg about Y: X -> -X
    for a in ("physics:localRot0", "physics:localRot1"):
        attr = prim.GetAttribute(a)
        attr.Set(attr.Get() * flip)


def usd_limits_in_radians(tw, stage):
    prim = _usd_joint(stage, _revolute(tw).name)
    for a in ("physics:lowerLimit", "physics:upperLimit"):
        attr = prim.GetAttribute(a)
        attr.Set(float(math.radians(attr.Get())))


def usd_joint_frame_off(tw, stage):
    from pxr import Gf

    prim = _usd_joint(stage, _drawers(tw)[0].name)
    attr = prim.GetAttribute("physics:localPos1")
    attr.Set(attr.Get() + Gf.Vec3f(0.1, 0, 0))


def usd_missing_body(tw, stage):
    from pxr import Sdf

    prim = _usd_joint(stage, _drawers(tw)[0].name)
    prim.GetRelationship("physics:body1").SetTargets([Sdf.Path("/nowhere/body")])


USD_FAULTS = {
    "axis flipped": (usd_axis_flipped, {"structure", "replay"}),
    "limits in radians where USD wants degrees": (usd_limits_in_radians, {"structure", "joint_ranges"}),
    "joint frame disagrees with the bodies": (usd_joint_frame_off, {"fk_vs_authored", "replay"}),
    "joint on a missing body": (usd_missing_body, {"usd_validation", "load", "structure"}),
}


@pytest.mark.parametrize("fault", list(USD_FAULTS))
def test_usd_fault_is_caught(good, tmp_path, fault):
    tw, folder, f = _copy(good, tmp_path, "usd")
    _usd_edit(f, lambda st: USD_FAULTS[fault][0](tw, st))
    report = validate(folder, twin=tw)
    assert not report.ok, f"{fault} not caught:\n{report.table()}"
    assert _checks_failed(report) & USD_FAULTS[fault][1], report.table()


def test_a_drawer_free_at_its_states_but_blocked_on_the_way_in_fails_sweep_and_push(good, tmp_path):
    tw, folder, f = _copy(good, tmp_path, "urdf")
    tree = ET.parse(f)
    urdf_hull_in_a_drawer_s_path(tw, tree.getroot())
    tree.write(f)
    report = validate(folder, twin=tw)
    failed = {(c.check, c.simulator) for c in report.failures}
    # MuJoCo collides a URDF's parts with its fixed base; PyBullet never collides a link with its parent.
    assert {("sweep", "mujoco/urdf"), ("push:prismatic", "mujoco/urdf")} <= failed, report.table()
    assert not any(c.simulator == "pybullet/urdf" for c in report.failures), report.table()
    contacts = next(c for c in report.checks if c.check == "contacts" and c.simulator == "mujoco/urdf")
    assert contacts.passed, contacts  # nothing overlaps at the observed states: only the sweep sees it
    drawer = _drawers(tw)[0]
    assert drawer.name in next(c.detail for c in report.failures if c.check == "push:prismatic")


def test_good_export_passes_and_exit_codes(good, tmp_path, capsys):
    from twin.app.cli import main

    tw, out = good
    report = validate(out, twin=tw)
    assert report.ok, report.table()
    twin_dir = tmp_path / "tw"
    tw.save(twin_dir)
    assert main(["validate", str(out), "--twin", str(twin_dir), "--json", str(tmp_path / "r.json")]) == 0
    import json

    data = json.loads((tmp_path / "r.json").read_text())
    assert data["ok"] and len(data["checks"]) == len(report.checks)
    # A broken copy exits 1; unusable input exits 2.
    _, folder, f = _copy(good, tmp_path, "mjcf")
    tree = ET.parse(f)
    mjcf_axis_flipped(tw, tree.getroot())
    tree.write(f)
    assert main(["validate", str(folder), "--twin", str(twin_dir)]) == 1
    assert main(["validate", str(tmp_path / "nothing-here")]) == 2


FAULT_COUNT = len(URDF_FAULTS) + len(MJCF_FAULTS) + len(USD_FAULTS) + 2


def _door_rebased_to_its_start(tmp_path, line_through_centre: bool):
    """The oblique door (twin.synth.oblique) as a reconstruction writes it: its zero pose is the open
    start state; ``line_through_centre``: the hinge line moved to the open door's centre line (the
    mirror solution of a symmetric slab), else on its true edge."""
    from twin.synth.objects import draw_states
    from twin.synth.oblique import write_oblique_door
    from twin.urdf_import import load_urdf

    tw = load_urdf(write_oblique_door(tmp_path / "model", 9.0))
    draw_states(tw, np.random.default_rng(4))
    j = tw.movable_joints[0]
    q0, q1 = j.states["start"], j.states["end"]
    tw.mesh(j.child).apply_transform(j.motion(q0))
    j.states, j.lower, j.upper = {"start": 0.0, "end": q1 - q0}, min(0.0, q1 - q0) - 0.1, max(0.0, q1 - q0) + 0.1
    if line_through_centre:
        c = np.asarray(tw.mesh(j.child).vertices).mean(0)
        j.origin = c
        j.states["end"] = j.states["end"] + np.pi  # the mirror: half a turn more, about the centre line
        j.lower, j.upper = j.lower, j.upper + np.pi
    return tw


@pytest.mark.parametrize("mirror", [False, True])
def test_a_door_turning_about_its_own_centre_line_fails_hinge_attachment(tmp_path, mirror):
    tw = _door_rebased_to_its_start(tmp_path, mirror)
    out = tmp_path / "export"
    export_twin(tw, out, formats=["mjcf"], options=ExportOptions(collision=CollisionOptions(method="hull", cache_dir=None)))
    report = validate(out, checks=("replay",))
    hinge = [c for c in report.checks if c.check == "hinge_attachment"]
    assert len(hinge) == 1, report.table()
    assert hinge[0].status == ("fail" if mirror else "pass"), report.table()
    assert (hinge[0].value > 0.7) if mirror else (hinge[0].value < 0.1), report.table()
