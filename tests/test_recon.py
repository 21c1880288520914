"""A tiny end-to-end reconstruction that still checks real properties, and the pieces it is made of."""

import json
import shutil

import numpy as np
import pytest

from recon.config import ReconConfig
from recon.evaluate import evaluate
from recon.pipeline import reconstruct, save_reconstruction
from twin.capture import load_capture


@pytest.fixture(scope="module")
def revolute_capture(make_capture):
    return make_capture("microwave2", "microwave", 2, seed=4, views=14, resolution=64)


@pytest.fixture(scope="module")
def prismatic_capture(make_capture):
    return make_capture("table2", "table", 2, seed=2, views=14, resolution=64)


def _without_gt(cap_dir, tmp_path):
    dst = tmp_path / "capture"
    shutil.copytree(cap_dir, dst, ignore=shutil.ignore_patterns("gt"))
    return dst


@pytest.mark.slow
def test_tiny_reconstruction_recovers_a_revolute_joint(revolute_capture, tmp_path):
    cap = load_capture(_without_gt(revolute_capture, tmp_path), splits=("train",))  # no gt/ to read at all
    rec = reconstruct(cap, cfg=ReconConfig.tiny(), seed=0)
    assert len(rec.twin.parts) == 2
    (joint,) = rec.twin.movable_joints
    assert joint.type == "revolute"
    res = evaluate(rec.twin, revolute_capture)
    assert res["types_correct"]
    j = res["joints"][0]
    assert j["axis_ang"] < 3.0, j  # a few degrees at 64 px, 14 views
    assert j["axis_pos"] < 0.2, j  # x10 units: 2 cm
    assert j["part_motion"] < 2.0, j
    lo, hi = joint.lower, joint.upper
    assert all(lo <= q <= hi for q in joint.states.values())
    # Each part looks like its pixels: its colour is their mean RGB (black meshes were the bug).
    for part in rec.twin.parts:
        seen = np.concatenate([v.rgb[v.labels == part.label] for s in ("start", "end") for v in cap.train(s)])
        np.testing.assert_allclose(part.color, seen.mean(0), atol=0.08, err_msg=part.name)
    out = save_reconstruction(rec, tmp_path / "twin_out")
    log = json.loads((out / "train_log.json").read_text())
    assert log["curves"] and log["events"]
    # The written twin loads and exports.
    from twin.model import Twin

    back = Twin.load(out)
    assert back.to_json()["joints"][0]["type"] == "revolute"
    # The visual surfaces sit on the captured depth; the part meshes (collision, mass) a shell outside it.
    from twin.deps import open3d

    o3d = open3d()
    state = rec.twin.canonical_state
    pts = np.vstack([v.points()[0] for v in cap.train(state)])[::7].astype(np.float32)
    med = {}
    for visual in (False, True):
        scene = o3d.t.geometry.RaycastingScene()
        for m in back.posed_meshes(back.state_config(state), visual=visual).values():
            scene.add_triangles(o3d.core.Tensor(np.asarray(m.vertices, np.float32)),
                                o3d.core.Tensor(np.asarray(m.faces, np.uint32)))
        med[visual] = float(np.median(scene.compute_distance(o3d.core.Tensor(pts)).numpy()))
    assert all(p.visual for p in back.parts)
    assert med[True] < 0.5 * med[False] and med[False] > 0.6 * ReconConfig.tiny().mesh_shell, med


@pytest.mark.slow
def test_tiny_reconstruction_recovers_a_prismatic_joint(prismatic_capture):
    cap = load_capture(prismatic_capture, splits=("train",))
    rec = reconstruct(cap, cfg=ReconConfig.tiny(), seed=0)
    (joint,) = rec.twin.movable_joints
    assert joint.type == "prismatic"
    res = evaluate(rec.twin, prismatic_capture)
    j = res["joints"][0]
    assert j["axis_ang"] < 3.0 and j["part_motion"] < 0.01, j  # a few degrees at 64 px, 14 views
    assert any("prismatic" in e for e in rec.log["events"])


def test_motion_init_recovers_a_known_rigid_motion():
    """Registration recovers a random rigid motion of a textured box from its points alone."""
    import trimesh
    from scipy.spatial.transform import Rotation

    from recon.motion_init import estimate_part_motion

    rng = np.random.default_rng(3)
    box = trimesh.creation.box(extents=[0.4, 0.3, 0.05])
    pts = box.sample(6000, seed=1)
    R = Rotation.from_rotvec([0, 0, 0.6]).as_matrix()
    t = np.array([0.1, -0.2, 0.05])
    moved = box.sample(6000, seed=2) @ R.T + t
    colours = {"a": np.c_[np.sin(pts[:, 0] * 40), np.cos(pts[:, 1] * 40), pts[:, 2]] * 0.5 + 0.5}
    back = (moved - t) @ R
    colours["b"] = np.c_[np.sin(back[:, 0] * 40), np.cos(back[:, 1] * 40), back[:, 2]] * 0.5 + 0.5
    m = estimate_part_motion({"a": pts, "b": moved}, "a", "b", None, 0.5, rng, colours)
    from twin.geometry import geodesic_angle

    assert np.degrees(geodesic_angle(m.R, R)) < 1.0
    assert np.linalg.norm(m.T - t) < 0.01


def test_hinge_fit_turns_a_door_about_its_line_without_shifting_along_it():
    """From a rigid start 3 degrees and 2 cm off (shifted along its axis too), the hinge-constrained
    ICP recovers the door's 40-degree turn about a line 30 cm off the origin: no shift along the
    axis, the line where it is, every point within a millimetre."""
    import trimesh
    from scipy.spatial.transform import Rotation

    from recon.motion_init import hinge_axis, hinge_fit

    door = trimesh.creation.box(extents=[0.4, 0.02, 0.6])
    door.apply_translation([0.5, 0.2, 0.3])
    handle = trimesh.creation.box(extents=[0.02, 0.04, 0.15])
    handle.apply_translation([0.65, 0.23, 0.3])
    pts = np.vstack([door.sample(12000, seed=1), handle.sample(1000, seed=2)])
    line, u = np.array([0.3, 0.2, 0.0]), np.array([0.0, 0.0, 1.0])
    R = Rotation.from_rotvec(np.radians(40.0) * u).as_matrix()
    rng = np.random.default_rng(0)
    end = np.vstack([door.sample(12000, seed=3), handle.sample(1000, seed=4)])
    end = (end - line) @ R.T + line + rng.normal(0.0, 0.001, end.shape)
    tilt = np.array([0.03, -0.02, 1.0]) / np.linalg.norm([0.03, -0.02, 1.0])
    R0 = Rotation.from_rotvec(np.radians(37.0) * tilt).as_matrix()
    T0 = line - R0 @ line + np.array([0.01, -0.01, 0.02])
    Rf, Tf, fitness, rmse = hinge_fit(pts, end, R0, T0, 0.01, 0.005)
    p, axis = hinge_axis(Rf, Tf)
    assert abs(Tf @ axis) < 1e-9  # a turn about a line, whatever the start
    assert abs(abs(axis @ u) - 1.0) < 1e-5 and np.linalg.norm(p - line) < 1e-3, (axis, p)
    truth = (pts - line) @ R.T + line
    assert np.abs(pts @ Rf.T + Tf - truth).max() < 1e-3
    assert fitness > 0.99 and rmse < 0.005  # point-to-point: the two samplings are 6 mm apart
    # hinge_axis: the point of a turn's line nearest the origin, whatever point built it.
    q, v = hinge_axis(R, (line + 0.7 * u) - R @ (line + 0.7 * u))
    assert np.allclose(q, line) and np.allclose(v, u)


def test_locality_filter_drops_false_matches():
    from recon.correspondence import Matches, locality_filter

    rng = np.random.default_rng(0)
    p = rng.uniform(0, 0.05, size=(300, 3))
    q = p + [0.2, 0, 0]
    bad = rng.choice(300, 20, replace=False)
    q[bad] += rng.uniform(0.05, 0.2, size=(20, 3))
    m = locality_filter(Matches(p, q, np.zeros(300, int), np.zeros(300, int)), r=0.01, r_out=0.02)
    assert 200 < len(m) <= 280
    # No kept match moves differently from the rigid translation (every false one was dropped).
    assert np.allclose(m.q - m.p, [0.2, 0, 0], atol=0.02)


def test_joint_extraction_from_a_known_motion():
    from recon.joints import extract_joint, observed_limits
    from twin.geometry import joint_motion

    o, d, q = np.array([0.3, -0.2, 0.1]), np.array([0.0, 0.6, 0.8]), 0.7
    M = joint_motion("revolute", o, d, q)
    j = extract_joint(M[:3, :3], M[:3, 3], "revolute", centroid=np.array([0.5, 0, 0]))
    assert abs(abs(j.axis @ d) - 1) < 1e-9 and abs(j.value - q) < 1e-9
    assert np.linalg.norm(np.cross(j.origin - o, d)) < 1e-9  # on the true axis line
    lo, hi = observed_limits("revolute", q, ReconConfig())
    assert lo < 0 < q < hi
    jp = extract_joint(np.eye(3), np.array([0.0, 0.3, 0.0]), "prismatic", np.zeros(3))
    assert np.allclose(jp.axis, [0, 1, 0]) and abs(jp.value - 0.3) < 1e-12


def test_gaussian_soft_and_hard_motion_agree_for_one_hot_weights():
    import torch

    from recon.gaussians import ArticulatedGaussians

    n = 50
    means = torch.randn(n, 3)
    logits = torch.full((n, 2), -30.0)
    logits[:25, 0] = 30
    logits[25:, 1] = 30
    R = np.stack([np.eye(3), np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])])
    T = np.stack([np.zeros(3), np.array([0.1, 0.2, 0.3])])
    m = ArticulatedGaussians(means, torch.rand(n, 3), logits, torch.full((n, 3), 0.01), 0.5, 0, R, T)
    soft, qs = m.posed(True, "soft")
    hard, qh = m.posed(True, "hard")
    torch.testing.assert_close(soft, hard, atol=1e-5, rtol=0)
    expected = means[25:] @ torch.as_tensor(R[1], dtype=torch.float32).T + torch.as_tensor(T[1], dtype=torch.float32)
    torch.testing.assert_close(hard[25:], expected, atol=1e-5, rtol=0)
    torch.testing.assert_close(hard[:25], means[:25])


def test_a_model_moved_into_another_frame_is_the_same_object_there():
    """move_frame(H): both states' Gaussians (means and orientations) are where H puts the old ones,
    for a turning part and a sliding one whose stored rotation is not the identity (it is frozen)."""
    import torch

    from recon.gaussians import ArticulatedGaussians, quat_to_rotmat
    from twin.geometry import rotation_about_axis

    n = 60
    means = torch.randn(n, 3)
    logits = torch.full((n, 3), -30.0)
    for k in range(3):
        logits[20 * k:20 * (k + 1), k] = 30
    R = np.stack([np.eye(3), rotation_about_axis(np.array([0.2, 0.1, 1.0]), 0.7), rotation_about_axis(np.array([1.0, 0, 0]), 0.3)])
    T = np.stack([np.zeros(3), np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.25, 0.0])])
    m = ArticulatedGaussians(means, torch.rand(n, 3), logits, torch.full((n, 3), 0.01), 0.5, 0, R, T,
                             torch.nn.functional.normalize(torch.randn(n, 4), dim=-1))
    m.prismatic[2] = True
    H = np.eye(4)
    H[:3, :3], H[:3, 3] = rotation_about_axis(np.array([0.3, -1.0, 0.4]), 0.4), np.array([0.5, -0.2, 0.1])
    Rh, th = torch.as_tensor(H[:3, :3], dtype=torch.float32), torch.as_tensor(H[:3, 3], dtype=torch.float32)
    before = [tuple(t.detach().clone() for t in m.posed(o, "hard")) for o in (False, True)]
    m.move_frame(H)
    for o, (mu, q) in zip((False, True), before):
        mu2, q2 = m.posed(o, "hard")
        torch.testing.assert_close(mu2, mu @ Rh.T + th, atol=1e-5, rtol=0)
        torch.testing.assert_close(quat_to_rotmat(q2), Rh @ quat_to_rotmat(q), atol=1e-5, rtol=0)


def test_the_frame_of_both_states_counts_every_given_pose_and_of_two_recordings_the_first():
    from recon.config import ReconConfig
    from recon.pipeline import frame_share
    from twin.capture import Capture

    views = {"start": [object()] * 30, "end": [object()] * 10}
    cfg = ReconConfig(pose_sigma_deg=0.5)
    shared = Capture(views={}, meta={"pose_registration": {"start": {}, "end": {}}})
    assert frame_share(shared, views, "end", cfg) == 0.25 and frame_share(shared, views, "start", cfg) == 0.75
    assert frame_share(shared, views, "end", cfg.with_(register_both_frames=False)) == 0.0
    two = Capture(views={}, meta={"pose_registration": {"between_recordings": {"rotation_deg": 40.0}}})
    assert frame_share(two, views, "end", cfg) == 0.0 and frame_share(two, views, "start", cfg) == 1.0


def test_ssim_matches_a_reference_convolution():
    import torch
    import torch.nn.functional as F

    from recon.losses import ssim

    torch.manual_seed(0)
    a = torch.rand(30, 41, 3)
    b = (a + 0.2 * torch.rand(30, 41, 3)).clamp(0, 1)
    g = torch.exp(-(torch.arange(11.0) - 5) ** 2 / (2 * 1.5 ** 2))
    g /= g.sum()
    w = (g[:, None] @ g[None, :])[None, None]
    x, y = a.permute(2, 0, 1)[:, None], b.permute(2, 0, 1)[:, None]
    mx, my = F.conv2d(x, w, padding=5), F.conv2d(y, w, padding=5)
    sxx = F.conv2d(x * x, w, padding=5) - mx ** 2
    syy = F.conv2d(y * y, w, padding=5) - my ** 2
    sxy = F.conv2d(x * y, w, padding=5) - mx * my
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    ref = (((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx ** 2 + my ** 2 + c1) * (sxx + syy + c2))).mean()
    assert abs(float(ssim(a, b)) - float(ref)) < 1e-5


def test_reconstruct_cli_rejects_bad_options(capsys, tmp_path):
    from twin.app.cli import main

    assert main(["reconstruct", str(tmp_path / "nope")]) == 2
    assert "no such capture" in capsys.readouterr().err
    assert main(["reconstruct", "--device", "tpu"]) == 2


def test_a_door_whose_mirror_motion_matches_the_colours_better_still_gets_its_true_turn():
    """PartNet-Mobility 41083's door (real model, capture labels): ICP from the multi-start gave its
    true 27.3-degree turn (fitness 1.000, RMSE 4.9 mm) and the mirror turn, 152.6 degrees about a line
    on the slab's far side (fitness 0.987, RMSE 7.7 mm); the colours, shaded differently in the two
    states, lined up better under the mirror, and the colour tie-break took it. Colours only decide
    between results that fit the geometry equally well."""
    from scipy.spatial.transform import Rotation

    from recon.motion_init import pick_motion

    rng = np.random.default_rng(0)
    slab = np.c_[rng.uniform(0, 0.4, 4000), rng.choice([-0.01, 0.01], 4000), rng.uniform(0, 0.6, 4000)]
    turn = np.eye(4)
    turn[:3, :3] = Rotation.from_rotvec([0, 0, np.radians(27.3)]).as_matrix()
    flip = np.eye(4)  # the slab onto itself: half a turn about its own vertical centre line
    flip[:3, :3] = Rotation.from_rotvec([0, 0, np.pi]).as_matrix()
    flip[:3, 3] = [0.4, 0.0, 0.0]
    mirror = turn @ flip
    dst = slab @ turn[:3, :3].T + turn[:3, 3]
    front = slab[:, 1] > 0
    colours = {"a": np.where(front[:, None], [0.9, 0.2, 0.2], [0.2, 0.2, 0.9]),
               "b": np.where(front[:, None], [0.2, 0.2, 0.9], [0.9, 0.2, 0.2])}  # the faces' shading swapped
    results = [(mirror, 0.987, 0.0077), (turn, 1.0, 0.0049)]
    T, _, _ = pick_motion(results, slab, dst, colours, "a", "b", 0.01)
    assert np.allclose(T, turn)
    # Where the geometry cannot tell them apart, the colours do.
    T, _, _ = pick_motion([(mirror, 0.999, 0.0049), (turn, 1.0, 0.0049)], slab, dst, colours, "a", "b", 0.01)
    assert np.allclose(T, mirror)
