"""Camera poses are estimates: depth registration of the views (recon/poses.py) and twin synth's pose noise."""

from __future__ import annotations

import numpy as np

from recon.config import ReconConfig
from recon.poses import correction_size, corrected, register_capture
from twin.capture import load_capture
from twin.geometry import rotation_about_axis


STATED = ReconConfig(pose_sigma_deg=0.5, pose_sigma_mm=5.0, register_views=True)  # poses stated this uncertain


def _errors(cap, exact, state, centre):
    return np.array([correction_size(a.camera.c2w @ np.linalg.inv(b.camera.c2w), centre)
                     for a, b in zip(cap.train(state), exact.train(state))])


def _residual(cap, state, i):
    """Median point-to-plane distance (m) of view ``i``'s depth to its neighbours' at the capture's poses."""
    from recon.poses import _extent_of, world_samples, associate, depth_view, neighbours

    rng = np.random.default_rng(0)
    dvs = [depth_view(v, 3000, rng) for v in cap.train(state)]
    extent, centre = _extent_of(dvs)
    c2w = np.stack([d.c2w for d in dvs])
    src, src_n = world_samples(dvs[i], c2w[i])
    r = []
    for j in neighbours(c2w, centre, 6)[i]:
        idx, q, n = associate(src, src_n, dvs[j], c2w[j], 0.1 * extent, 0.7)
        r.append(np.abs(np.sum(n * (src[idx] - q), 1)))
    return float(np.median(np.concatenate(r)))


def test_a_view_off_along_its_axis_is_registered_back_to_the_others(storage_capture):
    exact = load_capture(storage_capture, splits=("train",))
    centre = np.vstack([v.points()[0][::20] for v in exact.train("start")]).mean(0)
    # Shift one view 15 mm along its optical axis and turn it 0.4 degrees about its own centre.
    bad = 5
    v = exact.train("start")[bad]
    E = np.eye(4)
    E[:3, :3] = rotation_about_axis(np.array([0.3, 1.0, -0.2]), np.radians(0.4))
    E[:3, 3] = v.camera.center - E[:3, :3] @ v.camera.center + 0.015 * v.camera.c2w[:3, 2]
    views = {s: dict(exact.views[s]) for s in exact.views}
    views["start"]["train"] = [corrected(w, E) if i == bad else w for i, w in enumerate(exact.train("start"))]
    given = type(exact)(views=views, root=exact.root, meta={})
    before = _errors(given, exact, "start", centre)[bad]
    out, report = register_capture(given, STATED.with_(register_between_states=True))
    after = _errors(out, exact, "start", centre)
    # Its depth agrees with the other views' again (quantisation-level residual), ...
    assert _residual(given, "start", bad) > 5e-3 and _residual(out, "start", bad) < 1e-3
    # ... its rotation is nearer the truth, and the directions its depth leaves open (sliding along the
    # faces it sees) keep the given pose rather than wander, ...
    assert after[bad][0] < 0.5 * before[0] and after[bad][1] < before[1] + 0.5, (before, after[bad])
    # ... and the views that were right stay right (the mean correction is removed: the frame does not move).
    others = np.delete(after, bad, axis=0)
    assert np.median(others[:, 0]) < 0.1 and np.median(others[:, 1]) < 2.0, others
    assert report.rotation_deg["start"][bad] > 0.2 and report.between_states["rotation_deg"] < 0.2


def test_exact_poses_stay_nearly_exact(storage_capture):
    exact = load_capture(storage_capture, splits=("train",))
    centre = np.vstack([v.points()[0][::20] for v in exact.train("start")]).mean(0)
    out, _ = register_capture(exact, STATED)
    for s in ("start", "end"):
        e = _errors(out, exact, s, centre)
        assert np.median(e[:, 0]) < 0.15 and np.median(e[:, 1]) < 3.0, (s, e)
    for cfg in (ReconConfig(), ReconConfig(pose_sigma_deg=0.5, register_views=False)):  # exact poses stated, or off
        off, report = register_capture(exact, cfg)
        assert off is exact and not report.corrections


def test_drifting_pose_noise_is_a_walk_round_the_object():
    from twin.camera import Camera, look_at
    from twin.synth.synthesize import SynthOptions, drift_errors, path_order

    K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
    az = np.random.default_rng(1).permutation(np.linspace(0, 2 * np.pi, 40, endpoint=False))
    cams = [Camera(K, look_at(np.array([2 * np.cos(a), 2 * np.sin(a), 1.0]), np.zeros(3)), 100, 100) for a in az]
    order = path_order(cams, np.zeros(3))
    assert np.all(np.diff(np.unwrap(az[order])) > 0)  # the walk goes round once
    cams = [cams[i] for i in order]
    opts = SynthOptions(pose_noise_deg=0.5, pose_noise_mm=5.0, pose_drift=True)
    err = drift_errors(cams, opts, np.random.default_rng(0))
    shifts = np.array([e[1] for e in err])
    angles = np.array([np.degrees(np.arccos(np.clip((np.trace(e[0]) - 1) / 2, -1, 1))) for e in err])
    assert np.allclose(shifts[0], 0) and angles[0] < 1e-9  # the recording's first view is exact
    # Neighbours along the path differ by far less than the errors themselves (a walk, not independent).
    step = np.linalg.norm(np.diff(shifts, axis=0), axis=1).mean()
    assert step < 0.35 * np.linalg.norm(shifts, axis=1).mean()
    # Over many walks the last view's error has about the stated std.
    last = np.array([drift_errors(cams, opts, np.random.default_rng(k))[-1][1] for k in range(200)])
    assert 3.5e-3 < last.std(0).mean() < 6.5e-3


def _moved_views(views, rng, deg: float, mm: float, common: np.ndarray | None = None):
    """The views each turned by ``deg`` about a random axis through its camera and shifted ``mm``
    (random direction), after the common world-side move ``common`` (4,4)."""
    out = []
    for v in views:
        E = np.eye(4) if common is None else common.copy()
        R = rotation_about_axis(rng.normal(size=3), np.radians(deg))
        c = E[:3, :3] @ v.camera.center + E[:3, 3]
        D = np.eye(4)
        D[:3, :3] = R
        D[:3, 3] = c - R @ c + rng.normal(size=3) / np.sqrt(3) * mm / 1000
        out.append(corrected(v, D @ E))
    return out


def test_the_other_states_views_come_onto_the_canonical_static_surfaces(storage_capture):
    """Each end view registered alone (``register_onto_views``) to the start views' static depth: a
    common offset of the end state (the frame between the states) and each view's own error shrink; the moved parts, whose
    pixels are left out, do not pull; stated exact, nothing moves."""
    from recon.poses import depth_view, register_to_reference

    exact = load_capture(storage_capture, splits=("train",))
    centre = np.vstack([v.points()[0][::20] for v in exact.train("start")]).mean(0)
    common = np.eye(4)
    common[:3, :3] = rotation_about_axis(np.array([0.2, 0.1, 1.0]), np.radians(0.4))
    common[:3, 3] = centre - common[:3, :3] @ centre + np.array([0.004, -0.003, 0.002])
    given = _moved_views(exact.train("end"), np.random.default_rng(3), 0.3, 3.0, common)
    rng = np.random.default_rng(0)
    static = lambda v: v.labels == 0  # noqa: E731
    ref = [depth_view(v, 3000, rng, keep=static(v)) for v in exact.train("start")]
    mov = [depth_view(v, 3000, rng, keep=static(v)) for v in given]
    C, sizes = register_to_reference(mov, ref, STATED.with_(register_onto_views=True))
    before = np.array([correction_size(g.camera.c2w @ np.linalg.inv(e.camera.c2w), centre)
                       for g, e in zip(given, exact.train("end"))])
    after = np.array([correction_size(c @ g.camera.c2w @ np.linalg.inv(e.camera.c2w), centre)
                      for c, g, e in zip(C, given, exact.train("end"))])
    # Views with a few hundred flat static pixels (at 96 px some see mostly edges and grazing faces).
    seen = np.array([len(d.samples) >= 200 for d in mov])
    assert seen.mean() >= 0.5
    b, a = before[seen], after[seen]
    # The rotation error halves; the directions the static depth leaves open keep the given pose
    # (the prior), so the displacement shrinks less, but does not grow; ...
    assert np.median(a[:, 0]) < 0.5 * np.median(b[:, 0]) and np.median(a[:, 1]) < np.median(b[:, 1]), (b, a)
    # ... and the depth lies on the reference surfaces again.
    def residual(poses):
        from recon.poses import associate, world_samples

        r = []
        for i in np.nonzero(seen)[0]:
            src, src_n = world_samples(mov[i], poses[i])
            for j in range(len(ref)):
                idx, q, n = associate(src, src_n, ref[j], ref[j].c2w, 0.05, 0.7)
                r.append(np.abs(np.sum(n * (src[idx] - q), 1)))
        return float(np.median(np.concatenate(r)))

    given_poses = np.stack([d.c2w for d in mov])
    assert residual(C @ given_poses) < 0.5 * residual(given_poses)
    assert np.allclose(sizes[:, 0], [correction_size(c, centre)[0] for c in C])  # (deg, mm) per view
    # Stated exact (the default): the prior (0.01 deg / 0.1 mm) holds every view within a few
    # hundredths of a degree of where it was given, against the 0.3 deg it corrects above.
    C0, sizes0 = register_to_reference(mov, ref, ReconConfig())
    assert sizes0[:, 0].max() < 0.05 and np.median(sizes0[:, 1]) < 0.3, sizes0


def _wedge_view(slopes: tuple[float, float], step: float = 0.0, f: float = 100.0, size: int = 96):
    """A view (camera at the origin, OpenCV axes) of two planes meeting at a vertical crease in the
    middle column, 1.2 m away: depth grows by ``slopes`` (m per m sideways) left / right of it, and
    by ``step`` (m) more below the middle row (a depth edge). The object ends 12 columns right of the crease."""
    from types import SimpleNamespace

    from twin.camera import Camera

    K = np.array([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]])
    jj, ii = np.meshgrid(np.arange(size) + 0.5, np.arange(size) + 0.5)
    x = (jj - size / 2) / f  # ray direction x/z
    # z = 1.2 + s * X on each side, with X = x * z  ->  z = 1.2 / (1 - s * x)
    s = np.where(x < 0, -slopes[0], slopes[1])
    depth = 1.2 / (1 - s * x) + np.where(ii > size / 2, step, 0.0)
    mask = np.ones((size, size), bool)
    mask[:, size // 2 + 12:] = False
    return SimpleNamespace(mask=mask, depth=depth, camera=Camera(K, np.eye(4), size, size))


def test_an_oblique_face_is_kept_for_the_registration_and_a_depth_edge_is_not():
    """Regression (storage 3p s31, 2026-12-23): the edge test took a face turned more than ~55 deg
    from the camera for an edge (its depth spans centimetres over 3 pixels), so every view kept only
    its most frontal face, and a view registered to exact neighbours kept most of its error (0.40 ->
    0.23 deg on 8 views; 0.07 deg once the oblique faces count). A face's slope is no edge; a jump
    in depth is."""
    from recon.poses import depth_view

    rng = np.random.default_rng(0)
    dv = depth_view(_wedge_view((np.tan(np.radians(30)), np.tan(np.radians(62)))), 10 ** 6, rng)
    left, right = dv.valid[2:-2, 2:44], dv.valid[2:-2, 51:58]
    assert left.mean() > 0.9 and right.mean() > 0.9, (left.mean(), right.mean())
    assert not dv.valid[:, 47:49].any()  # the crease: its pixels' normals blend the two faces'
    n = dv.normals[dv.valid]
    assert np.linalg.eigvalsh(n.T @ n / len(n))[1] > 0.1  # two directions of normals, not one
    # A 5 cm step in depth (a part in front of another) is an edge: the rows next to it are left out.
    dv = depth_view(_wedge_view((0.2, 0.2), step=0.05), 10 ** 6, rng)
    assert not dv.valid[47:49].any() and dv.valid[20:40, 2:44].mean() > 0.9


def test_noisy_far_depth_is_smoothed_until_its_normals_hold_and_its_steps_stay_steps():
    """Regression (fridge 3p s1319, issue 25's all-nuisance set, 2026-12-24): at 2.5 m, depth noise of 2 mm
    at 1 m growing with depth squared (13 mm) is most of a pixel's 17 mm footprint; the normals from
    neighbouring pixels came out ~20 deg off, the crease test left 2 % of the object's pixels, and the
    registration kept the views' error (0.50 deg spread before and after). Smoothed until the noise is
    0.2 footprints, 80 % of the pixels register and the spread falls to 0.10 deg."""
    from recon.data import denoised_depth, depth_noise
    from recon.poses import depth_view

    rng = np.random.default_rng(3)
    clean = _wedge_view((0.3, 0.3), step=0.15)
    noisy = _wedge_view((0.3, 0.3), step=0.15)
    noisy.depth = clean.depth + rng.normal(0, 0.006, clean.depth.shape)  # half the 12 mm footprint
    assert abs(depth_noise(np.where(noisy.mask, noisy.depth, 0)) - 0.006) < 0.001
    # Depth that is already smooth enough is kept as it is, to the bit.
    flat = np.where(clean.mask, clean.depth, 0.0)
    assert denoised_depth(flat, clean.camera.K, 0.2, 4.0)[0] is flat
    smoothed = _wedge_view((0.3, 0.3), step=0.15)
    smoothed.depth, noise, width = denoised_depth(np.where(noisy.mask, noisy.depth, 0.0), noisy.camera.K, 0.2, 4.0)
    assert 1.4 < width < 1.8  # sqrt(0.5 / 0.2)
    truth = depth_view(clean, 10 ** 6, rng).normals
    raw, dv = depth_view(noisy, 10 ** 6, rng), depth_view(smoothed, 10 ** 6, rng)
    face = np.s_[4:44, 4:44]  # the left face, above the step
    assert raw.valid[face].mean() < 0.3 and dv.valid[face].mean() > 0.8, (raw.valid[face].mean(), dv.valid[face].mean())
    both = dv.valid & (np.abs(truth).sum(-1) > 0)
    assert np.median(np.degrees(np.arccos(np.clip((dv.normals * truth).sum(-1)[both], -1, 1)))) < 3.0
    # A 15 cm step (25 x the noise, 6 x the filter's range) stays a step: the rows next to it are still left out.
    assert not dv.valid[47:49, :44].any()


def _textured_plane_view(c2w_true: np.ndarray, c2w_given: np.ndarray, gain: float = 1.0, f: float = 100.0,
                         size: int = 96):
    """A view of the textured plane z = 1.2 m (world), seen by a camera looking along +z (OpenCV axes,
    no rotation) from ``c2w_true`` (4,4), whose pose is written as ``c2w_given``; ``gain`` scales its
    exposure."""
    from types import SimpleNamespace

    from twin.camera import Camera

    K = np.array([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]])
    jj, ii = np.meshgrid(np.arange(size) + 0.5, np.arange(size) + 0.5)
    t = c2w_true[:3, 3]
    depth = np.full((size, size), 1.2 - t[2])
    X, Y = t[0] + (jj - size / 2) / f * depth, t[1] + (ii - size / 2) / f * depth
    tex = 0.45 + 0.2 * np.sin(2 * np.pi * X / 0.05) * np.sin(2 * np.pi * Y / 0.07) + 0.1 * np.cos(2 * np.pi * (X + Y) / 0.11)
    rgb = np.clip(gain * tex[..., None] * np.array([0.9, 0.7, 0.5]), 0, 1).astype(np.float32)
    return SimpleNamespace(mask=np.ones((size, size), bool), depth=depth, rgb=rgb,
                           camera=Camera(K, c2w_given, size, size))


def test_the_shading_pins_the_slide_that_the_depth_leaves_open():
    """A view of one plane, off by 6 mm / -4 mm along it: depth cannot tell (the plane's depth is the
    same), the texture can. With the shading term the view comes back to within a millimetre, also
    when its exposure differs from the references' by 30 %; with depth alone it stays where given."""
    from dataclasses import replace

    from recon.poses import depth_view, register_to_reference

    def pose(x, y):
        P = np.eye(4)
        P[:3, 3] = (x, y, 0.0)
        return P

    rng = np.random.default_rng(0)
    ref = [depth_view(_textured_plane_view(pose(x, y), pose(x, y)), 3000, rng) for x, y in ((0, 0), (0.1, 0), (0, 0.1))]
    off = np.array([0.006, -0.004, 0.0])
    true = pose(0.05, 0.02)
    moving = depth_view(_textured_plane_view(true, pose(0.05 + off[0], 0.02 + off[1]), gain=1.3), 3000, rng)

    def left(cfg):
        C, _ = register_to_reference([moving], ref, cfg)
        E = C[0] @ moving.c2w @ np.linalg.inv(true)
        return 1000 * np.linalg.norm(E[:3, 3]), correction_size(E, np.array([0.05, 0.02, 1.2]))[0]

    mm, deg = left(STATED)
    assert mm < 1.0 and deg < 0.05, (mm, deg)
    mm0, _ = left(replace(STATED, register_photometric=0.0))
    assert mm0 > 0.8 * 1000 * np.linalg.norm(off), mm0


def test_a_common_offset_of_the_other_state_is_one_correction_that_keeps_the_views_relative_poses(storage_capture):
    """The default onto step moves the other state's views together: an offset shared by all of them
    (0.4 deg, 5 mm) comes back, each view by the same correction, so poses the registration within the
    state made consistent stay so."""
    from recon.poses import depth_view, register_to_reference

    exact = load_capture(storage_capture, splits=("train",))
    centre = np.vstack([v.points()[0][::20] for v in exact.train("start")]).mean(0)
    common = np.eye(4)
    common[:3, :3] = rotation_about_axis(np.array([0.2, 0.1, 1.0]), np.radians(0.4))
    common[:3, 3] = centre - common[:3, :3] @ centre + np.array([0.004, -0.003, 0.002])
    given = [corrected(v, common) for v in exact.train("end")]
    rng = np.random.default_rng(0)
    ref = [depth_view(v, 3000, rng, keep=v.labels == 0) for v in exact.train("start")]
    mov = [depth_view(v, 3000, rng, keep=v.labels == 0) for v in given]
    C, _ = register_to_reference(mov, ref, STATED)
    assert np.allclose(C, C[0], atol=1e-12)  # one correction for all
    left = correction_size(C[0] @ common, centre)
    assert left[0] < 0.05 and left[1] < 0.5, left  # from 0.4 deg / 6.7 mm


def test_the_joint_registration_undoes_a_drift_that_steps_view_by_view_leave(storage_capture):
    """Pose error that drifts along the camera path (each view's error the previous one's plus a
    little): neighbours agree with each other nearly everywhere, so a view registered alone to them
    barely moves; solved together, every pair's evidence reaches the whole chain."""
    from twin.synth.synthesize import SynthOptions, _moved, drift_round

    exact = load_capture(storage_capture, splits=("train",))
    centre = np.vstack([v.points()[0][::20] for v in exact.train("start")]).mean(0)
    train = exact.train("start")
    errs = drift_round([v.camera for v in train], centre, SynthOptions(pose_noise_deg=0.5, pose_noise_mm=5.0,
                                                                       pose_drift=True), np.random.default_rng(4))
    views = {s: dict(exact.views[s]) for s in exact.views}
    views["start"]["train"] = [corrected(v, _moved(v.camera, R, t).c2w @ np.linalg.inv(v.camera.c2w))
                               for v, (R, t) in zip(train, errs)]
    given = type(exact)(views=views, root=exact.root, meta={})

    def spread(cap):
        """Mean rotation (deg) of the views' errors with their mean removed (what the depth can see)."""
        from recon.poses import remove_mean

        E = np.stack([a.camera.c2w @ np.linalg.inv(b.camera.c2w) for a, b in zip(cap.train("start"), train)])
        return float(np.mean([correction_size(c, centre)[0] for c in remove_mean(E, centre)]))

    joint = spread(register_capture(given, STATED)[0])
    alone = spread(register_capture(given, STATED.with_(register_jointly=False))[0])
    assert joint < 0.6 * alone and joint < 0.5 * spread(given), (spread(given), alone, joint)


def test_the_drift_ratio_tells_a_walk_from_independent_errors():
    """Corrections that are a random walk along the views' order (odometry) have a von Neumann ratio
    far below 1; independent ones about 1, so "auto" keeps the mean frame for them."""
    from recon.poses import drift_ratio, pose_prior, state_frame, twist

    centre, prior = np.zeros(3), pose_prior(STATED)
    sd = 1 / np.sqrt(prior)
    rng = np.random.default_rng(3)
    walks, independent = [], []
    for _ in range(40):
        steps = rng.normal(size=(32, 6)) * sd / np.sqrt(31)
        walks.append(drift_ratio(np.stack([twist(t, centre) for t in np.cumsum(steps, 0)]), centre, prior))
        independent.append(drift_ratio(np.stack([twist(t, centre) for t in rng.normal(size=(32, 6)) * sd]),
                                       centre, prior))
    limit = 1 - STATED.register_drift_z * np.sqrt(30 / (31 * 33))
    assert max(walks) < limit < min(independent), (max(walks), limit, min(independent))
    assert abs(np.mean(independent) - 1) < 0.1
    C = np.stack([twist(t, centre) for t in rng.normal(size=(32, 6)) * sd])
    assert state_frame(C, [], centre, STATED)[1]["frame"] == "mean"
    first, info = state_frame(C, [], centre, STATED.with_(register_frame="first"))
    assert info["frame"] == "first" and np.allclose(first[0], np.eye(4))
    from recon.poses import PoseRegistration

    one = np.zeros(1)
    note = PoseRegistration({"start": first}, {"start": one}, {"start": one}, {"start": one}, {"start": []},
                            {"start": info}).events()[0]
    assert "as configured" in note and "drift along" not in note, note  # independent errors: no drift claimed
    rel = lambda X: np.linalg.inv(X[0]) @ X[5]  # noqa: E731 - the views' relative poses are kept
    assert np.allclose(rel(first), rel(C))


def test_a_drifting_recording_keeps_its_first_views_frame(storage_capture):
    """A state recorded as odometry does: views in the order of the walk round the object, the pose
    error a random walk from an exact first view. The depth cannot see where the whole state sits;
    the given poses' mean is off by the walk's mean, the first view is not, and the registration
    notices the drift and keeps the first view's frame."""
    from twin.synth.synthesize import SynthOptions, _moved, drift_errors, path_order

    exact = load_capture(storage_capture, splits=("train",))
    centre = np.vstack([v.points()[0][::20] for v in exact.train("start")]).mean(0)
    train = [exact.train("start")[i] for i in path_order([v.camera for v in exact.train("start")], centre)]
    walk = drift_errors([v.camera for v in train], SynthOptions(pose_noise_deg=0.5, pose_noise_mm=5.0, pose_drift=True),
                        np.random.default_rng(6))
    views = {s: dict(exact.views[s]) for s in exact.views}
    views["start"]["train"] = [corrected(v, _moved(v.camera, R, t).c2w @ np.linalg.inv(v.camera.c2w))
                               for v, (R, t) in zip(train, walk)]
    given = type(exact)(views=views, root=exact.root, meta={})
    truth = type(exact)(views={**views, "start": {"train": train}}, root=exact.root, meta={})

    def left(cfg):
        out, report = register_capture(given, cfg)
        return _errors(out, truth, "start", centre).mean(0), report.frames

    auto, frames = left(STATED)
    mean, _ = left(STATED.with_(register_frame="mean"))
    assert frames["start"]["frame"] == "first" and frames["end"]["frame"] == "mean", frames
    assert auto[0] < 0.5 * mean[0] and auto[0] < 0.1, (auto, mean)
