"""The twin format: round trips, forward kinematics, and errors that name the field."""

import json

import numpy as np
import pytest
import trimesh

from twin.errors import TwinFormatError
from twin.geometry import rotation_about_axis
from twin.model import Joint, Part, Twin


def small_twin() -> Twin:
    base = trimesh.creation.box(extents=[1, 1, 1])
    door = trimesh.creation.box(extents=[0.5, 0.05, 1])
    door.apply_translation([0.25, -0.55, 0])
    knob = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    knob.apply_translation([0.45, -0.6, 0])
    parts = [Part("base", "meshes/base.ply", trimesh=base), Part("door", "meshes/door.ply", trimesh=door),
             Part("knob", "meshes/knob.ply", trimesh=knob)]
    joints = [Joint("hinge", "revolute", "base", "door", np.array([0.0, -0.55, 0.0]), np.array([0.0, 0.0, -1.0]),
                    0.0, 2.0, {"start": 1.2, "end": 0.5}),
              Joint("slide", "prismatic", "door", "knob", np.zeros(3), np.array([1.0, 0.0, 0.0]),
                    0.0, 0.1, {"start": 0.05, "end": 0.02})]
    return Twin("t", parts, joints)


def test_save_load_round_trip(tmp_path):
    tw = small_twin()
    tw.save(tmp_path / "tw")
    again = Twin.load(tmp_path / "tw")
    assert again.to_json() == tw.to_json()
    for p in tw.parts:
        np.testing.assert_allclose(again.mesh(p.name).vertices, tw.mesh(p).vertices, atol=1e-6)


def test_forward_kinematics_nested_chain():
    tw = small_twin()
    poses = tw.part_poses({"hinge": np.pi / 2, "slide": 0.1})
    R = rotation_about_axis([0, 0, -1], np.pi / 2)
    o = np.array([0.0, -0.55, 0.0])
    # The knob first slides 0.1 along the door's (canonical) x, then turns with the door.
    p = np.array([0.45, -0.6, 0.0])
    expected = R @ (p + [0.1, 0, 0] - o) + o
    got = poses["knob"][:3, :3] @ p + poses["knob"][:3, 3]
    np.testing.assert_allclose(got, expected, atol=1e-12)
    assert np.allclose(poses["base"], np.eye(4))


def _write_and_break(tmp_path, mutate):
    tw = small_twin()
    tw.save(tmp_path / "tw")
    path = tmp_path / "tw" / "twin.json"
    data = json.loads(path.read_text())
    mutate(data)
    path.write_text(json.dumps(data))
    return tmp_path / "tw"


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.pop("parts"), r"field 'parts': missing"),
    (lambda d: d["joints"][0].__setitem__("axis", [0, 0, 0]), r"joints\[0\]\.axis': is zero"),
    (lambda d: d["joints"][0].__setitem__("axis", [0, 0, 2]), r"joints\[0\]\.axis': has length 2"),
    (lambda d: d["joints"][0].__setitem__("axis", [0, "a", 1]), r"joints\[0\]\.axis': expected 3 numbers"),
    (lambda d: d["joints"][0]["limits"].__setitem__("lower", 3.0), r"joints\[0\]\.limits': lower 3 > upper 2"),
    (lambda d: d["joints"][0].__setitem__("type", "ball"), r"joints\[0\]\.type': got 'ball'"),
    (lambda d: d["joints"][0].__setitem__("parent", "nowhere"), r"joints\[0\]\.parent': 'nowhere' is not a part"),
    (lambda d: d["joints"].pop(0), r"exactly one root part"),
    (lambda d: d.__setitem__("format_version", "9.0"), r"format_version': version '9.0' is not supported"),
    (lambda d: d["parts"][1].__setitem__("mesh", "../outside.ply"), r"parts\[1\]\.mesh': expected a path inside"),
    (lambda d: d["parts"][0].__setitem__("color", [2, 0, 0]), r"parts\[0\]\.color"),
])
def test_bad_twin_files_name_the_field(tmp_path, mutate, match):
    d = _write_and_break(tmp_path, mutate)
    with pytest.raises(TwinFormatError, match=match) as exc:
        Twin.load(d)
    assert "twin.json" in str(exc.value)


def test_missing_mesh_file(tmp_path):
    tw = small_twin()
    tw.save(tmp_path / "tw")
    (tmp_path / "tw" / "meshes" / "door.ply").unlink()
    with pytest.raises(TwinFormatError, match=r"door\.ply does not exist"):
        Twin.load(tmp_path / "tw")


def test_save_is_atomic(tmp_path):
    tw = small_twin()
    tw.save(tmp_path / "tw")
    before = (tmp_path / "tw" / "twin.json").read_text()
    tw.joints[0].lower = 5.0  # invalid: lower > upper
    with pytest.raises(TwinFormatError):
        tw.save(tmp_path / "tw")
    assert (tmp_path / "tw" / "twin.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tw"]  # no temporary folder left behind
