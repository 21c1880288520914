"""Recordings in the formats people record in, read into captures (twin/importers/)."""

import json

import numpy as np
import pytest

from twin.capture import load_capture
from twin.importers.nerfstudio import ImportOptions, import_recordings, read_recording, write_recording


@pytest.fixture(scope="module")
def recorded(make_capture, tmp_path_factory):
    """A synthetic capture and its two states written as nerfstudio recordings."""
    cap_dir = make_capture("storage2_ns", "storage", 2, seed=3, views=6, test_views=0, resolution=64)
    cap = load_capture(cap_dir, splits=("train",))
    root = tmp_path_factory.mktemp("ns")
    for s in ("start", "end"):
        (root / s).mkdir()
        write_recording(cap.train(s), root / s)
    return cap, root


def test_a_round_trip_through_nerfstudio_keeps_cameras_colour_depth_and_masks(recorded, tmp_path):
    cap, root = recorded
    imported = import_recordings(root / "start", root / "end", tmp_path / "capture")
    back = load_capture(tmp_path / "capture", splits=("train",))
    for s in ("start", "end"):
        assert len(back.train(s)) == len(cap.train(s)) == len(imported.train(s))
        for a, b in zip(cap.train(s), back.train(s)):
            assert np.allclose(a.camera.K, b.camera.K, atol=1e-9) and np.allclose(a.camera.c2w, b.camera.c2w, atol=1e-6)
            assert np.array_equal(a.mask, b.mask)
            assert np.array_equal(np.round(a.rgb * 255), np.round(b.rgb * 255))
            assert np.abs(a.depth - b.depth).max() < 1e-6  # millimetre PNG both ways


def test_depth_smaller_than_the_colour_image_sets_the_resolution(recorded, tmp_path):
    import cv2

    cap, root = recorded
    rec = tmp_path / "lidar"
    (rec / "images").mkdir(parents=True)
    v = cap.train("start")[0]
    write_recording([v], rec)
    big = cv2.resize((v.rgb[..., ::-1] * 255).astype(np.uint8), (128, 128), interpolation=cv2.INTER_NEAREST)
    cv2.imwrite(str(rec / "images" / "frame_00000.png"), big)
    cv2.imwrite(str(rec / "masks" / "frame_00000.png"),
                cv2.resize(((v.alpha >= 0.5) * 255).astype(np.uint8), (128, 128), interpolation=cv2.INTER_NEAREST))
    tf = json.loads((rec / "transforms.json").read_text())
    fr = tf["frames"][0]
    fr.update(fl_x=2 * fr["fl_x"], fl_y=2 * fr["fl_y"], cx=2 * fr["cx"], cy=2 * fr["cy"], w=128, h=128)
    (rec / "transforms.json").write_text(json.dumps(tf))
    got = read_recording(rec, "start")["train"][0]
    assert (got.camera.width, got.camera.height) == (64, 64)
    assert np.allclose(got.camera.K, v.camera.K)
    assert np.abs(got.rgb - v.rgb).max() < 2 / 255


def test_distorted_images_are_undistorted_to_the_pinhole_intrinsics(tmp_path):
    import cv2

    H = W = 96
    K = np.array([[80.0, 0, 48.0], [0, 80.0, 48.0], [0, 0, 1]])
    dist = np.array([0.5, 0.1, 0.002, 0.001, 0.0])
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    sharp = (((xx // 8) + (yy // 8)) % 2 * 200 + 30).astype(np.uint8)  # a checkerboard as the pinhole sees it
    # The distorted image: each distorted pixel shows the pinhole image at its undistorted position.
    pd = np.stack([xx.ravel(), yy.ravel()], 1)[:, None, :]
    pu = cv2.undistortPoints(pd, K, dist, P=K).reshape(H, W, 2)
    distorted = cv2.remap(sharp, pu[..., 0], pu[..., 1], cv2.INTER_NEAREST)
    (tmp_path / "images").mkdir()
    (tmp_path / "depth").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "0.png"), np.dstack([distorted] * 3))
    cv2.imwrite(str(tmp_path / "depth" / "0.png"), np.full((H, W), 1000, np.uint16))
    frame = {"file_path": "images/0.png", "depth_file_path": "depth/0.png", "transform_matrix": np.eye(4).tolist()}
    meta = {"camera_model": "OPENCV", "fl_x": 80.0, "fl_y": 80.0, "cx": 48.0, "cy": 48.0, "w": W, "h": H,
            "k1": dist[0], "k2": dist[1], "p1": dist[2], "p2": dist[3], "frames": [frame]}
    (tmp_path / "transforms.json").write_text(json.dumps(meta))
    got = (read_recording(tmp_path, "start")["train"][0].rgb[..., 0] * 255).round()
    inner = np.zeros((H, W), bool)
    inner[8:-8, 8:-8] = True
    from scipy import ndimage

    lo, hi = ndimage.minimum_filter(sharp, 3).astype(float), ndimage.maximum_filter(sharp, 3).astype(float)

    def off(img):  # pixels matching no pinhole pixel within one pixel
        return ((img < lo - 60) | (img > hi + 60))[inner].mean()

    assert off(got) < 0.01  # back to the checkerboard
    assert off(distorted.astype(float)) > 0.1  # which the distortion had bent


def test_without_masks_the_box_cuts_the_object_out(recorded, tmp_path):
    cap, root = recorded
    rec = tmp_path / "nomask"
    v = cap.train("start")[0]
    write_recording([v], rec)
    tf = json.loads((rec / "transforms.json").read_text())
    del tf["frames"][0]["mask_path"]
    (rec / "transforms.json").write_text(json.dumps(tf))
    pts, _ = v.points(v.mask)
    lo, hi = pts.min(0), pts.max(0)
    mid = (lo + hi) / 2
    half = ImportOptions(bbox=np.array([lo - 0.01, [mid[0], hi[1] + 0.01, hi[2] + 0.01]]))
    whole = read_recording(rec, "start", ImportOptions(bbox=np.array([lo - 0.01, hi + 0.01])))["train"][0]
    part = read_recording(rec, "start", half)["train"][0]
    assert np.array_equal(whole.mask, v.mask & (v.depth > 0))
    assert 0.2 < part.mask.sum() / whole.mask.sum() < 0.8
    kept, _ = part.points(part.mask)
    assert (kept[:, 0] <= mid[0] + 1e-6).all()


@pytest.mark.parametrize("edit, message", [
    (lambda tf: tf["frames"][0].pop("depth_file_path"), "depth_file_path"),
    (lambda tf: tf["frames"][0].update(file_path="../../outside.png"), "outside the recording folder"),
    (lambda tf: tf["frames"][0].update(transform_matrix=(2 * np.eye(4)).tolist()), "not a rotation"),
    (lambda tf: tf["frames"][0].update(camera_model="EQUIRECTANGULAR"), "camera_model"),
    (lambda tf: [tf["frames"][0].pop(k) for k in ("fl_x", "fl_y")], "fl_x"),
])
def test_bad_recordings_are_refused_naming_file_and_field(recorded, tmp_path, capsys, edit, message):
    from twin.app.cli import main

    cap, root = recorded
    rec = tmp_path / "bad"
    write_recording(cap.train("start")[:1], rec)
    tf = json.loads((rec / "transforms.json").read_text())
    edit(tf)
    (rec / "transforms.json").write_text(json.dumps(tf))
    assert main(["import", str(rec), str(root / "end"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert message in err and "transforms.json" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_import_cli_writes_a_capture_reconstruct_reads_and_refuses_bad_options(recorded, tmp_path, capsys):
    from twin.app.cli import main

    cap, root = recorded
    out = tmp_path / "cap"
    assert main(["import", str(root / "start"), str(root / "end"), "--out", str(out), "--test-every", "3", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["views"]["start"] == {"train": 4, "test": 2}
    assert len(load_capture(out).test("end")) == 2
    for bad in (["--bbox", "1,2,3"], ["--bbox", "0,0,0,-1,1,1"], ["--max-depth", "-1"], ["--from", "polycam"]):
        assert main(["import", str(root / "start"), str(root / "end"), "--out", str(tmp_path / "x"), *bad]) == 2
        assert capsys.readouterr().err.strip()
    assert main(["import", str(root / "start"), str(root / "end"), "--out", str(root / "start")]) == 2


# ------------------------------------------------------------------------------------------ Polycam
def test_a_round_trip_through_polycam_keeps_cameras_and_depth_and_drops_low_confidence(recorded, tmp_path):
    """A capture written as two Polycam raw-data exports (JPEG colour, millimetre depth, ARKit poses
    as t_ij, a confidence map) reads back with the same cameras and depth; depth below medium
    confidence goes, and without masks or crop the object is the depth that is left; the two
    recordings are marked as separate frames."""
    from twin.importers import polycam

    cap, _ = recorded
    conf = {}
    for s in ("start", "end"):
        conf[s] = []
        for v in cap.train(s):
            c = np.full(v.depth.shape, 255, np.uint8)
            c[:, : v.depth.shape[1] // 4] = 0  # a low-confidence band on the left
            c[: v.depth.shape[0] // 4] = 127  # a medium one along the top
            conf[s].append(c)
        polycam.write_recording(cap.train(s), tmp_path / s, conf[s])
    imported = polycam.import_recordings(tmp_path / "start", tmp_path / "end", tmp_path / "capture",
                                         ImportOptions(crop="none"))
    assert imported.meta["imported_from"]["format"] == "polycam"
    back = load_capture(tmp_path / "capture", splits=("train",))
    assert back.state_frames == "separate"
    for s in ("start", "end"):
        assert len(back.train(s)) == len(cap.train(s))
        for a, b, c in zip(cap.train(s), back.train(s), conf[s]):
            assert np.allclose(a.camera.K, b.camera.K, atol=1e-9) and np.allclose(a.camera.c2w, b.camera.c2w, atol=1e-6)
            kept = (c >= 127) & (a.depth > 0)
            assert np.array_equal(b.depth > 0, kept)
            assert np.abs(a.depth[kept] - b.depth[kept]).max() < 6e-4  # millimetre PNG
            assert np.array_equal(b.mask, kept)  # no masks in the export: the depth left is the object
            assert np.abs(a.rgb[kept] - b.rgb[kept]).mean() < 0.03  # JPEG
    high = polycam.read_recording(tmp_path / "start", "start", ImportOptions(min_confidence="high"))["train"][0]
    assert not (high.depth[: high.depth.shape[0] // 4] > 0).any()
    low = polycam.read_recording(tmp_path / "start", "start", ImportOptions(min_confidence="low"))["train"][0]
    assert np.array_equal(low.depth > 0, cap.train("start")[0].depth > 0)


def test_polycam_export_problems_name_the_file_and_field(recorded, tmp_path):
    from twin.errors import CaptureError
    from twin.importers import polycam

    cap, _ = recorded
    with pytest.raises(CaptureError, match="no keyframes/ folder"):
        polycam.read_recording(tmp_path, "start")
    kf = polycam.write_recording(cap.train("start")[:2], tmp_path / "rec")
    cam = sorted((kf / "corrected_cameras").glob("*.json"))[0]
    data = json.loads(cam.read_text())
    data.pop("t_13")
    cam.write_text(json.dumps(data))
    with pytest.raises(CaptureError, match="t_13") as err:
        polycam.read_recording(tmp_path / "rec", "start")
    assert cam.name in str(err.value)
    data["t_13"], data["t_00"] = 0.0, 2.0  # a scaled rotation: not metres
    cam.write_text(json.dumps(data))
    with pytest.raises(CaptureError, match="not a rotation"):
        polycam.read_recording(tmp_path / "rec", "start")


def test_twin_import_from_polycam_on_the_command_line(recorded, tmp_path):
    import subprocess
    import sys

    from twin.importers import polycam

    cap, _ = recorded
    for s in ("start", "end"):
        polycam.write_recording(cap.train(s), tmp_path / s)
    run = subprocess.run([sys.executable, "-m", "twin", "import", str(tmp_path / "start"), str(tmp_path / "end"),
                          "--from", "polycam", "--out", str(tmp_path / "cap"), "--test-every", "3", "--json"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout)
    assert got["format"] == "polycam" and got["views"]["start"] == {"train": 4, "test": 2}
    bad = subprocess.run([sys.executable, "-m", "twin", "import", str(tmp_path / "start"), str(tmp_path / "end"),
                          "--from", "polycam", "--out", str(tmp_path / "cap2"), "--min-confidence", "best"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--min-confidence" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "cap2").exists()


# ----------------------------------------------------------------------------------------- Record3D
def test_a_round_trip_through_record3d_keeps_cameras_and_depth_and_drops_low_confidence(recorded, tmp_path):
    """Two .r3d files (a ZIP: metadata with column-major K and [qx qy qz qw tx ty tz] OpenGL poses,
    JPEG colour, LZFSE float32 depth, LZFSE uint8 confidence 0-2) read back with the same cameras and
    depth, low-confidence depth dropped."""
    from twin.importers import record3d

    cap, _ = recorded
    conf = {}
    for s in ("start", "end"):
        conf[s] = [np.where(np.arange(v.depth.shape[1])[None, :] < 8, 0, 2).repeat(v.depth.shape[0], 0).astype(np.uint8)
                   for v in cap.train(s)]
        record3d.write_recording(cap.train(s), tmp_path / f"{s}.r3d", conf[s])
    record3d.import_recordings(tmp_path / "start.r3d", tmp_path / "end.r3d", tmp_path / "capture", ImportOptions(crop="none"))
    back = load_capture(tmp_path / "capture", splits=("train",))
    for s in ("start", "end"):
        for a, b, c in zip(cap.train(s), back.train(s), conf[s]):
            assert np.allclose(a.camera.K, b.camera.K, atol=1e-9) and np.allclose(a.camera.c2w, b.camera.c2w, atol=1e-6)
            kept = (c >= 1) & (a.depth > 0)
            assert np.array_equal(b.depth > 0, kept) and np.abs(a.depth[kept] - b.depth[kept]).max() < 6e-4
            assert np.array_equal(b.mask, kept)
    # The same files unzipped into a folder read the same.
    import zipfile

    zipfile.ZipFile(tmp_path / "start.r3d").extractall(tmp_path / "unzipped")
    a = record3d.read_recording(tmp_path / "start.r3d", "start")["train"]
    b = record3d.read_recording(tmp_path / "unzipped", "start")["train"]
    assert all(np.array_equal(x.depth, y.depth) and np.array_equal(x.camera.c2w, y.camera.c2w) for x, y in zip(a, b))


def test_record3d_problems_name_the_file_and_field(recorded, tmp_path):
    import zipfile

    from twin.errors import CaptureError
    from twin.importers import record3d

    cap, _ = recorded
    (tmp_path / "junk.r3d").write_bytes(b"not a zip")
    with pytest.raises(CaptureError, match="not a Record3D .r3d file"):
        record3d.read_recording(tmp_path / "junk.r3d", "start")
    good = record3d.write_recording(cap.train("start")[:2], tmp_path / "good.r3d")

    def rewritten(name, change):
        out = tmp_path / name
        with zipfile.ZipFile(good) as src, zipfile.ZipFile(out, "w") as dst:
            for item in src.namelist():
                data = src.read(item)
                data = change(item, data)
                if data is not None:
                    dst.writestr(item, data)
        return out

    def meta(edit):
        def change(item, data):
            if item != "metadata":
                return data
            m = json.loads(data)
            edit(m)
            return json.dumps(m)
        return change

    bad = rewritten("k.r3d", meta(lambda m: m.update(K=[1, 2, 3])))
    with pytest.raises(CaptureError, match="9 numbers") as err:
        record3d.read_recording(bad, "start")
    assert "metadata: field 'K'" in str(err.value)
    bad = rewritten("q.r3d", meta(lambda m: m["poses"][1].__setitem__(3, 3.0)))
    with pytest.raises(CaptureError, match=r"unit quaternion"):
        record3d.read_recording(bad, "start")
    bad = rewritten("d.r3d", lambda item, data: data[: len(data) // 2] if item == "rgbd/1.depth" else data)
    with pytest.raises(CaptureError, match=r"rgbd/1.depth"):
        record3d.read_recording(bad, "start")
    bad = rewritten("m.r3d", lambda item, data: None if item == "rgbd/0.jpg" else data)
    with pytest.raises(CaptureError, match=r"rgbd/0.jpg is missing"):
        record3d.read_recording(bad, "start")
