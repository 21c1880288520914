"""Own captures: two recordings in two frames registered into one (recon/recordings.py), objects cropped
out of their scene (twin/importers/crop.py), and the synth options that make such captures."""

import json

import numpy as np
import pytest

from recon.config import ReconConfig
from recon.poses import correction_size
from recon.recordings import RegistrationError, register_recordings, registered_capture
from twin.capture import View, load_capture, save_capture
from twin.errors import CaptureError, InputError
from twin.importers.crop import crop_views
from twin.synth.objects import make_object
from twin.synth.synthesize import SynthOptions, render_capture


def _render(category, parts, seed, **kw):
    opts = dict(views=12, test_views=2, resolution=96, seed=seed)
    return render_capture(make_object(category, parts, seed), SynthOptions(**{**opts, **kw}))


@pytest.fixture(scope="module")
def storage():
    """The same storage unit and cameras, once in one frame and once with the end state a second recording."""
    return _render("storage", 3, 7), _render("storage", 3, 7, unregistered=True)


def test_unregistered_moves_only_the_end_cameras_by_one_rigid_transform(storage):
    shared, apart = storage
    T = np.array(apart.meta["end_recording_frame"])
    assert apart.state_frames == "separate" and shared.state_frames == "shared"
    assert correction_size(T, np.zeros(3))[0] > 1.0  # a real transform, not the identity
    for split in ("train", "test"):
        for a, b in zip(shared.views["start"][split], apart.views["start"][split]):
            assert np.array_equal(a.camera.c2w, b.camera.c2w) and np.array_equal(a.rgb, b.rgb)
        for a, b in zip(shared.views["end"][split], apart.views["end"][split]):
            assert np.allclose(T @ a.camera.c2w, b.camera.c2w) and np.array_equal(a.depth, b.depth)


def test_the_end_recording_is_registered_back_into_the_start_frame(storage):
    shared, apart = storage
    back, found = registered_capture(apart, ReconConfig.cpu())
    centre = np.vstack([v.points()[0] for v in shared.train("start")]).mean(0)
    assert back.state_frames == "shared" and found["overlap"] > 0.5
    for split in ("train", "test"):  # the test views follow the correction found on the train views
        for a, b in zip(shared.views["end"][split], back.views["end"][split]):
            ang, mm = correction_size(b.camera.c2w @ np.linalg.inv(a.camera.c2w), centre)
            assert ang < 0.05 and mm < 1.0


def test_recordings_that_share_a_frame_come_back_unchanged_and_are_found_so(storage):
    shared, _ = storage
    same, found = registered_capture(shared, ReconConfig.cpu())
    assert same is shared and found == {}
    r = register_recordings(shared.train("start"), shared.train("end"), ReconConfig.cpu())
    centre = np.vstack([v.points()[0] for v in shared.train("start")]).mean(0)
    ang, mm = correction_size(r["correction"], centre)
    assert ang < 0.05 and mm < 1.0


def test_a_recording_of_another_object_is_refused(storage):
    shared, _ = storage
    other = _render("table", 4, 8, unregistered=True)
    with pytest.raises(RegistrationError, match="cannot be registered"):
        register_recordings(shared.train("start"), other.train("end"), ReconConfig.cpu())


def test_reconstruction_refuses_states_in_separate_frames_that_were_not_registered(storage, tmp_path):
    from recon.pipeline import reconstruct
    from twin.app import pipeline

    _, apart = storage
    save_capture(apart, tmp_path / "cap")
    cap = load_capture(tmp_path / "cap")
    assert cap.state_frames == "separate"  # capture.json round trip
    labels = pipeline.find_labels(cap, "capture")
    with pytest.raises(InputError, match="separate recordings"):
        reconstruct(cap, labels, ReconConfig.tiny())
    registered = pipeline.prepare_capture(cap, ReconConfig.tiny())
    assert registered.state_frames == "shared"
    assert "between_recordings" in registered.meta["pose_registration"]


def test_a_bad_state_frames_value_names_the_file_and_field(storage, tmp_path):
    shared, _ = storage
    save_capture(shared, tmp_path / "cap")
    (tmp_path / "cap" / "capture.json").write_text(json.dumps({"state_frames": "elsewhere"}))
    with pytest.raises(CaptureError, match="state_frames") as e:
        load_capture(tmp_path / "cap")
    assert "capture.json" in str(e.value)


# ------------------------------------------------------------------------------------------ crop
def _raw(views):
    """The views as a recording without masks shows them: every depth pixel (scene included) is kept."""
    return [View(v.name, v.state, v.split, v.camera, v.rgb, (v.depth > 0).astype(np.float32), v.depth) for v in views]


def _ious(cropped, truth):
    return [((a.alpha >= 0.5) & b.mask).sum() / max(1, ((a.alpha >= 0.5) | b.mask).sum()) for a, b in zip(cropped, truth)]


@pytest.mark.parametrize("category,parts,seed", [("storage", 3, 21), ("table", 4, 22)])
def test_the_crop_finds_the_object_on_its_floor_beside_a_box(category, parts, seed):
    cap = _render(category, parts, seed, scene=True)
    views = cap.train("start")
    assert all((v.depth > 0).sum() > v.mask.sum() * 1.3 for v in views)  # the floor and the box are in the depth
    cropped, report = crop_views(_raw(views))
    assert report.plane is not None and abs(report.plane[0][2]) > 0.99  # the floor, level
    ious = _ious(cropped, views)
    assert np.median(ious) > 0.98 and min(ious) > 0.9
    assert all(not (c.depth[~v.mask] > 0).any() or (c.depth[~v.mask] > 0).mean() < 0.01 for c, v in zip(cropped, views))


def test_depth_already_cropped_to_the_object_is_kept_whole():
    cap = _render("oven", 2, 23)
    cropped, report = crop_views(_raw(cap.train("start")))
    assert report.plane is None  # the object's own level faces are not a support plane
    assert min(_ious(cropped, cap.train("start"))) > 0.98


def test_a_recording_of_nothing_where_the_cameras_look_is_refused():
    cap = _render("oven", 2, 24, scene=True)
    floor_only = [View(v.name, v.state, v.split, v.camera, v.rgb, (v.depth > 0).astype(np.float32),
                       np.where(v.mask, 0.0, v.depth).astype(np.float32)) for v in cap.train("start")]
    for v in floor_only:  # the box beside the object goes too
        pts, pix = v.points()
        high = pts[:, 2] > 0.02
        v.depth[pix[high, 0], pix[high, 1]] = 0.0
    with pytest.raises(CaptureError, match="no object found"):
        crop_views(floor_only)


def test_import_crops_a_polycam_recording_and_marks_the_frames_separate(tmp_path):
    from twin.importers import polycam
    from twin.importers.common import ImportOptions

    cap = _render("storage", 2, 25, scene=True, unregistered=True)
    for s in ("start", "end"):
        polycam.write_recording(_raw(cap.train(s)), tmp_path / s)
    polycam.import_recordings(tmp_path / "start", tmp_path / "end", tmp_path / "capture", ImportOptions())
    back = load_capture(tmp_path / "capture", splits=("train",))
    assert back.state_frames == "separate"
    for s in ("start", "end"):
        assert np.median(_ious(back.train(s), cap.train(s))) > 0.97


def test_reconstruct_registers_two_recordings_and_writes_them_as_one_frame(storage, tmp_path, capsys):
    """`twin reconstruct` on a capture whose capture.json says separate frames: the end recording is
    registered (reported in the train log), the corrected capture is in one frame with the end cameras
    where they belong, and `twin validate` refuses the unregistered capture itself, naming the field."""
    from sim_tests.render import as_capture
    from twin.app.cli import main

    shared, apart = storage
    save_capture(apart, tmp_path / "cap")
    args = ["reconstruct", str(tmp_path / "cap"), "--profile", "tiny", "--labels", "capture", "--out", str(tmp_path / "twin"),
            "--corrected-capture", str(tmp_path / "fixed"), "--json"]
    assert main(args) == 0
    log = json.loads((tmp_path / "twin" / "train_log.json").read_text())
    assert log["pose_registration"]["between_recordings"]["overlap"] > 0.5
    fixed = load_capture(tmp_path / "fixed", splits=("train",))
    assert fixed.state_frames == "shared" and not (tmp_path / "fixed" / "capture.json").exists()
    centre = np.vstack([v.points()[0] for v in shared.train("start")]).mean(0)
    for a, b in zip(shared.train("end"), fixed.train("end")):
        ang, mm = correction_size(b.camera.c2w @ np.linalg.inv(a.camera.c2w), centre)
        assert ang < 0.05 and mm < 1.0
    with pytest.raises(CaptureError, match="separate frames") as e:
        as_capture(tmp_path / "cap")
    assert "state_frames" in str(e.value)


def test_import_cli_frames_and_crop_options(storage, tmp_path, capsys):
    from twin.app.cli import main
    from twin.importers import polycam

    shared, _ = storage
    for s in ("start", "end"):
        polycam.write_recording(_raw(shared.train(s)), tmp_path / s)
    rec = [str(tmp_path / "start"), str(tmp_path / "end"), "--from", "polycam"]
    assert main(["import", *rec, "--out", str(tmp_path / "a"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["state_frames"] == "separate" and set(out["crop"]) == {"start", "end"}
    assert main(["import", *rec, "--out", str(tmp_path / "b"), "--frames", "shared", "--crop", "none"]) == 0
    assert load_capture(tmp_path / "b", splits=("train",)).state_frames == "shared"
    for bad in (["--crop", "maybe"], ["--frames", "both"]):
        assert main(["import", *rec, "--out", str(tmp_path / "c"), *bad]) == 2
        assert not (tmp_path / "c").exists()


# ------------------------------------------------------------------------------------------ flying pixels
def test_flying_pixels_are_the_blends_at_depth_edges_not_the_edges_themselves():
    from recon.data import flying_pixels

    H, W = 40, 60
    jj = np.arange(W)[None, :].repeat(H, 0)
    depth = np.where(jj < 30, 1.0, 1.5).astype(np.float32)  # a near face beside a far one
    depth[:, 45:] += (jj[:, 45:] - 45) * 0.03  # the far face turns away steeply (3 % of depth per pixel)
    depth[:5] = 0.0  # no depth above: a silhouette edge
    mixed = depth.copy()
    rows = np.arange(8, 36, 3)
    mixed[rows, 30] = 1.2  # blends of the two faces on the step edge
    mixed[5, 10:20] = [1.04, 1.12, 1.06, 1.15, 1.09, 1.18, 1.05, 1.13, 1.08, 1.16]  # blends with what lies behind the silhouette
    bad = flying_pixels(mixed, 0.02)
    assert bad[rows, 30].all() and bad[5, 10:20].all()
    expected = np.zeros_like(bad)
    expected[rows, 30] = True
    expected[5, 10:20] = True
    assert not (bad & ~expected).any()  # real edge pixels (both sides of the step, the silhouette, the steep face) stay
    assert not flying_pixels(depth, 0.02).any()


def test_prepare_capture_drops_flying_pixels_and_says_so(storage):
    from twin.app import pipeline

    shared, _ = storage
    noisy = _render("storage", 3, 7, flying_pixels=0.5)
    cfg = ReconConfig.tiny()
    clean = pipeline.prepare_capture(shared, cfg)
    out = pipeline.prepare_capture(noisy, cfg)
    err = lambda cap: np.mean([np.abs(a.depth - b.depth)[(a.depth > 0) & (b.depth > 0) & a.mask].mean()
                               for a, b in zip(cap.train("start"), shared.train("start"))])
    assert err(out) < 0.7 * err(noisy)
    assert any("flying pixels" in e for e in out.meta["pose_registration_events"])
    kept = np.mean([(b.depth > 0).sum() / max(1, (a.depth > 0).sum()) for a, b in zip(shared.train("start"), clean.train("start"))])
    assert kept > 0.98  # a clean capture loses little


def test_prepare_capture_smooths_noisy_depth_and_leaves_clean_depth_alone(storage):
    from twin.app import pipeline

    shared, _ = storage
    noisy = _render("storage", 3, 7, depth_noise_mm=6.0)  # 6 mm at 1 m, growing with depth squared
    cfg = ReconConfig.tiny()
    err = lambda cap: np.mean([np.median(np.abs(a.depth - b.depth)[(a.depth > 0) & (b.depth > 0) & a.mask])
                               for a, b in zip(cap.train("start"), shared.train("start"))])
    out = pipeline.prepare_capture(noisy, cfg)
    assert err(out) < 0.5 * err(noisy), (err(out), err(noisy))
    report = out.meta["pose_registration"]["depth_denoised"]
    assert report["smoothed"] == report["views"] and any("noisy depth smoothed" in e for e in out.meta["pose_registration_events"])
    # Clean depth is read as it is: the same depth, to the bit, as with the smoothing off.
    clean = pipeline.prepare_capture(shared, cfg)
    off = pipeline.prepare_capture(shared, cfg.with_(denoise_ratio=0.0))
    assert "depth_denoised" not in clean.meta["pose_registration"]
    assert all(np.array_equal(a.depth, b.depth) for a, b in zip(clean.train("start") + clean.train("end"),
                                                                  off.train("start") + off.train("end")))


def test_box_s1395_an_open_box_is_registered_neither_slid_nor_turned_over():
    """All nuisances on a 3-part box, its two flaps moved: the open box's walls leave up and down
    free, and ICP walked the fit 10 cm along it while its overlap fell (97 mm off at 96 px); at 128 px
    RANSAC proposed only the box half turned. An ICP step that drops the overlap below its best is
    now not taken, and the best fit's half turns are tried too, for colour to decide."""
    from recon.data import without_depth_noise, without_flying_pixels

    kw = dict(depth_noise_mm=2.0, depth_holes=0.05, flying_pixels=0.5, pose_noise_deg=0.5, pose_noise_mm=5.0)
    shared, apart = (_render("box", 3, 1395, **kw), _render("box", 3, 1395, unregistered=True, **kw))
    cfg = ReconConfig.cpu()
    cap, _ = without_flying_pixels(apart, cfg.flying_rel)
    cap, _ = without_depth_noise(cap, cfg.denoise_ratio, cfg.denoise_edge)
    back, found = registered_capture(cap, cfg, 1395)
    centre = np.vstack([v.points()[0] for v in shared.train("start")]).mean(0)
    errs = np.array([correction_size(b.camera.c2w @ np.linalg.inv(a.camera.c2w), centre)
                     for a, b in zip(shared.train("end"), back.train("end"))])
    assert errs[:, 0].mean() < 3.0 and errs[:, 1].mean() < 20.0, errs.mean(0)
    assert found["runner_up"] > 0.5  # the half-turned box fits about as well: the geometry alone was ambiguous


def test_suitcase_s1404_a_lid_laid_on_the_body_overlaps_more_but_its_colours_disagree():
    """A 3-part suitcase (32 views, 128 px), its lid opened between the recordings, no nuisances: a fit 25 deg off that
    lays the lid on the body's face overlaps 0.58 of the end surface, the true fit 0.52 -- more than
    a tie apart, so geometry first and colour on near ties chose it. The fit whose pairs agree in
    colour too is the true one; with colour left out (every pair agreeing) it is not."""
    apart = _render("suitcase", 3, 1404, unregistered=True, test_views=0, views=32, resolution=128)
    T = np.array(apart.meta["end_recording_frame"])
    centre = np.vstack([v.points()[0] for v in apart.train("start")]).mean(0)
    errors = {}
    for tol in (ReconConfig.cpu().recordings_colour_tol, 2.0):
        r = register_recordings(apart.train("start"), apart.train("end"), ReconConfig.cpu(recordings_colour_tol=tol), 1404)
        errors[tol] = correction_size(r["correction"] @ T, centre)
    assert errors[ReconConfig.cpu().recordings_colour_tol][0] < 0.5, errors
    assert errors[2.0][0] > 5.0, errors  # geometry alone picks the lid on the body


def test_stapler_s1405_with_its_own_labels_the_recordings_are_registered_on_one_part():
    """A stapler whose arm turned between the recordings, every nuisance: half the surface moved, so
    no rigid fit puts most of the whole surface on the other recording's (here 42 %: refused; at 128 px
    a fit between the base's and the arm's, and the hinge 12 deg / 57 mm off). Given labels that name
    each part alike in every view (``part_ids``, `--labels capture`), the recordings are registered
    on the part seen most, which then lies on itself to the depth noise."""
    from scipy.spatial import cKDTree

    from recon.data import without_depth_noise, without_flying_pixels
    from recon.recordings import largest_part, state_cloud

    kw = dict(depth_noise_mm=2.0, depth_holes=0.05, flying_pixels=0.5, pose_noise_deg=0.5, pose_noise_mm=5.0)
    cfg = ReconConfig.cpu()
    apart, _ = without_flying_pixels(_render("stapler", 2, 1405, unregistered=True, test_views=0, **kw), cfg.flying_rel)
    apart, _ = without_depth_noise(apart, cfg.denoise_ratio, cfg.denoise_edge)
    start, end = apart.train("start"), apart.train("end")
    part = largest_part(start + end)
    r = register_recordings(start, end, cfg, 1405, part_ids=True)
    a = state_cloud(start, cfg, np.random.default_rng(0), part).points
    b = state_cloud(end, cfg, np.random.default_rng(1), part).points @ r["correction"][:3, :3].T + r["correction"][:3, 3]
    assert r["part"] == part and np.median(cKDTree(a).query(b)[0]) < 0.002
    try:
        whole = register_recordings(start, end, cfg, 1405)["overlap"]
    except RegistrationError:
        whole = 0.0
    assert r["overlap"] > whole + 0.1, (r["overlap"], whole)
