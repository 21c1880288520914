"""Mirror motions: a symmetric part's true motion against its half-turned copies (recon/motion_init.py)."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from recon.correspondence import Matches
from recon.motion_init import TieBreak, pick_motion, half_turns, hinge_reach
from twin.geometry import geodesic_angle


def _turn(deg: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0, 0, np.radians(deg)]).as_matrix()
    return T


def _box_surface(rng, lo, hi, n: int = 20000) -> np.ndarray:
    """(n,3) points on the surface of the box ``lo``-``hi`` (m): faces sampled by area."""
    import trimesh

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    box = trimesh.creation.box(extents=hi - lo)
    box.apply_translation((lo + hi) / 2)
    return np.asarray(trimesh.sample.sample_surface(box, n, seed=int(rng.integers(1 << 30)))[0])


def _slab_scene(rng):
    """A door slab hinged on the z axis (x in [0, 0.4]), a side board of the body just behind the hinge,
    the slab's true 30-degree turn and its mirror (half a turn about the slab's own centre line first)."""
    slab = _box_surface(rng, [0, -0.01, 0], [0.4, 0.01, 0.6])
    body = _box_surface(rng, [-0.03, 0.02, 0], [-0.01, 0.4, 0.6])
    turn = _turn(30.0)
    flip = np.eye(4)
    flip[:3, :3] = Rotation.from_rotvec([0, 0, np.pi]).as_matrix()
    flip[:3, 3] = [0.4, 0.0, 0.0]
    dst = slab @ turn[:3, :3].T + turn[:3, 3]
    return slab, body, turn, turn @ flip, dst


def _angle(T):
    return np.degrees(geodesic_angle(T[:3, :3], np.eye(3)))


def test_half_turns_map_a_box_onto_itself():
    rng = np.random.default_rng(0)
    box = rng.uniform([-0.3, -0.01, -0.5], [0.3, 0.01, 0.5], (3000, 3))
    flips = half_turns(box)
    assert len(flips) == 3
    for F in flips:
        assert _angle(F) == pytest.approx(180.0, abs=1e-6)
        moved = box @ F[:3, :3].T + F[:3, 3]
        assert np.allclose(moved.min(0), box.min(0), atol=0.01) and np.allclose(moved.max(0), box.max(0), atol=0.01)


def test_the_mirror_turn_of_a_one_colour_slab_loses_to_the_hinge_that_touches_the_body():
    """No matches, shading that favours the mirror: only where the hinge line sits can tell."""
    rng = np.random.default_rng(1)
    slab, body, turn, mirror, dst = _slab_scene(rng)
    front = slab[:, 1] > 0
    colours = {"a": np.where(front[:, None], 0.8, 0.3) * np.ones((1, 3)),
               "b": np.where(front[:, None], 0.3, 0.8) * np.ones((1, 3))}  # the faces' shading swapped
    tied = [(mirror, 1.0, 0.004), (turn, 1.0, 0.004)]
    assert hinge_reach(turn, slab, body, 10.0) < 0.1  # 2.2 cm off, the slab swings 40 cm about it
    assert hinge_reach(mirror, slab, body, 10.0) > 0.5  # through the slab's middle, 20 cm off
    T, _, _ = pick_motion(tied, slab, dst, colours, "a", "b", 0.01, TieBreak(), None, body)
    assert np.allclose(T, turn)
    # Without the body's points the colours decide, and they pick the mirror: attachment is what decided.
    T, _, _ = pick_motion(tied, slab, dst, colours, "a", "b", 0.01, TieBreak(), None, None)
    assert np.allclose(T, mirror)


def test_the_lifted_matches_decide_a_mirror_tie_before_anything_else():
    rng = np.random.default_rng(2)
    slab, body, turn, mirror, dst = _slab_scene(rng)
    idx = rng.choice(len(slab), 5, replace=False)
    good = Matches(slab[idx], dst[idx], np.ones(5, int), np.ones(5, int))
    tied = [(mirror, 1.0, 0.004), (turn, 1.0, 0.004)]
    # A body placed along the mirror's line (a case where attachment alone would choose wrong).
    _, p_m = mirror[:3, :3], None
    from recon.motion_init import hinge_axis

    p, u = hinge_axis(mirror[:3, :3], mirror[:3, 3])
    decoy = p + np.linspace(-0.7, 0.7, 400)[:, None] * u + [0.0, 0.03, 0.0]
    T, _, _ = pick_motion(tied, slab, dst, None, "a", "b", 0.01, TieBreak(), good, decoy)
    assert np.allclose(T, turn)
    # Few matches either way (fewer than the margin apart) do not decide.
    weak = good.subset(np.arange(5) < 2)
    T, _, _ = pick_motion(tied, slab, dst, None, "a", "b", 0.01, TieBreak(), weak, decoy)
    assert np.allclose(T, mirror)


def test_a_far_better_geometric_fit_wins_whatever_the_evidence_says():
    rng = np.random.default_rng(3)
    slab, body, turn, mirror, dst = _slab_scene(rng)
    T, _, _ = pick_motion([(mirror, 1.0, 0.004), (turn, 0.6, 0.004)], slab, dst, None, "a", "b", 0.01, TieBreak(), None, body)
    assert np.allclose(T, mirror)  # beyond the evidence band
    T, _, _ = pick_motion([(mirror, 1.0, 0.004), (turn, 0.9, 0.004)], slab, dst, None, "a", "b", 0.01, TieBreak(), None, body)
    assert np.allclose(T, turn)  # within it, the hinge by the body wins


def test_a_learned_mirror_motion_is_replaced_after_training():
    """recon/refine.py's check: training cannot leave a mirror it started in; the check after it can."""
    from recon.refine import _mirror_check

    rng = np.random.default_rng(4)
    slab, body, turn, mirror, dst = _slab_scene(rng)
    T, note = _mirror_check(slab, dst, mirror, body, None, 1.0, 0.005, TieBreak())
    assert _angle(T) == pytest.approx(30.0, abs=0.5) and "mirror" in note
    T, note = _mirror_check(slab, dst, turn, body, None, 1.0, 0.005, TieBreak())
    assert np.allclose(T, turn) and note == ""


@pytest.fixture(scope="module")
def oblique_one_colour_capture(tmp_path_factory):
    from twin.app.cli import main
    from twin.synth.oblique import write_oblique_door

    root = tmp_path_factory.mktemp("oblique")
    urdf = write_oblique_door(root / "model", tilt_deg=9.0, one_colour=True)
    assert main(["synth", "--urdf", str(urdf), "--seed", "4", "--out", str(root / "cap"), "--resolution", "128",
                 "--views", "32", "--test-views", "2"]) == 0
    return root / "cap"


def test_oblique_one_colour_door_seed_4_gets_its_true_turn_not_the_mirror(oblique_one_colour_capture):
    """A 9-degree-tilted hinge, body and door one colour, states 75 and 36 degrees open: the ICP
    multi-start found the true 39-degree turn and the mirror 141-degree turn with the same fitness
    (1.000 / 0.9998), and the shading of the flat colour lined up better under the mirror."""
    import torch

    from recon.config import ReconConfig
    from recon.pipeline import _extent, initial_motions, labels_from_capture, training_views
    from twin.capture import load_capture

    cap = load_capture(oblique_one_colour_capture)
    gt = json.loads((oblique_one_colour_capture / "gt" / "twin" / "twin.json").read_text())
    true_turn = np.degrees(abs(gt["joints"][0]["states"]["start"] - gt["joints"][0]["states"]["end"]))
    cfg = ReconConfig()
    labels = labels_from_capture(cap)
    views = training_views(cap, labels, cfg.max_resolution, torch.device("cpu"))
    extent, _ = _extent(views)
    motions, static, _, _ = initial_motions(views, labels, cfg, "start", "end", extent, np.random.default_rng(0), [])
    door = 1 - static
    assert motions[door].angle_deg == pytest.approx(true_turn, abs=0.5)


def test_matches_overrule_a_mirror_that_fits_a_little_more_of_the_part():
    """suitcase 2p seed 114 (held-out pool): the handle's mirror fitted 99.8 % of its points, the true
    turn 97.6 % (the views saw the handle's two ends unequally), 0 matches against 61."""
    rng = np.random.default_rng(5)
    slab, body, turn, mirror, dst = _slab_scene(rng)
    idx = rng.choice(len(slab), 8, replace=False)
    good = Matches(slab[idx], dst[idx], np.ones(8, int), np.ones(8, int))
    T, _, _ = pick_motion([(mirror, 0.998, 0.0032), (turn, 0.976, 0.0027)], slab, dst, None, "a", "b", 0.01, TieBreak(), good)
    assert np.allclose(T, turn)
    # A mirror that fits the geometry far better (beyond the evidence band) is not overruled.
    T, _, _ = pick_motion([(mirror, 0.998, 0.0032), (turn, 0.6, 0.0027)], slab, dst, None, "a", "b", 0.01, TieBreak(), good)
    assert np.allclose(T, mirror)


def test_a_path_through_space_the_capture_never_saw_empty_loses():
    """Free space: a camera sees a wall 1 m ahead. A part that turns about its own centre line stays
    in front of the wall all the way; one that turns half a turn about a line near the wall passes
    behind it, where the capture never saw empty space."""
    from types import SimpleNamespace

    import torch

    from recon.motion_init import FreeSpace, unseen_path
    from twin.camera import Camera

    K = np.array([[100.0, 0, 64], [0, 100.0, 64], [0, 0, 1]])
    view = SimpleNamespace(camera=Camera(K=K, c2w=np.eye(4), width=128, height=128),
                           depth=torch.ones(128, 128), mask=torch.ones(128, 128, dtype=torch.bool))
    space = FreeSpace([view], margin=0.02)
    rng = np.random.default_rng(6)
    part = np.c_[rng.uniform(-0.1, 0.1, 2000), rng.uniform(-0.1, 0.1, 2000), np.full(2000, 0.5)]

    def turn(axis, angle, through):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(np.asarray(axis, float) * angle).as_matrix()
        T[:3, 3] = np.asarray(through) - T[:3, :3] @ through
        return T

    stays = turn([0, 1, 0], np.radians(40), [0, 0, 0.5])
    flip = turn([1, 0, 0], np.pi * 0.999, [0, 0, 0.9])
    assert unseen_path(stays, part, space, 5) < 0.01
    assert unseen_path(flip, part, space, 5) > 0.3
    dst = part @ stays[:3, :3].T + stays[:3, 3]
    # The flip fits the geometry better (not a tie); free space still decides (no matches, no others).
    T, _, _ = pick_motion([(flip, 1.0, 0.003), (stays, 0.9, 0.003)], part, dst, None, "a", "b", 0.01, TieBreak(),
                          None, None, 0.01, space)
    assert np.allclose(T, stays)
    T, _, _ = pick_motion([(flip, 1.0, 0.003), (stays, 0.9, 0.003)], part, dst, None, "a", "b", 0.01, TieBreak())
    assert np.allclose(T, flip)
    # A slide is not held to free space (a drawer runs into its cabinet's hidden cavity).
    slide = np.eye(4)
    slide[2, 3] = 0.6
    assert unseen_path(slide, part, space, 5) > 0.15  # its last steps lie behind the wall
    T, _, _ = pick_motion([(flip, 1.0, 0.003), (slide, 1.0, 0.003)], part, part + [0, 0, 0.6], None, "a", "b", 0.01,
                          TieBreak(), None, None, 0.01, space)
    assert np.allclose(T, slide)


def test_a_loose_fit_of_more_points_does_not_beat_a_tight_fit_of_most():
    """storage 7p seed 320 (held-out pool B, development run): a door's true 28.6-degree turn fitted
    85.9 % of its points at 4.6 mm RMSE, its mirror 90.1 % at 8.1 mm (ICP gate 15 mm); ranked by
    fitness first, the mirror won. The truncated least-squares cost ranks the tight fit first."""
    from recon.motion_init import fit_cost

    rng = np.random.default_rng(7)
    slab, body, turn, mirror, dst = _slab_scene(rng)
    assert fit_cost(0.859, 0.0046, 0.015) < fit_cost(0.901, 0.0081, 0.015)
    T, _, _ = pick_motion([(mirror, 0.901, 0.0081), (turn, 0.859, 0.0046)], slab, dst, None, "a", "b", 0.015)
    assert np.allclose(T, turn)
    assert fit_cost(1.0, 0.0, 0.01) == 0.0 and fit_cost(0.0, 0.0, 0.01) == 1.0 and fit_cost(0.5, 1.0, 0.01) == 1.0


def test_icp_on_a_knobs_face_never_ends_worse_than_it_starts():
    """A knob's flat face seen from the front: a few dozen points whose plane fixes only three of the
    six motion directions. Open3D's point-to-plane steps run off it (to fitness 0, 0.1-1.2 m away) even
    from the exact motion; the registration then keeps its start."""
    from recon.motion_init import IcpClouds
    from twin.geometry import rotation_about_axis

    rng = np.random.default_rng(0)

    def disk(n: int) -> np.ndarray:  # a 45 mm face with 2 mm depth noise (m)
        r, t = 0.0225 * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(0, 2 * np.pi, n)
        return np.column_stack([r * np.cos(t), rng.normal(0, 0.002, n), r * np.sin(t)])

    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotation_about_axis([0, 0, 1], 0.44), [0.17, 0.12, 0.0]
    clouds = IcpClouds(disk(120), disk(120) @ T[:3, :3].T + T[:3, 3], 0.0057)
    start_fit, _ = clouds.fitness(T, 0.0114)
    moved, fit, rmse = clouds.icp(T, 0.0114)
    assert start_fit == 1.0 and fit == start_fit and rmse < 0.005
    assert np.linalg.norm(moved[:3, 3] - T[:3, 3]) < 1e-3
