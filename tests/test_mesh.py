"""Part meshes (recon/mesh.py): the shell around observed points, depth upsampling, and the fusion of
captured depth from both states through a known part motion."""

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from recon.mesh import _thin, part_voxel, shell_mesh, upsample_depth
from twin.camera import Camera


def _wall_points(thickness: float, n: int = 40000, seed: int = 0) -> np.ndarray:
    """Both faces of a 0.3 x 0.2 m wall ``thickness`` thick (what views from both sides see)."""
    rng = np.random.default_rng(seed)
    p = rng.uniform([0, 0, 0], [0.3, 0.2, 0], size=(n, 3))
    p[n // 2:, 2] = thickness
    return p


def test_shell_keeps_a_thin_wall_seen_from_both_sides():
    # A TSDF with a truncation wider than the wall averages both sides away; the shell must not.
    pts = _wall_points(0.008)
    mesh = shell_mesh(pts, np.full((len(pts), 3), 0.5), voxel=0.004, radius=0.006)
    assert mesh is not None and mesh.is_watertight
    surf = trimesh.sample.sample_surface(mesh, 20000, seed=0)[0]
    d_pts, _ = cKDTree(surf).query(pts)
    assert np.percentile(d_pts, 99) < 0.006 + 0.004  # every observed point is covered, one voxel of slack
    d_surf, _ = cKDTree(pts).query(surf)
    assert d_surf.max() < 0.006 + 0.004 * 1.8  # and the mesh stays at the shell offset, nothing extra
    assert np.median(d_surf) > 0.003  # a shell around the points, not the points themselves


def test_a_large_part_gets_a_coarser_grid_but_never_coarser_than_the_shell_radius():
    voxel, radius = 0.004, 0.006
    assert part_voxel(50_000, voxel, 100_000, radius) == voxel  # within the budget: the configured grid
    assert part_voxel(150_000, voxel, 100_000, radius) == voxel * np.sqrt(1.5)  # so many cells as the budget
    assert part_voxel(1_500_000, voxel, 100_000, radius) == radius  # a fridge's base: capped at the radius
    assert part_voxel(1_500_000, voxel, 0, radius) == voxel  # no budget
    # At the cap the shell of a thin wall is still closed and on the surface, and much smaller.
    pts = _wall_points(0.008, n=200_000)
    cols = np.full((len(pts), 3), 0.5)
    fine = shell_mesh(*_thin(pts, cols, voxel / 2), voxel=voxel, radius=radius)
    v = part_voxel(len(_thin(pts, cols, voxel / 2)[0]), voxel, 2_000, radius)
    assert v == radius
    coarse = shell_mesh(*_thin(pts, cols, v / 2), voxel=v, radius=radius)
    assert coarse is not None and coarse.is_watertight and len(coarse.faces) < 0.6 * len(fine.faces)
    surf = trimesh.sample.sample_surface(coarse, 20000, seed=0)[0]
    assert np.percentile(cKDTree(surf).query(pts)[0], 99) < radius + v
    assert cKDTree(pts).query(surf)[0].max() < radius + 1.8 * v


def test_shell_drops_small_fragments_and_handles_empty_input():
    pts = np.concatenate([_wall_points(0.01), np.random.default_rng(1).uniform(0.5, 0.51, (200, 3))])
    mesh = shell_mesh(pts, np.zeros((len(pts), 3)), voxel=0.004, radius=0.006, min_component=0.1)
    assert mesh.bounds[1].max() < 0.33  # the 1 cm speck 0.5 m away is gone
    assert shell_mesh(np.zeros((3, 3)), np.zeros((3, 3)), 0.004, 0.006) is None


def test_upsampled_depth_stays_on_the_surface_and_never_bridges_an_edge():
    K = np.array([[60.0, 0, 32], [0, 60.0, 32], [0, 0, 1]])
    w2c = np.eye(4)
    r, c = np.mgrid[0:64, 0:64]
    depth = (1.0 + 0.004 * c).astype(np.float32)  # a plane receding to the right...
    depth[:, 40:] += 0.3  # ...with a 30 cm step (a drawer front in front of the cabinet)
    depth[:5] = 0  # and no measurement in the top rows
    color = np.zeros((64, 64, 3), np.float32)
    labels = np.where(depth > 0, 0, -1)
    d4, l4, _, K4 = upsample_depth(depth, labels, color, K, 4, max_jump=0.1)
    assert d4.shape == (256, 256) and l4.shape == (256, 256)
    P, pix = Camera(K4, w2c, 256, 256).backproject(d4)
    P0, _ = Camera(K, w2c, 64, 64).backproject(depth)
    assert len(P) > 13 * len(P0)
    z = P[:, 2]
    assert not ((z > 1.17) & (z < 1.45)).any()  # nothing in the 30 cm gap between the two surfaces
    # Every fine pixel with depth lies on the surface itself (depth linear in the column), edges
    # included: an edge pixel is left empty, not filled with its coarse neighbour's depth.
    col = np.clip((pix[:, 1] + 0.5) / 4 - 0.5, 0, 63)  # the image's border columns are held, not extrapolated
    far = np.rint(col) >= 40
    want = 1.0 + 0.004 * col + 0.3 * far
    assert np.abs(z - want).max() < 1e-5


def test_edge_pixels_leave_no_facets_off_a_slanted_wall():
    """Regression (fridge 3p seed 813, docs/appearance.md): upsampled depth filled at part and
    silhouette edges with the nearest coarse pixel's depth put facets up to 5 mm off slanted walls,
    and the visual surface built around them rendered 2-3 mm in front of the captured one. Points
    from a steep wall seen in a small image, edges and all, stay on the wall."""
    from recon.mesh import _thin, observed_surface

    K = np.array([[40.0, 0, 16], [0, 40.0, 16], [0, 0, 1]])
    r, c = np.mgrid[0:32, 0:32]
    slope = 3.0  # the wall recedes 3 mm per mm across the image: 72 degrees off the image plane
    # Depth of the plane z = 1 + slope * x at each pixel's ray (x = (c + 0.5 - cx) / f * z).
    u = (c + 0.5 - 16) / 40.0
    depth = (1.0 / (1.0 - slope * u)).astype(np.float32)
    depth[(c < 6) | (c > 26) | (r < 6) | (r > 26)] = 0  # a 21 x 21-pixel wall, edges all round
    labels = np.where(depth > 0, 0, -1)
    pts = []
    for d, lb, _, Km in ((depth, labels, None, K), upsample_depth(depth, labels, np.zeros((32, 32, 3)), K, 4, 0.1)):
        P, _ = Camera(Km, np.eye(4), lb.shape[1], lb.shape[0]).backproject(d, lb >= 0)
        pts.append(P)
    P = np.concatenate(pts)
    off = np.abs(P[:, 2] - 1.0 - slope * P[:, 0]) / np.sqrt(1 + slope ** 2)  # distance to the plane
    assert off.max() < 1e-3, off.max()  # bilinear depth on a steep plane: second order; a facet: 3 cm
    P, _ = _thin(P, np.zeros_like(P), 0.002)
    vis = observed_surface(shell_mesh(P, np.zeros_like(P), 0.004, 0.006), 0.006)
    inside = np.abs(vis.vertices[:, 1]) < 0.5 * np.abs(P[:, 1]).max()
    dv = np.abs(vis.vertices[inside, 2] - 1.0 - slope * vis.vertices[inside, 0]) / np.sqrt(1 + slope ** 2)
    assert np.median(dv) < 5e-4, np.median(dv)


def test_capture_meshes_bring_the_other_state_through_the_part_motion():
    """Two 'views' of a slab: one in the canonical state, one of the other state after a known motion.
    Fused through the model's motion, both land on the same canonical surface."""
    from recon.data import TrainView
    from recon.gaussians import ArticulatedGaussians
    from recon.mesh import part_points

    K = np.array([[80.0, 0, 32], [0, 80.0, 32], [0, 0, 1]])
    shift = np.array([0.0, 0.0, 0.2])  # the part moves 20 cm away from the camera in the other state
    views = {}
    for state, z in (("start", 1.0), ("end", 1.2)):
        depth = np.zeros((64, 64), np.float32)
        depth[16:48, 16:48] = z
        labels = np.where(depth > 0, 1, -1)
        views[state] = [TrainView(state=state, index=0, rgb=torch.zeros(64, 64, 3), mask=torch.as_tensor(depth > 0),
                                  depth=torch.as_tensor(depth), labels=torch.as_tensor(labels),
                                  viewmat=torch.eye(4), K=torch.as_tensor(K, dtype=torch.float32), camera=None)]  # the mesher never reads it
    model = ArticulatedGaussians(torch.zeros(10, 3), torch.full((10, 3), 0.5), torch.zeros(10, 2),
                                 torch.full((10, 3), 0.01), 0.5, static=0,
                                 motion_R=np.stack([np.eye(3)] * 2), motion_T=np.stack([np.zeros(3), shift]))
    (p0, _), (p1, _) = part_points(model, views, "start", "capture", upsample=2)
    assert len(p0) == 0 and len(p1) > 0
    assert np.allclose(p1[:, 2], 1.0, atol=1e-5)  # the other state's slab, moved back onto the canonical one


def test_label_support_drops_pixels_whose_part_has_no_gaussian_there():
    # Part 0's Gaussians cover the left half of a plane 1 m ahead, part 1's the right half. The view's
    # labels give a block of the right half to part 0 (a per-view segmenter's mistake): those pixels
    # must leave part 0's surface; every correctly labelled pixel stays, boundary pixels included.
    from recon.data import TrainView
    from recon.gaussians import ArticulatedGaussians
    from recon.mesh import LabelSupport

    g = np.stack(np.meshgrid(np.linspace(-0.4, 0.4, 81), np.linspace(-0.4, 0.4, 81)), -1).reshape(-1, 2)
    # a hole in part 1's cover (a drawer's inside that few Gaussians reached): pixels there are
    # contradicted by no part and keep their label
    g = g[~((g[:, 0] > 0.1) & (g[:, 0] < 0.25) & (g[:, 1] > -0.3) & (g[:, 1] < -0.15))]
    means = np.c_[g, np.ones(len(g))]
    part = (g[:, 0] > 0).astype(int)
    logits = np.where(part[:, None] == np.arange(2)[None], 5.0, -5.0)
    model = ArticulatedGaussians(torch.as_tensor(means, dtype=torch.float32), torch.full((len(g), 3), 0.5),
                                 torch.as_tensor(logits, dtype=torch.float32), torch.full((len(g), 3), 0.005), 0.5,
                                 static=0, motion_R=np.stack([np.eye(3)] * 2), motion_T=np.zeros((2, 3)))
    K = np.array([[80.0, 0, 32], [0, 80.0, 32], [0, 0, 1]])
    cam = Camera(K, np.eye(4), 64, 64)
    depth = np.ones((64, 64), np.float32)
    labels = np.where(np.arange(64)[None, :] + 0.5 > 32, 1, 0).repeat(64, 0)
    labels[20:30, 45:55] = 0  # wrong: right half, 14-28 cm from part 0's nearest Gaussian
    view = TrainView(state="start", index=0, rgb=torch.zeros(64, 64, 3), mask=torch.ones(64, 64, dtype=torch.bool),
                     depth=torch.as_tensor(depth), labels=torch.as_tensor(labels), viewmat=torch.eye(4),
                     K=torch.as_tensor(K, dtype=torch.float32), camera=cam)
    out = LabelSupport(model, radius=0.015).filter(view, depth, labels, moved=False)
    assert (out[20:30, 45:55] == -1).all()
    keep = np.ones((64, 64), bool)
    keep[20:30, 45:55] = False
    assert (out[keep] == labels[keep]).all()
    assert (out[11:18, 43:50] == 1).all()  # inside the hole: no Gaussian of any part within 1.5 cm


def test_shell_carries_the_points_colours_onto_its_vertices():
    """The twin must look like the object: a shell around a two-coloured plate gets each half's colour (the
    voxel grid keeps colour in 0-255; colours in [0, 1] written as they are came back black)."""
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.1, 0.1, (5000, 3))
    pts[:, 2] = 0.0
    red, blue = np.array([0.9, 0.2, 0.1]), np.array([0.1, 0.3, 0.8])
    cols = np.where(pts[:, :1] < 0, red, blue)
    m = shell_mesh(pts, cols, 0.005, 0.006)
    vc = np.asarray(m.visual.vertex_colors)[:, :3] / 255.0
    left, right = m.vertices[:, 0] < -0.02, m.vertices[:, 0] > 0.02
    np.testing.assert_allclose(vc[left].mean(0), red, atol=0.01)
    np.testing.assert_allclose(vc[right].mean(0), blue, atol=0.01)


def test_flat_collapse_thins_a_shell_within_its_tolerance_and_keeps_it_closed_and_coloured():
    """The decimation's pre-pass (twin.meshes.collapse_flat): a shell's flat walls lose most of their grid
    triangles, the surface moves less than the tolerance, the mesh stays closed and each half keeps its
    colour; a mesh that is not a closed manifold (an open sheet) comes back as it was."""
    from twin.meshes import collapse_flat, simplify

    pts = _wall_points(0.008, n=60_000)
    red, blue = np.array([0.9, 0.2, 0.1]), np.array([0.1, 0.3, 0.8])
    cols = np.where(pts[:, :1] < 0.15, red, blue)
    shell = shell_mesh(pts, cols, voxel=0.004, radius=0.006)
    tol = 0.0005
    thin = collapse_flat(shell, tol)
    assert thin.is_watertight and len(thin.faces) < 0.5 * len(shell.faces)
    surf = trimesh.sample.sample_surface(thin, 20000, seed=0)[0]
    assert np.abs(trimesh.proximity.signed_distance(shell, surf)).max() < tol + 1e-4
    vc = np.asarray(thin.visual.vertex_colors)[:, :3] / 255.0
    left, right = thin.vertices[:, 0] < 0.13, thin.vertices[:, 0] > 0.17
    np.testing.assert_allclose(vc[left].mean(0), red, atol=0.02)
    np.testing.assert_allclose(vc[right].mean(0), blue, atol=0.02)
    # simplify() uses it only with a tolerance, and still ends at no more than max_faces
    small = simplify(shell, len(shell.faces) // 4, flat_tolerance=tol)
    assert small.is_watertight and len(small.faces) <= len(shell.faces) // 4
    sheet = trimesh.creation.box().slice_plane([0, 0, 0], [0, 0, 1])  # open: manifold3d refuses it
    assert len(collapse_flat(sheet, tol).faces) == len(sheet.faces)
