"""Capture I/O on real rendered data: the camera convention proven by geometry, and bad input."""

import json
import shutil

import numpy as np
import pytest
import trimesh

from twin.capture import load_capture, save_capture
from twin.errors import CaptureError
from twin.model import Twin


def _gt_scene(capture_dir, state):
    twin = Twin.load(capture_dir / "gt" / "twin")
    return twin, twin.posed_meshes(twin.state_config(state))


def test_backprojected_depth_lies_on_the_ground_truth_surface(storage_capture):
    cap = load_capture(storage_capture)
    for state in ("start", "end"):
        _, posed = _gt_scene(storage_capture, state)
        whole = trimesh.util.concatenate(list(posed.values()))
        pq = trimesh.proximity.ProximityQuery(whole)
        for view in cap.train(state)[:4]:
            pts, _ = view.points()
            d = np.abs(pq.signed_distance(pts[::3]))
            # 16-bit millimetre depth: quantisation alone is 0.5 mm.
            assert np.median(d) < 0.0006, np.median(d)
            assert np.percentile(d, 99) < 0.002


def test_two_views_of_one_state_see_the_same_surface(storage_capture):
    """Depth of one view, back-projected into a neighbouring view, matches that view's depth.

    Inverse depth is linear in image coordinates on a plane, so it is interpolated bilinearly
    between the four pixel centres around the projected point, where those four lie on one smooth
    surface. A camera convention error (a flipped axis, a half-pixel shift, a wrong focal
    length) moves the points centimetres off.
    """
    cap = load_capture(storage_capture)
    checked = 0
    for state in ("start", "end"):
        views = cap.train(state)
        centre = np.mean([v.camera.center for v in views], axis=0)
        dirs = np.array([(v.camera.center - centre) / np.linalg.norm(v.camera.center - centre) for v in views])
        for ia, a in enumerate(views):
            cosang = dirs @ dirs[ia]
            cosang[ia] = -1
            ib = int(cosang.argmax())
            if cosang[ib] < np.cos(np.radians(35)):
                continue
            b = views[ib]
            H, W = b.depth.shape
            pa, _ = a.points()
            uv, z = b.camera.project(pa)
            x, y = uv[:, 0] - 0.5, uv[:, 1] - 0.5  # pixel-centre coordinates
            j0, i0 = np.floor(x).astype(int), np.floor(y).astype(int)
            ok = (i0 >= 0) & (i0 < H - 1) & (j0 >= 0) & (j0 < W - 1) & (z > 0)
            i0, j0, x, y, z = i0[ok], j0[ok], x[ok], y[ok], z[ok]
            quad = np.stack([b.depth[i0, j0], b.depth[i0, j0 + 1], b.depth[i0 + 1, j0], b.depth[i0 + 1, j0 + 1]], 1)
            smooth = (quad.min(1) > 0) & (quad.max(1) - quad.min(1) < 0.03 * quad.max(1))
            fx, fy = x - j0, y - i0
            w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], 1)
            inv = (w * (1.0 / np.where(quad > 0, quad, 1.0))).sum(1)
            zb = 1.0 / inv
            seen = smooth & (np.abs(zb - z) < 0.02)  # not occluded in b
            assert seen.sum() > 0.6 * smooth.sum(), (seen.sum(), smooth.sum())
            err = np.abs(zb[seen] - z[seen])
            assert np.median(err) < 0.001, np.median(err)
            assert np.percentile(err, 90) < 0.003, np.percentile(err, 90)
            checked += 1
    assert checked >= 4


def test_labels_agree_with_the_part_meshes(storage_capture):
    cap = load_capture(storage_capture)
    twin, posed = _gt_scene(storage_capture, "end")
    names = [p.name for p in twin.parts]
    queries = [trimesh.proximity.ProximityQuery(posed[n]) for n in names]
    view = cap.train("end")[3]
    pts, pix = view.points()
    lab = view.labels[pix[:, 0], pix[:, 1]]
    dist = np.stack([np.abs(q.signed_distance(pts)) for q in queries], axis=1)
    nearest = dist.argmin(1)
    label_of_part = np.array([twin.part(n).label for n in names])
    assert np.mean(label_of_part[nearest] == lab) > 0.995


def test_save_load_round_trip(storage_capture, tmp_path):
    cap = load_capture(storage_capture)
    save_capture(cap, tmp_path / "copy")
    again = load_capture(tmp_path / "copy")
    for s in ("start", "end"):
        for v0, v1 in zip(cap.train(s), again.train(s)):
            np.testing.assert_allclose(v0.camera.c2w, v1.camera.c2w, atol=1e-9)
            np.testing.assert_allclose(v0.camera.K, v1.camera.K, atol=1e-6)
            np.testing.assert_array_equal(v0.depth, v1.depth)
            np.testing.assert_array_equal(v0.labels, v1.labels)
            np.testing.assert_allclose(v0.rgb, v1.rgb, atol=1 / 255)


# ------------------------------------------------------------------------------------- bad input
@pytest.fixture
def broken(storage_capture, tmp_path):
    dst = tmp_path / "cap"
    shutil.copytree(storage_capture, dst, ignore=shutil.ignore_patterns("gt"))
    return dst


def _frame0(cap_dir, split="train", state="start"):
    data = json.loads((cap_dir / f"transforms_{split}_{state}.json").read_text())
    return data, cap_dir / data["frames"][0]["file_path"]


def test_missing_state(broken):
    (broken / "transforms_train_end.json").unlink()
    with pytest.raises(CaptureError, match=r"transforms_train_end\.json.*state 'end'"):
        load_capture(broken)


def test_missing_image(broken):
    _, rgba = _frame0(broken)
    rgba.unlink()
    with pytest.raises(CaptureError, match=rf"{rgba.name}.*does not exist"):
        load_capture(broken)


def test_unreadable_png(broken):
    _, rgba = _frame0(broken)
    rgba.write_bytes(b"not a png at all")
    with pytest.raises(CaptureError, match="unreadable image"):
        load_capture(broken)


def test_mismatched_image_sizes(broken):
    import cv2

    _, rgba = _frame0(broken)
    depth = rgba.parent.parent / "depth" / rgba.name
    d = cv2.imread(str(depth), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(depth), d[:-4])
    with pytest.raises(CaptureError, match=r"depth.*does not match the RGBA image"):
        load_capture(broken)


def test_depth_all_zero(broken):
    import cv2

    _, rgba = _frame0(broken)
    depth = rgba.parent.parent / "depth" / rgba.name
    cv2.imwrite(str(depth), np.zeros((96, 96), np.uint16))
    with pytest.raises(CaptureError, match="zero everywhere"):
        load_capture(broken)


def test_depth_not_16_bit(broken):
    import cv2

    _, rgba = _frame0(broken)
    depth = rgba.parent.parent / "depth" / rgba.name
    cv2.imwrite(str(depth), np.full((96, 96), 9, np.uint8))
    with pytest.raises(CaptureError, match="16-bit"):
        load_capture(broken)


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.pop("frames"), "frames"),
    (lambda d: [d.pop(k) for k in ("camera_angle_x", "fl_x", "fl_y")], "camera_angle_x"),
    (lambda d: d["frames"][0].pop("transform_matrix"), r"frames\[0\]"),
    (lambda d: d["frames"][0].__setitem__("transform_matrix", [[1, 0], [0, 1]]), r"frames\[0\]\.transform_matrix"),
])
def test_wrong_json_keys(broken, mutate, match):
    data, _ = _frame0(broken)
    mutate(data)
    (broken / "transforms_train_start.json").write_text(json.dumps(data))
    with pytest.raises(CaptureError, match=match):
        load_capture(broken)


def test_invalid_json(broken):
    (broken / "transforms_test_end.json").write_text("{ nope")
    with pytest.raises(CaptureError, match=r"transforms_test_end\.json: not valid JSON"):
        load_capture(broken)


def test_semantic_shape_mismatch(broken):
    _, rgba = _frame0(broken)
    sem = rgba.parent.parent / "semantic" / (rgba.stem + ".npy")
    np.save(sem, np.zeros((5, 5), np.int32))
    with pytest.raises(CaptureError, match="does not match the RGBA image"):
        load_capture(broken)


def test_semantic_missing_in_one_view(broken):
    _, rgba = _frame0(broken)
    (rgba.parent.parent / "semantic" / (rgba.stem + ".npy")).unlink()
    with pytest.raises(CaptureError, match="some train views have part labels"):
        load_capture(broken)


def test_cli_reports_bad_capture_in_one_line(broken, capsys):
    from twin.app.cli import main
    (broken / "transforms_train_end.json").unlink()
    # Any command that reads a capture; `synth --urdf` with a missing file is the one built first.
    rc = main(["synth", "--urdf", str(broken / "missing.urdf"), "--out", str(broken.parent / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "missing.urdf" in err and "Traceback" not in err
