"""PartNet-Mobility-style models (defective meshes, size-normalised, nested and continuous joints)
through intake, mass, export, validation and synth. The models are generated
(twin.synth.partnet_style); the dataset's own files may not be redistributed."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from export import CollisionOptions, ExportOptions, export_twin
from export.asset import build_asset
from export.collision import _overlap_volume
from twin.synth.partnet_style import write_cabinet
from twin.urdf_import import CONTINUOUS_LIMIT, load_urdf


@pytest.fixture(scope="module")
def cabinet(tmp_path_factory):
    return write_cabinet(tmp_path_factory.mktemp("partnet") / "cabinet")


def test_intake_merges_fixed_links_and_keeps_a_joint_on_a_joint(cabinet):
    tw = load_urdf(cabinet.urdf, cabinet.scale)
    assert sorted(p.name for p in tw.parts) == ["base", "link_door", "link_drawer", "link_knob"]
    knob = next(j for j in tw.joints if j.child == "link_knob")
    assert knob.parent == "link_door" and knob.type == "revolute"
    assert (knob.lower, knob.upper) == (-CONTINUOUS_LIMIT, CONTINUOUS_LIMIT)  # continuous: nearly a turn either way
    assert CONTINUOUS_LIMIT < np.pi
    drawer = next(j for j in tw.joints if j.child == "link_drawer")
    assert drawer.upper == pytest.approx(0.8 * cabinet.size[1], rel=1e-5)  # --scale applies to prismatic limits
    W, D, H = cabinet.size
    ext = np.ptp(tw.mesh("base").vertices, axis=0)
    assert np.allclose(ext, [W, D, H], atol=2e-3)  # metres after scaling (the fixed sub-links' rotations undone)
    for p in tw.parts:
        m = tw.mesh(p)
        assert len(m.vertices) <= 3 * len(m.faces)  # vertices merged, unreferenced ones gone
        assert np.all(m.area_faces > 0)


def test_hollow_model_weighs_its_boards(cabinet):
    tw = load_urdf(cabinet.urdf, cabinet.scale)
    asset = build_asset(tw, ExportOptions(collision=CollisionOptions(method="hull", cache_dir=None)))
    rho = ExportOptions().density
    for lk in asset.links:
        truth = rho * cabinet.solid_volume["link_body" if lk.name == "base" else lk.name]
        assert lk.inertial.mass == pytest.approx(truth, rel=0.05), lk.name
    old = build_asset(tw, ExportOptions(mass_model="collision", collision=CollisionOptions(method="hull", cache_dir=None)))
    assert old.link("base").inertial.mass > 5 * asset.link("base").inertial.mass  # hulls fill the hollow body


def test_overlap_of_sliver_pieces_does_not_need_their_triangles_to_be_manifold():
    a = trimesh.creation.box(extents=(1, 1, 1))
    sliver = trimesh.Trimesh(np.array([[0, 0, 0], [0.3, 0, 0], [0, 0.3, 0], [0, 0, 1e-7], [0.3, 0, 1e-7]]),
                             np.array([[0, 1, 2], [0, 3, 1]]), process=False)  # open, not a manifold
    assert _overlap_volume(a, sliver) == pytest.approx(0.0, abs=1e-6)
    b = a.copy()
    b.apply_translation([0.5, 0, 0])
    assert _overlap_volume(a, b) == pytest.approx(0.5, rel=1e-6)


@pytest.mark.slow
def test_model_exports_and_validates_with_the_door_free_along_its_sweep(cabinet, tmp_path):
    from sim_tests import validate

    tw = load_urdf(cabinet.urdf, cabinet.scale)
    res = export_twin(tw, tmp_path / "out", options=ExportOptions(collision=CollisionOptions.fast(cache_dir=None)))
    report = validate(tmp_path / "out", twin=tw)
    assert report.ok, report.table()
    assert any("carved" in n and "link_door" in n for n in res.asset.notes)  # the edge's sweep was cut free
    total = sum(lk.inertial.mass for lk in res.asset.links)
    assert total == pytest.approx(ExportOptions().density * sum(cabinet.solid_volume.values()), rel=0.05)


def test_synth_renders_a_scaled_model_with_a_nested_joint(cabinet, tmp_path):
    out = tmp_path / "cap"
    r = subprocess.run([sys.executable, "-m", "twin.app.cli", "synth", "--urdf", str(cabinet.urdf), "--scale",
                        str(cabinet.scale), "--out", str(out), "--views", "2", "--test-views", "0",
                        "--resolution", "32", "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["parts"] == 4
    info = json.loads((out / "gt" / "trans.json").read_text())["trans_info"]
    assert len(info) == 3
    gt = load_urdf(next((out / "gt" / "urdf").glob("*.urdf")))
    knob = next(j for j in gt.joints if j.child == "link_knob")
    assert knob.parent == "link_door"
    assert np.allclose(np.ptp(gt.mesh("base").vertices, axis=0), cabinet.size, atol=2e-3)
