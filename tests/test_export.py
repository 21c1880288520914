"""twin export on ground-truth twins: every format loads, poses agree with the twin, mass is real."""

import json

import numpy as np
import pytest
import trimesh

from export import CollisionOptions, ExportOptions, export_twin
from twin.errors import AssetError, InputError, TwinFormatError
from twin.synth.categories import CATEGORIES
from twin.synth.objects import make_object


@pytest.fixture(scope="session")
def collision_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("coacd-cache")


def fast_opts(cache, **kw):
    return ExportOptions(collision=CollisionOptions.fast(cache_dir=cache), **kw)


# Every category at its largest part count, and the 20-part storage unit.
ALL = [(c, allowed[-1]) for c, (_, allowed, _) in CATEGORIES.items()]
if ("storage", 20) not in ALL:
    ALL.append(("storage", 20))


@pytest.mark.slow
@pytest.mark.parametrize("category, parts", ALL)
def test_every_category_exports_and_validates(category, parts, tmp_path, collision_cache):
    from sim_tests import validate

    tw = make_object(category, parts, seed=11)
    res = export_twin(tw, tmp_path / "out", options=fast_opts(collision_cache))
    assert set(res.files) == {"urdf", "mjcf", "usd"}
    report = validate(tmp_path / "out", twin=tw)
    assert report.ok, report.table()
    names = {c.check for c in report.checks}
    assert {"load", "structure", "replay", "geometry", "joint_ranges", "mass", "usd_validation",
            "usd_physics_parse", "fk_vs_authored", "contacts", "sweep", "collision_pieces"} <= names
    kinds = {j.type for j in tw.movable_joints}
    assert {f"push:{k}" for k in kinds} <= names
    # Replay was checked in every simulator that has kinematics.
    replayed = {c.simulator for c in report.checks if c.check == "replay" and c.status == "pass"}
    assert replayed == {"mujoco/mjcf", "mujoco/urdf", "pybullet/urdf", "yourdfpy/urdf", "newton/usd"}
    # Mass comes from the walls: never more than the part's (closed) mesh would weigh solid, and
    # every piece is convex.
    density = ExportOptions().density
    for lk in res.asset.links:
        solid = density * abs(tw.mesh(lk.name).volume)
        assert 0 < lk.inertial.mass <= solid * (1 + 1e-6), lk.name
        for p in lk.collision:
            assert p.is_convex and p.is_watertight


def test_a_drawer_s_thin_back_wall_runs_free_from_closed_to_open(tmp_path, collision_cache):
    """storage 5p seed 0: its drawers are open in both states. Carved only at sampled positions
    10 cm apart, the cabinet kept hulls a 1.5 cm back wall passes between two samples: in MuJoCo
    (which collides a URDF's parts with the fixed base) the drawer stuck 1 cm out of closed and
    another could not be pushed in at all. Carved with each piece's swept hull, both run free."""
    from sim_tests import validate

    tw = make_object("storage", 5, seed=0)
    export_twin(tw, tmp_path / "o", formats=["urdf"], options=fast_opts(collision_cache))
    report = validate(tmp_path / "o", twin=tw, checks=("sweep", "push"))
    assert report.ok, report.table()
    checked = {(c.check, c.simulator) for c in report.checks}
    assert {("sweep", "mujoco/urdf"), ("push:prismatic", "mujoco/urdf"), ("push:revolute", "mujoco/urdf"),
            ("push:prismatic", "pybullet/urdf")} <= checked


def test_visual_geometry_carries_no_mass(tmp_path, collision_cache):
    import mujoco

    tw = make_object("storage", 4, seed=2)
    res = export_twin(tw, tmp_path / "o", formats=["mjcf"], options=fast_opts(collision_cache))
    m = mujoco.MjModel.from_xml_path(str(res.files["mjcf"]))
    total = sum(lk.inertial.mass for lk in res.asset.links)
    assert m.body_mass[1:].sum() == pytest.approx(total, rel=1e-6)
    vis = [g for g in range(m.ngeom) if m.geom_group[g] == 2]
    assert vis and all(m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0 for g in vis)
    col = [g for g in range(m.ngeom) if m.geom_group[g] == 3]
    assert len(col) == sum(len(lk.collision) for lk in res.asset.links)


def test_total_mass_and_density_overrides(tmp_path, collision_cache):
    tw = make_object("fridge", 3, seed=1)
    res = export_twin(tw, tmp_path / "a", formats=["urdf"], options=fast_opts(collision_cache, total_mass=42.0))
    assert sum(lk.inertial.mass for lk in res.asset.links) == pytest.approx(42.0, rel=1e-9)
    door = tw.movable_joints[0].child
    res2 = export_twin(tw, tmp_path / "b", formats=["urdf"],
                       options=fast_opts(collision_cache, part_density={door: 100.0}))
    res0 = export_twin(tw, tmp_path / "c", formats=["urdf"], options=fast_opts(collision_cache))
    assert res2.asset.link(door).inertial.mass == pytest.approx(res0.asset.link(door).inertial.mass * 100.0
                                                                / ExportOptions().density, rel=1e-9)
    for lk in res2.asset.links:
        if lk.name != door:
            assert lk.inertial.mass == pytest.approx(res0.asset.link(lk.name).inertial.mass, rel=1e-9)


def test_inertia_is_physical_and_matches_a_box():
    from export.mass import check, from_pieces

    box = trimesh.creation.box(extents=[0.2, 0.4, 0.6])
    mp = from_pieces([box], 1000.0)
    m = 1000.0 * 0.2 * 0.4 * 0.6
    np.testing.assert_allclose(np.diag(mp.inertia), [m / 12 * (0.4**2 + 0.6**2), m / 12 * (0.2**2 + 0.6**2),
                                                     m / 12 * (0.2**2 + 0.4**2)], rtol=1e-9)
    # Two halves give the same as the whole (parallel-axis theorem).
    a = trimesh.creation.box(extents=[0.2, 0.4, 0.3]); a.apply_translation([0, 0, 0.15])
    b = trimesh.creation.box(extents=[0.2, 0.4, 0.3]); b.apply_translation([0, 0, -0.15])
    np.testing.assert_allclose(from_pieces([a, b], 1000.0).inertia, mp.inertia, rtol=1e-9, atol=1e-12)
    check(mp, "box", 1e-4, 1e-8)


def test_coacd_crash_falls_back_to_the_hull_and_says_so(monkeypatch, tmp_path):
    import export.collision as col

    # A worker that dies of a segmentation fault, as CoACD has on self-intersecting input.
    monkeypatch.setattr(col, "WORKER", ["-c", "import os, signal, sys; sys.stderr.write('boom'); os.kill(os.getpid(), signal.SIGSEGV)"])
    mesh = trimesh.creation.annulus(r_min=0.1, r_max=0.2, height=0.1)
    d = col.decompose(mesh, "ring", CollisionOptions(cache_dir=None))
    assert d.method == "hull-fallback" and "code -11" in d.note and "boom" in d.note
    assert len(d.hulls) == 1 and d.hulls[0].is_convex


def test_coacd_crash_is_retried_with_preprocessing_before_falling_back(monkeypatch):
    import export.collision as col

    # A worker that crashes unless CoACD's manifold pre-processing is on, then returns a box.
    script = ("import json, os, signal, sys, numpy as np, trimesh; d = np.load(sys.argv[1]); "
              "kw = json.loads(str(d['kwargs'])); "
              "kw['preprocess_mode'] == 'on' or os.kill(os.getpid(), signal.SIGSEGV); "
              "b = trimesh.creation.box(extents=(0.3, 0.3, 0.1)); "
              "np.savez(sys.argv[2], count=np.array(1), v0=b.vertices, f0=b.faces)")
    monkeypatch.setattr(col, "WORKER", ["-c", script])
    mesh = trimesh.creation.annulus(r_min=0.1, r_max=0.2, height=0.1)  # closed: pre-processing off at first
    d = col.decompose(mesh, "ring", CollisionOptions(cache_dir=None))
    assert d.method == "coacd" and "code -11" in d.note and "retried" in d.note
    assert len(d.hulls) == 1 and d.hulls[0].volume == pytest.approx(0.009, rel=1e-6)


def test_coacd_hang_times_out(monkeypatch):
    import time

    import export.collision as col

    monkeypatch.setattr(col, "WORKER", ["-c", "import time; time.sleep(120)"])
    t0 = time.monotonic()
    d = col.decompose(trimesh.creation.box(), "box", CollisionOptions(cache_dir=None, timeout_s=1.5))
    assert d.method == "hull-fallback" and "longer than 1.5 s" in d.note
    assert time.monotonic() - t0 < 20  # the worker was killed, not waited for
    assert not col._WORKERS


def test_decomposition_cache_is_used(tmp_path):
    import export.collision as col

    mesh = trimesh.creation.annulus(r_min=0.1, r_max=0.2, height=0.1)
    opts = CollisionOptions.fast(cache_dir=tmp_path)
    first = col.decompose(mesh, "ring", opts)
    second = col.decompose(mesh, "ring", opts)
    assert not first.cached and second.cached and first.method == "coacd"
    assert len(first.hulls) == len(second.hulls) > 1


def test_carving_is_cached_and_recomputed_when_a_joint_range_changes(tmp_path, monkeypatch):
    """An unchanged twin reads its carving back (the same pieces, no cut made); a wider joint range
    sweeps other poses, so it is carved anew."""
    import export.asset as asset_mod

    tw = make_object("storage", 3, seed=0)
    opts = ExportOptions(collision=CollisionOptions(method="hull", cache_dir=tmp_path / "cache"))
    first = asset_mod.build_asset(tw, opts)
    assert list((tmp_path / "cache").glob("carve-*.npz"))
    cuts = []
    real = asset_mod.carve_pieces
    monkeypatch.setattr(asset_mod, "carve_pieces", lambda *a, **k: cuts.append(1) or real(*a, **k))
    second = asset_mod.build_asset(tw, opts)
    assert not cuts and second.notes == first.notes
    for a, b in zip(first.links, second.links):
        assert len(a.collision) == len(b.collision)
        for p, q in zip(a.collision, b.collision):
            assert np.array_equal(p.vertices, q.vertices) and np.array_equal(p.faces, q.faces)
    tw.movable_joints[0].upper *= 1.2
    asset_mod.build_asset(tw, opts)
    assert cuts and len(list((tmp_path / "cache").glob("carve-*.npz"))) == 2


def test_carving_removes_parent_collision_inside_children():
    from export.collision import _overlap_volume, carve_pieces

    parent = trimesh.creation.box(extents=[1, 1, 1])
    child = trimesh.creation.box(extents=[0.4, 0.4, 0.4])
    child.apply_translation([0.4, 0, 0])
    pieces, n = carve_pieces([parent], [child])
    assert n == 1
    assert all(p.is_convex for p in pieces)
    assert sum(_overlap_volume(p, child) for p in pieces) < 1e-9
    assert sum(p.volume for p in pieces) == pytest.approx(1.0 - 0.4 * 0.4 * 0.3, rel=1e-6)


def test_reconstructed_twins_get_the_scan_search(monkeypatch):
    """Reconstructed parts are closed shells around a scan; the default CoACD search cut one 5-part
    unit into 1,017 pieces in 436 s. Twins from twin reconstruct must get the scan settings."""
    import export.asset as asset

    seen = []

    def fake(meshes, opts, progress=None):
        seen.append(opts)
        raise RuntimeError("stop here")

    monkeypatch.setattr(asset, "decompose_all", fake)
    for source, scanned in (("twin synth", False), ("twin reconstruct", True)):
        tw = make_object("box", 2, seed=0)
        tw.provenance = {"source": source}
        with pytest.raises(RuntimeError, match="stop here"):
            asset.build_asset(tw, ExportOptions())
        assert seen[-1].scanned is scanned
        kw = seen[-1].coacd_kwargs(closed=True)
        assert (kw["threshold"] == seen[-1].scan_search["threshold"]) is scanned
        assert kw["preprocess_mode"] == "off"  # a closed shell needs no manifold pre-processing


# ------------------------------------------------------------------------------------------ bad input
@pytest.fixture
def saved_twin(tmp_path):
    tw = make_object("box", 2, seed=0)
    tw.save(tmp_path / "tw")
    return tmp_path / "tw"


def _edit(twin_dir, fn):
    p = twin_dir / "twin.json"
    d = json.loads(p.read_text())
    fn(d)
    p.write_text(json.dumps(d))


@pytest.mark.parametrize("mutate, err, match", [
    (lambda d: d["joints"][0].__setitem__("axis", [0, 0, 0]), TwinFormatError, "is zero"),
    (lambda d: d["joints"][0].__setitem__("axis", [0, 0.5, 0]), TwinFormatError, "expected a unit vector"),
    (lambda d: d["joints"][0]["limits"].update(lower=2.0, upper=1.0), TwinFormatError, "lower 2 > upper 1"),
])
def test_bad_twin_is_refused_with_no_output(saved_twin, tmp_path, mutate, err, match):
    _edit(saved_twin, mutate)
    with pytest.raises(err, match=match):
        export_twin(saved_twin, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_missing_mesh_is_refused(saved_twin, tmp_path):
    next((saved_twin / "meshes").glob("lid*.ply")).unlink()
    with pytest.raises(TwinFormatError, match="does not exist"):
        export_twin(saved_twin, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_degenerate_part_is_refused(saved_twin, tmp_path):
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 2], [1, 3, 2]])
    flat.export(next((saved_twin / "meshes").glob("lid*.ply")))
    with pytest.raises(InputError, match="degenerate"):
        export_twin(saved_twin, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_urdf_input_converts_and_validates(make_capture, tmp_path, collision_cache):
    from sim_tests import validate

    cap = make_capture("oven3", "oven", 3, seed=3)
    urdf = next((cap / "gt" / "urdf").glob("*.urdf"))
    res = export_twin(urdf, tmp_path / "conv", formats=["mjcf", "usd"], options=fast_opts(collision_cache))
    report = validate(tmp_path / "conv")
    assert report.ok, report.table()
    # Proper per-link decomposition: more than one convex piece for the hollow oven body.
    assert len(res.asset.link("base").collision) > 1


@pytest.mark.parametrize("content, match", [
    ('<robot name="r"><link name="a"><visual><geometry><mesh filename="../../etc/x.obj"/></geometry></visual></link></robot>',
     "outside the asset folder"),
    ('<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY e SYSTEM "file:///etc/passwd">]><robot name="&e;"></robot>', "ENTITY"),
])
def test_unsafe_urdf_is_refused(tmp_path, content, match):
    (tmp_path / "m").mkdir()
    f = tmp_path / "m" / "bad.urdf"
    f.write_text(content)
    with pytest.raises(AssetError, match=match):
        export_twin(f, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_cli_export_defaults_and_errors(tmp_path, monkeypatch, capsys):
    from twin.app.cli import main

    tw = make_object("laptop", 2, seed=0)
    monkeypatch.chdir(tmp_path)
    tw.save(tmp_path / "twin_out")  # where `twin reconstruct` writes by default
    assert main(["export", "--format", "mjcf", "--collision", "hull"]) == 0
    assert (tmp_path / "twin_out" / "export" / "mjcf" / f"{tw.name}.xml").exists()
    assert main(["export", str(tmp_path / "nope")]) == 2
    assert "no such twin folder" in capsys.readouterr().err
    assert main(["export", "--format", "obj"]) == 2


def _tree(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name not in ("export.json", ".twin-files.json")}


def test_an_unchanged_twin_folder_is_exported_from_the_cache(tmp_path, monkeypatch):
    """The second export of the same folder with the same options copies the first one's files (no
    asset is built); another density, or a changed mesh file, is exported afresh."""
    import export.asset as ex

    tw = make_object("storage", 3, seed=0)
    tw.save(tmp_path / "twin")
    opts = ExportOptions(collision=CollisionOptions(method="hull", cache_dir=tmp_path / "cache"))
    first = export_twin(tmp_path / "twin", tmp_path / "a", options=opts)
    builds = []
    real = ex.build_asset
    monkeypatch.setattr(ex, "build_asset", lambda *a, **k: builds.append(1) or real(*a, **k))
    second = export_twin(tmp_path / "twin", tmp_path / "b", options=opts)
    assert not builds and second.asset is None
    assert _tree(tmp_path / "a") == _tree(tmp_path / "b")
    summary = json.loads((tmp_path / "b" / "export.json").read_text())
    assert summary["from_cache"] and summary["files"]["mjcf"].startswith(str(tmp_path / "b"))
    assert summary["notes"][-1].startswith("copied from the export cache")
    assert second.summary()["total_mass_kg"] == first.summary()["total_mass_kg"]
    assert set(second.files) == {"urdf", "mjcf", "usd"} and all(f.is_file() for f in second.files.values())

    heavier = ExportOptions(collision=opts.collision, density=1200.0)
    third = export_twin(tmp_path / "twin", tmp_path / "c", options=heavier)
    assert builds and third.summary()["total_mass_kg"] == pytest.approx(2 * first.summary()["total_mass_kg"])
    builds.clear()
    mesh_file = tmp_path / "twin" / tw.parts[1].mesh
    m = trimesh.load(mesh_file, process=False)
    m.apply_scale(1.01)
    m.export(mesh_file)
    export_twin(tmp_path / "twin", tmp_path / "d", options=opts)
    assert builds


def test_an_unreadable_export_cache_entry_is_exported_afresh(tmp_path):
    import shutil

    tw = make_object("microwave", 2, seed=0)
    tw.save(tmp_path / "twin")
    opts = ExportOptions(collision=CollisionOptions(method="hull", cache_dir=tmp_path / "cache"))
    export_twin(tmp_path / "twin", tmp_path / "a", options=opts, formats=["mjcf"])
    (entry,) = (tmp_path / "cache").glob("export-*")
    (entry / "export.json").write_text("{not json")
    res = export_twin(tmp_path / "twin", tmp_path / "b", options=opts, formats=["mjcf"])
    assert res.asset is not None and (tmp_path / "b" / "mjcf").is_dir()
    assert json.loads((entry / "export.json").read_text())["files"]  # the bad entry was replaced
    shutil.rmtree(entry)
    assert export_twin(tmp_path / "twin", tmp_path / "c", options=opts, formats=["mjcf"]).asset is not None
    assert list((tmp_path / "cache").glob("export-*"))  # stored again


def test_carve_leaves_exactly_the_piece_minus_the_cutter():
    """Random convex pieces cut by random boxes: the remnants are closed convex solids whose volume is
    the piece's minus the overlap (manifold3d's boolean), and none reaches into the cutter."""
    import manifold3d as mf

    from export.collision import carve

    rng = np.random.default_rng(7)
    for _ in range(40):
        piece = trimesh.convex.convex_hull(rng.normal(size=(30, 3)) * rng.uniform(0.05, 0.3, 3))
        cutter = trimesh.creation.box(extents=rng.uniform(0.05, 0.4, 3))
        pose = trimesh.transformations.random_rotation_matrix(rng.random(3))
        pose[:3, 3] = rng.normal(size=3) * 0.1
        cutter.apply_transform(pose)
        rest = carve(piece, cutter)
        man = [mf.Manifold.hull_points(np.asarray(m.vertices, np.float64)) for m in (piece, cutter)]
        expected = (man[0] - man[1]).volume()
        assert sum(r.volume for r in rest) == pytest.approx(expected, rel=1e-4, abs=1e-8)
        for r in rest:
            assert r.is_watertight and r.is_convex and r.volume > 0
            inside = mf.Manifold.hull_points(np.asarray(r.vertices, np.float64)) ^ man[1]
            assert inside.volume() < 1e-9
