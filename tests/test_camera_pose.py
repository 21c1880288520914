"""Gradients of the rendering to each view's camera pose (recon/camera_pose.py), against the reference
rasterizer differentiated through a corrected viewmat, and by gradcheck."""

from __future__ import annotations

import numpy as np
import torch

from recon.camera_pose import (corrected_viewmat, gaussians_for_corrected_camera, remove_world_mean,
                               twist_matrix, world_correction)
from recon.rasterizer import rasterize
from recon.rasterizer_reference import rasterize_reference
from tests.test_rasterizer import H, W, _camera, _random_scene, _upstream

XI = torch.tensor([0.01, -0.02, 0.015, 0.02, -0.01, 0.03], dtype=torch.float64)


def _loss(out, up):
    return sum((o * u).sum() for o, u in zip((out.features, out.depth, out.alpha), up))


def test_moving_the_gaussians_renders_the_corrected_camera_and_its_gradient():
    scene = _random_scene(200, seed=3, dtype=torch.float64)
    vm, K = _camera(torch.float64)
    up = _upstream(scene["features"].shape[1], torch.float64)
    # The reference: autograd through the projection of a corrected world-to-camera matrix.
    xi_ref = XI.clone().requires_grad_(True)
    ref = rasterize_reference(scene["means"], scene["quats"], scene["scales"], scene["opacities"], scene["features"],
                              viewmat=corrected_viewmat(vm, xi_ref), K=K, width=W, height=H, min_transmittance=0.0)
    g_ref, = torch.autograd.grad(_loss(ref, up), xi_ref)
    # The fast rasterizer with a fixed viewmat, the Gaussians moved instead.
    xi = XI.clone().requires_grad_(True)
    means, quats = gaussians_for_corrected_camera(scene["means"], scene["quats"], vm, xi)
    fast = rasterize(means, quats, scene["scales"], scene["opacities"], scene["features"], viewmat=vm, K=K,
                     width=W, height=H, min_transmittance=0.0)
    g, = torch.autograd.grad(_loss(fast, up), xi)
    assert float(ref.alpha.detach().max()) > 0.5
    torch.testing.assert_close(fast.features, ref.features, atol=1e-7, rtol=0)
    torch.testing.assert_close(fast.depth, ref.depth, atol=1e-7, rtol=0)
    assert float(g_ref.abs().min()) > 1e-3  # every component of the twist moves the image
    torch.testing.assert_close(g, g_ref, rtol=1e-5, atol=1e-8)
    # A wrong correction (the inverse) does not reproduce the image.
    m2, q2 = gaussians_for_corrected_camera(scene["means"], scene["quats"], vm, -XI)
    wrong = rasterize(m2, q2, scene["scales"], scene["opacities"], scene["features"], viewmat=vm, K=K, width=W,
                      height=H, min_transmittance=0.0)
    assert float((wrong.features - ref.features).detach().abs().max()) > 1e-2


def test_gradcheck_of_the_pose_path():
    scene = _random_scene(4, seed=5, dtype=torch.float64, log_scale=-2.0, d=2)
    scene["means"][:, 2] = torch.tensor([2.0, 2.3, 2.6, 2.9], dtype=torch.float64)
    vm, K = _camera(torch.float64)
    K = K * torch.tensor([[0.25], [0.25], [1.0]], dtype=torch.float64)

    def f(xi):
        m, q = gaussians_for_corrected_camera(scene["means"], scene["quats"], vm, xi)
        out = rasterize(m, q, scene["scales"], scene["opacities"], scene["features"], viewmat=vm, K=K, width=10,
                        height=8, min_transmittance=0.0)
        return out.features, out.depth, out.alpha

    assert torch.autograd.gradcheck(f, (XI.clone().requires_grad_(True),), eps=1e-6, atol=1e-5, rtol=1e-4)
    assert torch.autograd.gradcheck(f, (torch.zeros(6, dtype=torch.float64, requires_grad=True),), eps=1e-6,
                                    atol=1e-5, rtol=1e-4)  # smooth at the given pose too


def test_world_correction_and_gauge_removal():
    rng = np.random.default_rng(0)
    c2w = np.stack([np.linalg.inv(_camera(torch.float64, yaw=y, pitch=0.1 * y, t=(0.1 * y, 0, 2.0))[0].numpy())
                    for y in np.linspace(-1, 1, 6)])
    xi = rng.normal(size=6) * 0.01
    C = world_correction(c2w[0], xi)
    np.testing.assert_allclose(C @ c2w[0], c2w[0] @ twist_matrix(torch.as_tensor(xi)).numpy(), atol=1e-12)
    # One world motion seen from every camera is pure gauge: removing the mean leaves ~nothing.
    G = np.eye(4)
    G[:3, :3] = twist_matrix(torch.tensor([0.002, -0.001, 0.003, 0, 0, 0], dtype=torch.float64))[:3, :3].numpy()
    G[:3, 3] = [0.001, 0.002, -0.001]
    xis = np.stack([np.concatenate([_log(np.linalg.inv(T) @ G @ T)]) for T in c2w])
    assert np.abs(xis).max() > 1e-3
    assert np.abs(remove_world_mean(xis, c2w, np.zeros(3))).max() < 5e-5  # second order in 3e-3
    # Independent per-view twists keep most of their size.
    ind = rng.normal(size=(6, 6)) * 0.01
    assert np.abs(remove_world_mean(ind, c2w, np.zeros(3))).max() > 0.005


def _log(T: np.ndarray) -> np.ndarray:
    import cv2

    return np.concatenate([cv2.Rodrigues(T[:3, :3])[0].ravel(), T[:3, 3]])


def test_the_opt_in_refinement_with_the_gaussians_moves_the_poses_and_logs_them(make_capture):
    """Off by default (the depth registration before training does better on its own); asked for,
    every training view's pose is learned with the Gaussians and the train log holds the result."""
    from recon.config import ReconConfig
    from recon.pipeline import reconstruct
    from twin.capture import load_capture

    cap = load_capture(make_capture("poses", "laptop", 2, views=6, test_views=1, resolution=48), splits=("train",))
    cfg = ReconConfig.tiny(pose_sigma_deg=0.5, pose_sigma_mm=5.0, refine_poses=True, register_views=False)
    assert not ReconConfig(pose_sigma_deg=0.5).refines_poses and cfg.refines_poses
    rec = reconstruct(cap, cfg=cfg, seed=0)
    log = rec.log
    assert any("refined with the Gaussians" in e for e in log["events"]), log["events"]
    for s in ("start", "end"):
        given = np.stack([v.camera.c2w for v in cap.train(s)])
        final = np.array(log["pose_refinement"][s]["camera_to_world"])
        assert log["pose_refinement"][s]["max_rotation_deg"] > 0.0
        assert 1e-6 < np.abs(final - given).max() < 0.05
