"""Bad input, as a new user gives it: every case is refused with exit 2 and one line naming the file (and the
field), nothing is written or deleted outside ``--out``, and nothing is read from outside the input folder.

Each case builds its input in ``tmp_path``, snapshots every file under ``tmp_path`` (paths, sizes, contents'
hashes), runs the command in-process through :func:`twin.app.cli.main`, and compares the snapshot afterwards.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from twin.app.cli import main
from twin.imageio import read_png, write_png

ROOT = Path(__file__).resolve().parent.parent


def snapshot(root: Path, skip: Path | None = None) -> dict[str, str]:
    """Every file and symlink under ``root`` (except under ``skip``) -> a hash of its bytes (or link target)."""
    out = {}
    for p in sorted(root.rglob("*")):
        if skip is not None and (p == skip or skip in p.parents):
            continue
        if p.is_symlink():
            out[str(p)] = "link:" + os.readlink(p)
        elif p.is_file():
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[str(p)] = "dir"
    return out


def refuse(tmp_path: Path, capsys, argv: list[str], out: Path | None, *expect: str) -> str:
    """Run ``twin argv``; assert exit 2, one line on stderr holding every ``expect``, and no change outside
    ``out`` (nor in ``out`` itself when it existed: a refusal writes nothing)."""
    before = snapshot(tmp_path)
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, f"exit {code}: {err}"
    assert len(err.splitlines()) == 1, err
    assert err.startswith("twin: error: ") and "Traceback" not in err, err
    for e in expect:
        assert e in err, f"{e!r} not in {err!r}"
    after = snapshot(tmp_path)
    assert after == before, f"changed: {sorted(set(after.items()) ^ set(before.items()))[:5]}"
    leftovers = [p for p in tmp_path.rglob(".*.tmp-*")]
    assert not leftovers, leftovers
    return err


# ----------------------------------------------------------------------------------------- twins
@pytest.fixture(scope="module")
def good_twin(tmp_path_factory) -> Path:
    from twin.synth.objects import make_object

    folder = tmp_path_factory.mktemp("twin") / "cabinet"
    make_object("storage", 3, 0).save(folder)
    return folder


def _twin_copy(good_twin: Path, tmp_path: Path) -> tuple[Path, dict]:
    t = tmp_path / "in_twin"
    shutil.copytree(good_twin, t)
    return t, json.loads((t / "twin.json").read_text())


def _set(path: str, value):
    def edit(d):
        keys = path.split(".")
        obj = d
        for k in keys[:-1]:
            obj = obj[int(k)] if k.isdigit() else obj[k]
        last = keys[-1]
        if last.isdigit():
            obj[int(last)] = value
        else:
            obj[last] = value
    return edit


def _two_joint_names(a: str, b: str):
    def edit(d):
        d["joints"][0]["name"], d["joints"][1]["name"] = a, b
    return edit


def _two_part_names(a: str, b: str):
    def edit(d):
        old = [d["parts"][1]["name"], d["parts"][2]["name"]]
        d["parts"][1]["name"], d["parts"][2]["name"] = a, b
        for j in d["joints"]:
            for k in ("parent", "child"):
                if j[k] in old:
                    j[k] = {old[0]: a, old[1]: b}[j[k]]
    return edit


TWIN_CASES = {
    "name_absolute": (_set("name", "/ESCAPED_ABS"), "name"),
    "name_climbs_out": (_set("name", "../../ESCAPED"), "name"),
    "name_with_slash": (_set("name", "a/b"), "name"),
    "name_empty": (_set("name", ""), "name"),
    "name_with_space": (_set("name", "my cabinet"), "name"),
    "name_not_a_string": (_set("name", 12), "name"),
    "part_name_climbs_out": (_two_part_names("../x", "door"), "name"),
    "part_name_empty": (_two_part_names("", "door"), "name"),
    "part_name_reserved": (_two_part_names("joints", "door"), "parts"),
    "part_names_duplicate": (_two_part_names("door", "door"), "duplicate"),
    "part_names_collide_after_sanitising": (_two_part_names("door-1", "door_1"), "door_1"),
    "joint_names_collide_after_sanitising": (_two_joint_names("joint-door-1", "joint_door_1"), "joint_door_1"),
    "joint_names_duplicate": (_two_joint_names("j", "j"), "duplicate"),
    "joint_name_empty": (_set("joints.0.name", ""), "joints[0].name"),
    "joint_name_with_slash": (_set("joints.0.name", "a/b"), "joints[0].name"),
    "joint_name_not_a_string": (_set("joints.0.name", ["x"]), "name"),
    "limit_huge": (_set("joints.0.limits.upper", 1e308), "limits"),
    "limit_huge_negative": (_set("joints.0.limits.lower", -1e308), "limits"),
    "limit_not_a_number": (_set("joints.0.limits.lower", "abc"), "limits.lower"),
    "limits_reversed": (_set("joints.0.limits", {"lower": 1.0, "upper": -1.0}), "limits"),
    "observed_states_not_strings": (_set("observed_states", [1, 2]), "observed_states"),
    "observed_states_a_string": (_set("observed_states", "start"), "observed_states"),
    "format_version_unknown": (_set("format_version", "9.0"), "format_version"),
    "parts_empty": (_set("parts", []), "parts"),
    "parts_not_a_list": (_set("parts", {"a": 1}), "parts"),
    "mesh_absolute": (_set("parts.0.mesh", "/etc/hostname"), "mesh"),
    "mesh_climbs_out": (_set("parts.0.mesh", "../outside.ply"), "mesh"),
    "mesh_missing": (_set("parts.0.mesh", "meshes/nothing.ply"), "mesh"),
    "axis_zero": (_set("joints.0.axis", [0, 0, 0]), "axis"),
    "axis_not_unit": (_set("joints.0.axis", [0, 0, 2]), "axis"),
    "axis_two_numbers": (_set("joints.0.axis", [0, 1]), "axis"),
    "origin_strings": (_set("joints.0.origin", ["a", "b", "c"]), "origin"),
    "joint_type_unknown": (_set("joints.0.type", "ball"), "type"),
    "joint_parent_unknown": (_set("joints.0.parent", "nowhere"), "parent"),
    "joint_child_is_parent": (lambda d: d["joints"][0].update(child=d["joints"][0]["parent"]), "child"),
    "color_out_of_range": (_set("parts.0.color", [2, 0, 0]), "color"),
    "density_negative": (_set("parts.0.density", -5), "density"),
    "mass_zero": (_set("parts.0.mass", 0), "mass"),
    "not_an_object": (lambda d: d.clear() or d.update({"x": 1}), "twin.json"),
}


@pytest.mark.parametrize("case", sorted(TWIN_CASES))
def test_export_refuses_a_bad_twin(good_twin, tmp_path, capsys, case):
    edit, field = TWIN_CASES[case]
    t, data = _twin_copy(good_twin, tmp_path)
    edit(data)
    (t / "twin.json").write_text(json.dumps(data))
    out = tmp_path / "out"
    err = refuse(tmp_path, capsys, ["export", str(t), "--out", str(out), "--collision", "hull", "--no-cache"], out,
                 "twin.json", field)
    assert not out.exists()
    assert not Path("/ESCAPED_ABS.urdf").exists(), err


def test_a_twin_name_that_climbs_out_writes_nothing_there(good_twin, tmp_path, capsys):
    """The reported escape: name '/abs/dir/ESCAPED' was used as the file name of every export."""
    t, data = _twin_copy(good_twin, tmp_path)
    target = tmp_path / "abs"
    target.mkdir()
    data["name"] = str(target / "ESCAPED")
    (t / "twin.json").write_text(json.dumps(data))
    refuse(tmp_path, capsys, ["export", str(t), "--out", str(tmp_path / "out"), "--collision", "hull"], None, "name")
    assert list(target.iterdir()) == []


def test_twin_json_that_is_a_folder(good_twin, tmp_path, capsys):
    t, _ = _twin_copy(good_twin, tmp_path)
    (t / "twin.json").unlink()
    (t / "twin.json").mkdir()
    refuse(tmp_path, capsys, ["export", str(t), "--out", str(tmp_path / "o"), "--collision", "hull"], None, "twin.json")


def test_twin_json_not_json(good_twin, tmp_path, capsys):
    t, _ = _twin_copy(good_twin, tmp_path)
    (t / "twin.json").write_text("{not json")
    refuse(tmp_path, capsys, ["export", str(t), "--out", str(tmp_path / "o"), "--collision", "hull"], None,
           "twin.json", "JSON")


def test_mesh_symlink_out_of_the_twin(good_twin, tmp_path, capsys):
    t, data = _twin_copy(good_twin, tmp_path)
    outside = tmp_path / "elsewhere.ply"
    shutil.copy(t / data["parts"][0]["mesh"], outside)
    (t / data["parts"][0]["mesh"]).unlink()
    (t / data["parts"][0]["mesh"]).symlink_to(outside)
    refuse(tmp_path, capsys, ["export", str(t), "--out", str(tmp_path / "o"), "--collision", "hull"], None,
           "outside the twin")


def test_validate_reports_a_colliding_twin_instead_of_crashing(good_twin, tmp_path, capsys):
    t, data = _twin_copy(good_twin, tmp_path)
    _two_joint_names("joint-door-1", "joint_door_1")(data)
    (t / "twin.json").write_text(json.dumps(data))
    assert main(["export", str(good_twin), "--out", str(tmp_path / "exports"), "--collision", "hull", "--format", "urdf"]) == 0
    refuse(tmp_path, capsys, ["validate", str(tmp_path / "exports"), "--twin", str(t)], None, "joint_door_1")


# ----------------------------------------------------------------------------------------- --out
def _user_folder(tmp_path: Path, marker: str) -> Path:
    out = tmp_path / "mine"
    (out / "docs").mkdir(parents=True)
    (out / "precious.txt").write_text("do not delete")
    (out / "docs" / "notes.md").write_text("# notes")
    (tmp_path / "mine" / marker).parent.mkdir(parents=True, exist_ok=True)
    (out / marker).write_text("{}")
    return out


MARKERS = ["report.json", "export.json", "twin.json", "transforms_train_start.json", "gt/synth.json"]


@pytest.mark.parametrize("marker", MARKERS)
def test_synth_does_not_wipe_a_user_folder_that_looks_like_twins(tmp_path, capsys, marker):
    out = _user_folder(tmp_path, marker)
    refuse(tmp_path, capsys, ["synth", "--category", "laptop", "--out", str(out), "--views", "1", "--test-views", "0",
                              "--resolution", "16"], out, str(out), "--out")


@pytest.mark.parametrize("marker", MARKERS[:3])
def test_reconstruct_does_not_wipe_a_user_folder(tmp_path, capsys, marker):
    out = _user_folder(tmp_path, marker)
    refuse(tmp_path, capsys, ["reconstruct", "--out", str(out), "--profile", "tiny"], out, "--out")


def test_export_does_not_overwrite_a_users_export_json(good_twin, tmp_path, capsys):
    t, _ = _twin_copy(good_twin, tmp_path)
    out = tmp_path / "exp"
    out.mkdir()
    (out / "export.json").write_text('{"mine": true}')
    refuse(tmp_path, capsys, ["export", str(t), "--out", str(out), "--collision", "hull"], out, "--out")


@pytest.mark.parametrize("command", ["synth", "export", "reconstruct"])
def test_out_that_is_a_file(good_twin, tmp_path, capsys, command):
    t, _ = _twin_copy(good_twin, tmp_path)
    out = tmp_path / "a_file"
    out.write_text("user data")
    argv = {"synth": ["synth", "--category", "laptop", "--views", "1", "--test-views", "0", "--resolution", "16"],
            "export": ["export", str(t), "--collision", "hull"],
            "reconstruct": ["reconstruct", "--profile", "tiny"]}[command]
    refuse(tmp_path, capsys, argv + ["--out", str(out)], out, "not a folder")


def test_out_that_is_a_symlink(tmp_path, capsys):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "link").symlink_to(real)
    refuse(tmp_path, capsys, ["synth", "--category", "laptop", "--out", str(tmp_path / "link"), "--views", "1",
                              "--test-views", "0", "--resolution", "16"], None, "symbolic link")


def test_a_twin_folder_with_an_extra_user_file_is_not_replaced(good_twin, tmp_path, capsys):
    out = tmp_path / "cap"
    argv = ["synth", "--category", "laptop", "--out", str(out), "--views", "1", "--test-views", "0", "--resolution", "16"]
    assert main(argv) == 0
    assert main(argv) == 0  # what twin wrote, twin may replace
    (out / "gt" / "my_notes.txt").write_text("mine")
    err = refuse(tmp_path, capsys, argv, out, "gt/my_notes.txt")
    assert "did not write" in err


def test_a_twin_folder_keeps_being_replaceable_with_its_export_and_report_inside(good_twin, tmp_path):
    from twin.atomic import add_to_manifest, unaccounted
    from export import export_twin
    from export.options import CollisionOptions, ExportOptions
    from twin.model import Twin

    t = tmp_path / "t"
    Twin.load(good_twin).save(t)
    export_twin(t, t / "export", ["urdf"], ExportOptions(collision=CollisionOptions(method="hull", cache_dir=None)))
    (t / "report.png").write_bytes(b"png")
    assert unaccounted(t) == ["report.png"]
    add_to_manifest(t / "report.png")
    assert unaccounted(t) == []
    Twin.load(good_twin).save(t)  # replaced whole
    assert not (t / "export").exists()


# ----------------------------------------------------------------------------------------- captures
@pytest.fixture(scope="module")
def good_capture(tmp_path_factory) -> Path:
    from twin.synth.objects import make_object
    from twin.synth.synthesize import SynthOptions, synthesize

    out = tmp_path_factory.mktemp("cap") / "laptop"
    synthesize(make_object("laptop", 2, 0), out, SynthOptions(views=2, test_views=0, resolution=24, seed=0))
    return out


def _cap_copy(good_capture: Path, tmp_path: Path) -> Path:
    c = tmp_path / "capture"
    shutil.copytree(good_capture, c)
    return c


def _tf_edit(fn):
    def edit(c: Path):
        p = c / "transforms_train_end.json"
        d = json.loads(p.read_text())
        fn(d)
        p.write_text(json.dumps(d))
    return edit


def _frame(key, fn):
    return _tf_edit(lambda d: d["frames"][1].__setitem__(key, fn(d["frames"][1][key])))


def _matrix(fn):
    return _frame("transform_matrix", lambda m: fn(np.asarray(m, float)).tolist())


def _shear(m):
    m[:3, :3] = m[:3, :3] @ np.array([[1, 0.3, 0], [0, 1, 0], [0, 0, 1]])
    return m


def _mirror(m):
    m[:3, 0] *= -1
    return m


def _scale(m):
    m[:3, :3] *= 2
    return m


def _bottom(m):
    m[3] = [0, 0, 1, 1]
    return m


def _image(kind: str, fn):
    def edit(c: Path):
        p = c / "end" / "train" / kind / ("0001.npy" if kind == "semantic" else "0001.png")
        if kind == "semantic":
            np.save(p, fn(np.load(p)))
        else:
            write_png(p, fn(read_png(p)))
    return edit


def _remove(rel: str):
    return lambda c: (c / rel).unlink()


def _symlink_out(rel: str):
    def edit(c: Path):
        target = c.parent / "outside" / Path(rel).name
        target.parent.mkdir(exist_ok=True)
        shutil.copy(c / rel, target)
        (c / rel).unlink()
        (c / rel).symlink_to(target)
    return edit


def _file_path_outside(c: Path):
    (c.parent / "stolen").mkdir(exist_ok=True)
    shutil.copytree(c / "end" / "train", c.parent / "stolen" / "train", dirs_exist_ok=True)
    _frame("file_path", lambda _: "../stolen/train/rgba/0001.png")(c)


def _alpha_zero(c: Path):
    for p in (c / "end" / "train" / "rgba").glob("*.png"):
        im = read_png(p)
        im[..., 3] = 0
        write_png(p, im)


CAPTURE_CASES = {
    "file_path_absolute": (_frame("file_path", lambda _: "/etc/hostname"), "file_path"),
    "file_path_climbs_out": (_file_path_outside, "outside the capture"),
    "file_path_not_a_string": (_frame("file_path", lambda _: 7), "file_path"),
    "rgba_symlink_out": (_symlink_out("end/train/rgba/0001.png"), "outside the capture"),
    "depth_symlink_out": (_symlink_out("end/train/depth/0001.png"), "outside the capture"),
    "rotation_sheared": (_matrix(_shear), "transform_matrix"),
    "rotation_mirrored": (_matrix(_mirror), "transform_matrix"),
    "rotation_scaled": (_matrix(_scale), "transform_matrix"),
    "matrix_bottom_row": (_matrix(_bottom), "transform_matrix"),
    "matrix_3x3": (_frame("transform_matrix", lambda m: [r[:3] for r in m[:3]]), "transform_matrix"),
    "matrix_strings": (_frame("transform_matrix", lambda m: [["a"] * 4] * 4), "transform_matrix"),
    "fov_zero": (_tf_edit(lambda d: d.update(camera_angle_x=0)), "camera_angle_x"),
    "fov_negative": (_tf_edit(lambda d: d.update(camera_angle_x=-0.7)), "camera_angle_x"),
    "fov_above_pi": (_tf_edit(lambda d: d.update(camera_angle_x=4.0)), "camera_angle_x"),
    "fov_a_string": (_tf_edit(lambda d: d.update(camera_angle_x="wide")), "camera_angle_x"),
    "fov_missing": (_tf_edit(lambda d: [d.pop(k, None) for k in ("camera_angle_x", "camera_angle_y", "fl_x", "fl_y")]),
                    "camera_angle_x"),
    "fl_x_zero": (_tf_edit(lambda d: d.update(fl_x=0)), "fl_x"),
    "fl_x_nan": (_tf_edit(lambda d: d.update(fl_x=float("nan"))), "fl_x"),
    "fl_y_negative": (_tf_edit(lambda d: d.update(fl_y=-30.0)), "fl_y"),
    "fl_y_missing": (_tf_edit(lambda d: d.pop("fl_y")), "fl_y"),
    "cx_a_string": (_tf_edit(lambda d: d.update(cx="mid")), "cx"),
    "w_disagrees": (_tf_edit(lambda d: d.update(w=d["w"] + 8)), "states"),
    "h_disagrees": (_tf_edit(lambda d: d.update(h=d["h"] - 4)), "states"),
    "w_zero": (_tf_edit(lambda d: d.update(w=0)), "'w'"),
    "frames_empty": (_tf_edit(lambda d: d.update(frames=[])), "frames"),
    "frames_missing": (_tf_edit(lambda d: d.pop("frames")), "frames"),
    "frame_not_an_object": (_tf_edit(lambda d: d["frames"].__setitem__(0, "x")), "frames[0]"),
    "transforms_a_list": (lambda c: (c / "transforms_train_end.json").write_text("[]"), "transforms_train_end.json"),
    "transforms_not_json": (lambda c: (c / "transforms_train_end.json").write_text("{"), "JSON"),
    "transforms_missing": (_remove("transforms_train_end.json"), "transforms_train_end.json"),
    "alpha_zero_everywhere": (_alpha_zero, "no view shows the object"),
    "depth_missing": (_remove("end/train/depth/0001.png"), "depth"),
    "rgba_missing": (_remove("end/train/rgba/0001.png"), "does not exist"),
    "depth_8_bit": (_image("depth", lambda d: (d // 256).astype(np.uint8)), "16-bit"),
    "depth_zero": (_image("depth", lambda d: np.zeros_like(d)), "zero everywhere"),
    "depth_size": (_image("depth", lambda d: d[:-2]), "does not match"),
    "depth_rgb": (_image("depth", lambda d: np.dstack([d, d, d])), "channels"),
    "semantic_shape": (_image("semantic", lambda s: s[:-1]), "shape"),
    "semantic_float": (_image("semantic", lambda s: s.astype(np.float32)), "integer"),
    "semantic_missing_in_one_view": (_remove("end/train/semantic/0001.npy"), "semantic"),
}


@pytest.mark.parametrize("case", sorted(CAPTURE_CASES))
def test_reconstruct_refuses_a_bad_capture(good_capture, tmp_path, capsys, case):
    edit, expect = CAPTURE_CASES[case]
    c = _cap_copy(good_capture, tmp_path)
    edit(c)
    out = tmp_path / "twin_out"
    refuse(tmp_path, capsys, ["reconstruct", str(c), "--out", str(out), "--profile", "tiny", "--labels", "capture"],
           out, expect)
    assert not out.exists()


# ----------------------------------------------------------------------------------------- URDF
URDF = """<robot name="box_cabinet">
  <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
  <link name="base"><visual><geometry><box size="0.4 0.4 0.4"/></geometry><material name="grey"/></visual></link>
  <link name="door"><visual><origin xyz="0.21 0 0"/><geometry><box size="0.02 0.4 0.4"/></geometry>
    <material name="red"><color rgba="0.8 0.1 0.1 1"/></material></visual></link>
  <joint name="hinge" type="revolute"><parent link="base"/><child link="door"/><origin xyz="0 0.2 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/><limit lower="0" upper="1.5" effort="1" velocity="1"/></joint>
</robot>
"""

URDF_CASES = {
    "limit_lower_not_a_number": (('lower="0"', 'lower="abc"'), "limit@lower"),
    "limit_reversed": (('upper="1.5"', 'upper="-1.5"'), "limit"),
    "rgba_a_word": (('rgba="0.8 0.1 0.1 1"', 'rgba="red"'), "rgba"),
    "rgba_three_numbers": (('rgba="0.5 0.5 0.5 1"', 'rgba="0.5 0.5 0.5"'), "rgba"),
    "rgba_out_of_range": (('rgba="0.8 0.1 0.1 1"', 'rgba="80 10 10 1"'), "rgba"),
    "axis_two_numbers": (('<axis xyz="0 0 1"/>', '<axis xyz="0 1"/>'), "axis@xyz"),
    "axis_zero": (('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>'), "axis"),
    "origin_words": (('xyz="0 0.2 0"', 'xyz="a b c"'), "origin@xyz"),
    "box_size_word": (('size="0.4 0.4 0.4"', 'size="big"'), "box@size"),
    "parent_missing": (('<parent link="base"/>', '<parent link="nowhere"/>'), "parent"),
    "root_not_robot": ((URDF, f"<model>{URDF}</model>"), "robot"),
    "not_xml": (("</robot>", "</robo"), "XML"),
    "mesh_outside": (('<box size="0.02 0.4 0.4"/>', '<mesh filename="../../../etc/x.obj"/>'), "outside"),
    "mesh_missing": (('<box size="0.02 0.4 0.4"/>', '<mesh filename="meshes/none.obj"/>'), "does not exist"),
    "joint_without_limit": (('<limit lower="0" upper="1.5" effort="1" velocity="1"/>', ""), "limit"),
}


@pytest.mark.parametrize("command", ["export", "synth"])
@pytest.mark.parametrize("case", sorted(URDF_CASES))
def test_a_bad_urdf_is_refused(tmp_path, capsys, case, command):
    (old, new), expect = URDF_CASES[case]
    assert old in URDF
    path = tmp_path / "model" / "cabinet.urdf"
    path.parent.mkdir()
    path.write_text(URDF.replace(old, new))
    out = tmp_path / "out"
    argv = (["export", str(path), "--out", str(out), "--collision", "hull"] if command == "export" else
            ["synth", "--urdf", str(path), "--out", str(out), "--views", "1", "--test-views", "0", "--resolution", "16"])
    refuse(tmp_path, capsys, argv, out, "cabinet.urdf", expect)


def test_the_good_urdf_is_accepted(tmp_path):
    """The base of the URDF cases is itself valid, so each case fails for its own edit."""
    path = tmp_path / "cabinet.urdf"
    path.write_text(URDF)
    assert main(["export", str(path), "--out", str(tmp_path / "out"), "--collision", "hull", "--format", "urdf"]) == 0


def test_the_good_twin_and_capture_are_accepted(good_twin, good_capture, tmp_path):
    from twin.capture import load_capture
    from twin.model import Twin

    Twin.load(good_twin)
    load_capture(good_capture, splits=("train",))


# ----------------------------------------------------------------------------------------- signals
def _wait_for(pred, timeout: float = 60.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.1)
    return False


def _coacd_workers(parent: int) -> list[int]:
    out = subprocess.run(["ps", "-eo", "pid,ppid,args"], capture_output=True, text=True).stdout
    return [int(ln.split()[0]) for ln in out.splitlines()[1:]
            if "export.coacd_worker" in ln and int(ln.split()[1]) == parent]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_an_interrupted_export_kills_its_workers_and_leaves_nothing(good_twin, tmp_path, sig):
    t = tmp_path / "t"
    shutil.copytree(good_twin, t)
    out = tmp_path / "exp"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "twin.app.cli", "export", str(t), "--out", str(out), "--no-cache",
                             "--timeout", "120"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp_path)
    try:
        assert _wait_for(lambda: bool(_coacd_workers(proc.pid))), "no CoACD worker started"
        workers = _coacd_workers(proc.pid)
        t0 = time.monotonic()
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
        assert time.monotonic() - t0 < 15
    finally:
        proc.kill()
    assert proc.returncode == 128 + sig, err
    lines = err.decode().strip().splitlines()
    assert len(lines) == 1 and "interrupted" in lines[0], lines
    assert _wait_for(lambda: not any(Path(f"/proc/{w}").exists() for w in workers), 5)
    assert not out.exists()
    assert not list(tmp_path.rglob(".*tmp-*")), list(tmp_path.rglob(".*tmp-*"))


# ----------------------------------------------------------------------------------------- options
OPTION_CASES = {
    "density_a_word": ({"density": "heavy"}, "density"),
    "density_negative": ({"density": -600}, "density"),
    "total_mass_zero": ({"total_mass": 0}, "total_mass"),
    "part_mass_negative": ({"part_mass": {"base": -3}}, "part_mass.base"),
    "part_mass_unknown_part": ({"part_mass": {"no_such_part": 3}}, "part_mass"),
    "part_density_a_list": ({"part_density": [1, 2]}, "part_density"),
    "joint_dynamics_a_number": ({"joint_dynamics": 5}, "joint_dynamics"),
    "joint_dynamics_unknown_field": ({"revolute": {"stiffness": 1}}, "revolute"),
    "joint_damping_negative": ({"prismatic": {"damping": -1}}, "prismatic.damping"),
    "carve_overlaps_a_string": ({"carve_overlaps": "yes"}, "carve_overlaps"),
    "unknown_option": ({"colour": "red"}, "unknown option"),
    "not_an_object": ([1, 2], "JSON object"),
}


@pytest.mark.parametrize("case", sorted(OPTION_CASES))
def test_export_refuses_bad_options(good_twin, tmp_path, capsys, case):
    data, expect = OPTION_CASES[case]
    opts = tmp_path / "options.json"
    opts.write_text(json.dumps(data))
    out = tmp_path / "out"
    refuse(tmp_path, capsys, ["export", str(good_twin), "--out", str(out), "--collision", "hull", "--options",
                              str(opts)], out, expect)


FLAG_CASES = {
    "export_timeout_negative": (["export", "TWIN", "--timeout", "-5"], "--timeout"),
    "export_jobs_zero": (["export", "TWIN", "--jobs", "0"], "--jobs"),
    "export_max_hulls_zero": (["export", "TWIN", "--max-hulls", "0"], "--max-hulls"),
    "export_threshold_above_one": (["export", "TWIN", "--coacd-threshold", "2"], "--coacd-threshold"),
    "export_format_unknown": (["export", "TWIN", "--format", "obj"], "--format"),
    "export_density_zero": (["export", "TWIN", "--density", "0"], "--density"),
    "reconstruct_labels_unknown": (["reconstruct", "--labels", "bogus"], "--labels"),
    "reconstruct_masks_missing": (["reconstruct", "--masks", "no_such_folder"], "--masks"),
    "reconstruct_device_unknown": (["reconstruct", "--device", "tpu"], "--device"),
    "reconstruct_profile_unknown": (["reconstruct", "--profile", "huge"], "--profile"),
    "synth_masks_unknown": (["synth", "--category", "laptop", "--masks", "some"], "--masks"),
    "synth_category_unknown": (["synth", "--category", "spaceship"], "--category"),
    "synth_parts_out_of_range": (["synth", "--category", "laptop", "--parts", "9"], "--parts"),
    "synth_noise_negative": (["synth", "--category", "laptop", "--depth-noise", "-1"], "noise"),
}


@pytest.mark.parametrize("case", sorted(FLAG_CASES))
def test_bad_flags_are_refused_before_any_work(good_twin, tmp_path, capsys, case):
    argv, expect = FLAG_CASES[case]
    out = tmp_path / "out"
    argv = [str(good_twin) if a == "TWIN" else a for a in argv] + ["--out", str(out)]
    refuse(tmp_path, capsys, argv, out, expect)
    assert not out.exists()


@pytest.mark.parametrize("text", ["#usda 1.0\n", "garbage", ""])
def test_validate_reports_a_broken_usd_as_a_failed_check(tmp_path, capsys, text):
    """A USD that does not open, or holds nothing, fails validation (exit 1) with no traceback and no USD
    diagnostics on the terminal."""
    path = tmp_path / "thing.usda"
    path.write_text(text)
    capsys.readouterr()
    assert main(["validate", str(path)]) == 1
    out = capsys.readouterr()
    assert "Traceback" not in out.err + out.out and "pxrInternal" not in out.err + out.out
    assert "FAIL" in out.out


@pytest.mark.parametrize("where", ["itself", "its_parent"])
def test_an_out_that_holds_the_input_is_refused(good_twin, tmp_path, capsys, where):
    """`twin export T --out T` would replace the twin it reads with its export."""
    t = tmp_path / "in_twin"
    shutil.copytree(good_twin, t)
    out = t if where == "itself" else tmp_path
    refuse(tmp_path, capsys, ["export", str(t), "--out", str(out), "--collision", "hull"], out, "input")


PARTS_OPTION_CASES = {
    "unknown_field": ({"motion": {"split_gapp": 0.03}}, "split_gapp"),
    "unknown_section": ({"segmenter": {}}, "segmenter"),
    "not_a_number": ({"motion": {"split_gap": "wide"}}, "motion.split_gap"),
    "fractional_count": ({"masks": {"vote_k": 2.5}}, "masks.vote_k"),
    "not_a_bool": ({"motion": {"colour": 1}}, "motion.colour"),
    "section_not_an_object": ({"motion": [1]}, "motion"),
    "not_an_object": ([1, 2], "object"),
}


@pytest.mark.parametrize("case", sorted(PARTS_OPTION_CASES))
def test_reconstruct_refuses_bad_part_label_options_before_any_work(tmp_path, capsys, case):
    data, expect = PARTS_OPTION_CASES[case]
    opts = tmp_path / "parts.json"
    opts.write_text(json.dumps(data))
    out = tmp_path / "out"
    refuse(tmp_path, capsys, ["reconstruct", "--parts-options", str(opts), "--out", str(out), "--profile", "tiny"],
           out, "parts.json", expect)


@pytest.mark.parametrize("flag", ["--pose-noise-deg", "--pose-noise-mm"])
def test_reconstruct_refuses_a_negative_pose_noise_before_any_work(tmp_path, capsys, flag):
    out = tmp_path / "out"
    refuse(tmp_path, capsys, ["reconstruct", flag, "-0.5", "--out", str(out), "--profile", "tiny"], out, flag, ">= 0")


def test_reconstruct_refuses_an_unknown_pose_frame_before_any_work(tmp_path, capsys):
    out = tmp_path / "out"
    refuse(tmp_path, capsys, ["reconstruct", "--pose-frame", "median", "--out", str(out), "--profile", "tiny"], out,
           "--pose-frame", "auto, mean, first")


def test_part_label_options_set_only_the_fields_given(tmp_path):
    from recon.parts.config import MotionConfig, PartsConfig, read_parts_config

    opts = tmp_path / "parts.json"
    opts.write_text(json.dumps({"motion": {"split_gap": 0.03, "colour": False, "rounds": 5},
                                "consistent_agreement": 0.8}))
    got = read_parts_config(opts)
    want = PartsConfig(consistent_agreement=0.8, motion=MotionConfig(split_gap=0.03, colour=False, rounds=5))
    assert got == want and got != PartsConfig()
