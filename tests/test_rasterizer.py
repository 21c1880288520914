"""The fast rasterizer against closed forms and the dense brute-force reference (outputs AND gradients)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import recon.rasterizer as rast
from recon.rasterizer import ALPHA_MIN, RenderOutput, rasterize
from recon.rasterizer_reference import rasterize_reference

W, H = 40, 32  # non-square on purpose
K_OFF = [[44.0, 0.0, 23.5], [0.0, 47.0, 14.25], [0.0, 0.0, 1.0]]  # off-centre principal point
PARAMS = ("means", "quats", "scales", "opacities", "features")


def _random_scene(n: int, seed: int, dtype=torch.float32, depth=2.5, log_scale=-3.0, opacity=(0.05, 0.95), d=4):
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g, dtype=dtype) * torch.tensor([0.7, 0.5, 0.4], dtype=dtype)
    means[:, 2] += depth
    quats = torch.randn(n, 4, generator=g, dtype=dtype)
    scales = torch.exp(torch.randn(n, 3, generator=g, dtype=dtype) * 0.5 + log_scale)
    lo, hi = opacity
    opacities = lo + (hi - lo) * torch.rand(n, generator=g, dtype=dtype)
    features = torch.rand(n, d, generator=g, dtype=dtype)
    return {"means": means, "quats": quats, "scales": scales, "opacities": opacities, "features": features}


def _camera(dtype=torch.float32, yaw=0.2, pitch=-0.1, t=(0.1, -0.05, 0.3)):
    """A world-to-camera matrix that is not the identity (rotation and translation)."""
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    Ry = torch.tensor([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]], dtype=dtype)
    Rx = torch.tensor([[1, 0, 0], [0, cp, -sp], [0, sp, cp]], dtype=dtype)
    vm = torch.eye(4, dtype=dtype)
    vm[:3, :3] = Rx @ Ry
    vm[:3, 3] = torch.tensor(t, dtype=dtype)
    return vm, torch.tensor(K_OFF, dtype=dtype)


def _outputs(out: RenderOutput, median: bool = False):
    o = [out.features, out.depth, out.alpha]
    return o + [out.median_depth] if median else o


def _render_and_grad(fn, scene, vm, K, upstream, **kw):
    leaves = {k: v.clone().requires_grad_(True) for k, v in scene.items()}
    out = fn(**leaves, viewmat=vm, K=K, width=W, height=H, **kw)
    outs = _outputs(out, median=True)
    loss = sum((o * u).sum() for o, u in zip(outs, upstream))
    grads = torch.autograd.grad(loss, [leaves[k] for k in PARAMS])
    return out, dict(zip(PARAMS, grads))


def _upstream(d, dtype=torch.float32, seed=7):
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(H, W, d, generator=g, dtype=dtype), torch.randn(H, W, generator=g, dtype=dtype),
            torch.randn(H, W, generator=g, dtype=dtype), torch.randn(H, W, generator=g, dtype=dtype)]


def _rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm().clamp(min=1e-30))


# ------------------------------------------------------------------------------------------------
# closed form


@pytest.mark.parametrize("dtype,tol", [(torch.float32, 1e-6), (torch.float64, 1e-12)])
def test_single_gaussian_matches_closed_form(dtype, tol):
    # An axis-aligned camera and a rotated anisotropic Gaussian: the EWA covariance in closed form.
    mean = np.array([0.05, -0.03, 2.0])
    ang = 0.6
    quat = np.array([math.cos(ang / 2), 0.0, 0.0, math.sin(ang / 2)])  # rotation about z by ang
    scale = np.array([0.12, 0.05, 0.06])
    opacity, feat = 0.8, np.array([0.25, -1.5])
    fx, fy, cx, cy = 44.0, 47.0, 23.5, 14.25
    R = np.array([[math.cos(ang), -math.sin(ang), 0], [math.sin(ang), math.cos(ang), 0], [0, 0, 1]])
    Sigma = R @ np.diag(scale**2) @ R.T
    x, y, z = mean
    J = np.array([[fx / z, 0, -fx * x / z**2], [0, fy / z, -fy * y / z**2]])
    S2 = J @ Sigma @ J.T + 0.3 * np.eye(2)
    u0, v0 = fx * x / z + cx, fy * y / z + cy
    Si = np.linalg.inv(S2)

    t = lambda a: torch.tensor(np.asarray(a), dtype=dtype)  # noqa: E731
    K = t([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    out = rasterize(t(mean[None]), t(quat[None] * 2.0), t(scale[None]), t([opacity]), t(feat[None]),
                    torch.eye(4, dtype=dtype), K, W, H, min_transmittance=0.0)
    # closed form at every pixel centre (u, v) = (j + 0.5, i + 0.5)
    jj, ii = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    dvec = np.stack([jj - u0, ii - v0], axis=-1)
    a = np.minimum(0.99, opacity * np.exp(-0.5 * np.einsum("hwi,ij,hwj->hw", dvec, Si, dvec)))
    a = np.where(a >= ALPHA_MIN, a, 0.0)
    assert 60 < (a > 0).sum() < W * H / 2  # a real footprint, cut off inside the image
    np.testing.assert_allclose(out.alpha.double().numpy(), a, atol=tol, rtol=0)
    np.testing.assert_allclose(out.features.double().numpy(), a[..., None] * feat, atol=2 * tol, rtol=0)
    np.testing.assert_allclose(out.depth.double().numpy(), a * z, atol=3 * tol, rtol=0)
    np.testing.assert_allclose(out.means2d.detach().double().numpy(), [[u0, v0]], rtol=1e-6)
    assert out.radii.tolist() == [math.ceil(math.sqrt(2 * math.log(255 * opacity) * max(S2[0, 0], S2[1, 1])))]


# ------------------------------------------------------------------------------------------------
# against the dense reference


@pytest.fixture(scope="module")
def random_case():
    scene = _random_scene(300, seed=0)
    # three big, nearly opaque Gaussians: a few pixels near their centres hit the 0.99 clamp
    scene["scales"][:3] = torch.tensor([0.5, 0.4, 0.3])
    scene["opacities"][:3] = 0.9995
    vm, K = _camera()
    return scene, vm, K, _upstream(scene["features"].shape[1])


def test_images_and_gradients_match_reference(random_case):
    scene, vm, K, up = random_case
    fast, gf = _render_and_grad(rasterize, scene, vm, K, up, min_transmittance=0.0)
    ref, gr = _render_and_grad(rasterize_reference, scene, vm, K, up, min_transmittance=0.0)
    assert fast.num_pairs > 5000 and float(ref.alpha.detach().max()) > 0.99  # a scene with real overlap
    assert fast.num_pairs == ref.num_pairs
    for a, b in zip(_outputs(fast), _outputs(ref)):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)
    torch.testing.assert_close(fast.radii, ref.radii)
    torch.testing.assert_close(fast.means2d, ref.means2d, atol=1e-4, rtol=1e-6)
    for k in PARAMS:
        assert _rel_err(gf[k], gr[k]) <= 1e-4, (k, _rel_err(gf[k], gr[k]))
        scale = float(gr[k].abs().max())
        torch.testing.assert_close(gf[k], gr[k], rtol=1e-4, atol=1e-5 * scale, msg=k)


def test_large_image_int32_pixel_keys():
    # > 32767 pixels: the pixel sort key is int32 instead of int16
    w, h = 192, 176
    scene = _random_scene(150, seed=2, log_scale=-2.5)
    vm, _ = _camera()
    K = torch.tensor([[180.0, 0.0, 90.0], [0.0, 175.0, 95.0], [0.0, 0.0, 1.0]])
    assert rast._pixel_key_dtype(w * h) == torch.int32
    fast = rasterize(**scene, viewmat=vm, K=K, width=w, height=h, min_transmittance=0.0)
    ref = rasterize_reference(**scene, viewmat=vm, K=K, width=w, height=h, min_transmittance=0.0)
    assert fast.num_pairs == ref.num_pairs > 10000
    for a, b in zip(_outputs(fast, True), _outputs(ref, True)):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)


def test_median_depth_matches_reference(random_case):
    scene, vm, K, _ = random_case
    for mt in (0.0, 1e-4):
        fast = rasterize(**scene, viewmat=vm, K=K, width=W, height=H, min_transmittance=mt)
        ref = rasterize_reference(**scene, viewmat=vm, K=K, width=W, height=H, min_transmittance=0.0)
        covered = ref.median_depth > 0
        assert 0.2 < float(covered.float().mean()) < 1.0  # both cases present
        torch.testing.assert_close(fast.median_depth, ref.median_depth, atol=1e-6, rtol=0)
    # and it is the z of a Gaussian: its gradient reaches the means
    means = scene["means"].clone().requires_grad_(True)
    out = rasterize(**{**scene, "means": means}, viewmat=vm, K=K, width=W, height=H)
    (g,) = torch.autograd.grad(out.median_depth.sum(), means)
    assert torch.isfinite(g).all() and g.abs().sum() > 0


@pytest.mark.parametrize("compact", [True, False], ids=["compact", "zero-alpha"])
def test_early_termination(compact, monkeypatch):
    # Both ways of dropping the pairs behind T < 1e-4: removing them, or zeroing their alpha.
    monkeypatch.setattr(rast, "ET_COMPACT_FRACTION", 0.0 if compact else 1.0)
    # Dense, opaque: many pixels go below T = 1e-4.
    scene = _random_scene(800, seed=3, log_scale=-2.5, opacity=(0.7, 0.99))
    vm, K = _camera()
    up = _upstream(scene["features"].shape[1], seed=11)
    fast_et, g_et = _render_and_grad(rasterize, scene, vm, K, up, min_transmittance=1e-4)
    fast_all, _ = _render_and_grad(rasterize, scene, vm, K, up, min_transmittance=0.0)
    ref_all, g_all = _render_and_grad(rasterize_reference, scene, vm, K, up, min_transmittance=0.0)
    ref_et, g_ref_et = _render_and_grad(rasterize_reference, scene, vm, K, up, min_transmittance=1e-4)
    assert ref_et.num_pairs < 0.8 * ref_all.num_pairs  # early termination really drops pairs here
    assert (fast_et.num_pairs, fast_all.num_pairs) == (ref_et.num_pairs, ref_all.num_pairs)
    # the pair list itself was compacted, or kept whole with the dropped pairs' alpha at 0
    lists = []
    build = rast._build_pairs
    monkeypatch.setattr(rast, "_build_pairs", lambda *a: lists.append(build(*a)) or lists[-1])
    for mt in (1e-4, 0.0):
        rasterize(**scene, viewmat=vm, K=K, width=W, height=H, min_transmittance=mt)
    n_et, n_all = (p.pid.numel() for p in lists)
    assert (n_et < 0.8 * n_all) if compact else (n_et == n_all)
    for a, b in zip(_outputs(fast_et), _outputs(ref_all)):  # close to the full image
        torch.testing.assert_close(a, b, atol=1e-3, rtol=0)
    for a, b in zip(_outputs(fast_et), _outputs(ref_et)):  # equal to the same rule done densely
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)
    for k in PARAMS:
        assert _rel_err(g_et[k], g_ref_et[k]) <= 1e-4, k
        assert _rel_err(g_et[k], g_all[k]) <= 1e-2, k


def test_gradients_finite_and_nonzero(random_case):
    scene, vm, K, up = random_case
    out, grads = _render_and_grad(rasterize, scene, vm, K, up)
    for k, g in grads.items():
        assert torch.isfinite(g).all(), k
        assert (g.abs().sum(-1) > 0 if g.ndim > 1 else g.abs() > 0).float().mean() > 0.5, k
    # means2d.grad: the view-space positional gradient for densification
    leaves = {k: v.clone().requires_grad_(True) for k, v in scene.items()}
    out = rasterize(**leaves, viewmat=vm, K=K, width=W, height=H)
    out.features.sum().backward()
    assert out.means2d.grad is not None and out.means2d.grad.shape == (300, 2)
    seen = out.radii > 0
    assert (out.means2d.grad[~seen] == 0).all() and (out.means2d.grad[seen].abs().sum(-1) > 0).any()


def test_culled_gaussians_contribute_nothing(random_case):
    scene, vm, K, up = random_case
    base, g_base = _render_and_grad(rasterize, scene, vm, K, up)
    # Extra Gaussians: behind the camera, between camera and near plane, far off-screen (left,
    # right, above, below), and too transparent.
    R, t = vm[:3, :3], vm[:3, 3]
    cam_pts = torch.tensor([[0.0, 0.0, -1.0], [0.1, 0.1, -0.2], [0.0, 0.0, 0.005], [-5.0, 0.0, 2.0],
                            [5.0, 0.3, 2.0], [0.0, -5.0, 2.0], [0.0, 5.0, 2.0], [0.0, 0.0, 2.0]])
    world = (cam_pts - t) @ R  # R^T (p - t)
    m = len(cam_pts)
    extra = {"means": world, "quats": torch.tensor([[1.0, 0, 0, 0]]).repeat(m, 1),
             "scales": torch.full((m, 3), 0.05), "opacities": torch.tensor([0.9] * 7 + [0.003]),
             "features": torch.ones(m, scene["features"].shape[1])}
    both = {k: torch.cat([scene[k], extra[k]]) for k in scene}
    out, g = _render_and_grad(rasterize, both, vm, K, up)
    for a, b in zip(_outputs(out, True), _outputs(base, True)):
        torch.testing.assert_close(a, b, atol=0, rtol=0)
    assert (out.radii[-m:] == 0).all()
    for k in PARAMS:
        assert torch.isfinite(g[k]).all()
        assert (g[k][-m:] == 0).all(), k
        torch.testing.assert_close(g[k][:-m], g_base[k], atol=1e-6, rtol=1e-5)
    # the same Gaussians in front of the camera and on screen do show up (the test can fail)
    vis = {**extra, "means": (torch.tensor([[0.0, 0.0, 2.0]]).repeat(m, 1) - t) @ R,
           "opacities": torch.full((m,), 0.9)}
    out = rasterize(**vis, viewmat=vm, K=K, width=W, height=H)
    assert float(out.alpha.max()) > 0.5 and (out.radii > 0).all()


def test_nothing_visible(random_case):
    scene, vm, K, up = random_case
    behind = {**scene, "means": scene["means"] * torch.tensor([1.0, 1.0, -1.0])}  # all behind the camera
    out, g = _render_and_grad(rasterize, behind, vm, K, up)
    assert out.num_pairs == 0 and (out.radii == 0).all()
    for o in _outputs(out, True):
        assert o.shape[:2] == (H, W) and (o == 0).all()
    for k in PARAMS:
        assert (g[k] == 0).all(), k


def test_gradcheck_float64():
    scene = _random_scene(4, seed=5, dtype=torch.float64, log_scale=-2.0, d=2)
    scene["means"][:, 2] = torch.tensor([2.0, 2.3, 2.6, 2.9], dtype=torch.float64)
    vm, K = _camera(torch.float64)
    K = K * torch.tensor([[0.25], [0.25], [1.0]], dtype=torch.float64)  # a 10 x 8 image
    leaves = [scene[k].clone().requires_grad_(True) for k in PARAMS]

    def f(*xs):
        out = rasterize(*xs, viewmat=vm, K=K, width=10, height=8, min_transmittance=0.0)
        return out.features, out.depth, out.alpha, out.median_depth

    assert rasterize(*leaves, viewmat=vm, K=K, width=10, height=8).alpha.max() > 0.3
    assert torch.autograd.gradcheck(f, leaves, eps=1e-6, atol=1e-5, rtol=1e-4)


def test_bad_inputs_raise_helpful_errors(random_case):
    scene, vm, K, _ = random_case
    with pytest.raises(ValueError, match=r"quats must be \[300, 4\]"):
        rasterize(**{**scene, "quats": scene["quats"][:, :3]}, viewmat=vm, K=K, width=W, height=H)
    with pytest.raises(ValueError, match=r"features must be \[N, D\]"):
        rasterize(**{**scene, "features": scene["features"][:, 0]}, viewmat=vm, K=K, width=W, height=H)
    with pytest.raises(ValueError, match="viewmat must be one"):
        rasterize(**scene, viewmat=vm[None], K=K, width=W, height=H)
    with pytest.raises(ValueError, match="positive ints"):
        rasterize(**scene, viewmat=vm, K=K, width=40.0, height=H)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU (torch.cuda.is_available() is False)")
def test_cuda_matches_cpu(random_case):
    scene, vm, K, up = random_case
    cpu, g_cpu = _render_and_grad(rasterize, scene, vm, K, up)
    dev = torch.device("cuda")
    cuda, g_cuda = _render_and_grad(rasterize, {k: v.to(dev) for k, v in scene.items()}, vm.to(dev), K.to(dev),
                                    [u.to(dev) for u in up])
    for a, b in zip(_outputs(cuda, True), _outputs(cpu, True)):
        torch.testing.assert_close(a.cpu(), b, atol=1e-5, rtol=0)
    for k in PARAMS:
        assert _rel_err(g_cuda[k].cpu(), g_cpu[k]) <= 1e-4, k
