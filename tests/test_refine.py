"""The final motion refinement's registration of a part between the states (recon/refine.py)."""

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from recon.data import TrainView
from recon.metrics import axis_angle_error, joint_from_motion
from recon.motion_init import IcpClouds
from recon.refine import covisible, hinge_motion, midpoint, register_part
from twin.camera import Camera
from twin.geometry import geodesic_angle, screw_from_motion


def _view(depth: np.ndarray, labels: np.ndarray) -> TrainView:
    """A 64x64 view from the origin along +z (OpenCV), 80 px focal length."""
    K = np.array([[80.0, 0, 32], [0, 80.0, 32], [0, 0, 1]])
    h, w = depth.shape
    return TrainView(state="end", index=0, rgb=torch.zeros(h, w, 3), mask=torch.as_tensor(depth > 0),
                     depth=torch.as_tensor(depth, dtype=torch.float32), labels=torch.as_tensor(labels),
                     viewmat=torch.eye(4), K=torch.as_tensor(K, dtype=torch.float32), camera=Camera(K, np.eye(4), w, h))


def _turn(deg: float, axis=(0, 0, 1)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians(deg) * np.asarray(axis, float)).as_matrix()
    return T


def _moved(P: np.ndarray, T: np.ndarray) -> np.ndarray:
    return P @ T[:3, :3].T + T[:3, 3]


def test_covisible_keeps_only_what_a_view_of_the_other_state_saw_of_the_part():
    # a wall 1 m ahead: its left half is part 1, its right half part 2, a hole in the left half
    depth = np.ones((64, 64), np.float32)
    depth[40:50, 10:20] = 0.0
    labels = np.where(np.arange(64)[None, :] < 32, 1, 2).repeat(64, 0)
    view = _view(depth, labels)
    pts = np.array([[-0.1, 0.0, 1.0],    # on part 1's surface: seen
                    [-0.1, 0.0, 1.1],    # behind it, hidden
                    [0.1, 0.0, 1.0],     # on the wall, but where part 2 is
                    [2.0, 0.0, 1.0],     # outside the image
                    [0.0, 0.0, -1.0],    # behind the camera
                    [-0.2, 0.14, 1.0],   # in the hole: nothing measured there
                    [-0.1, 0.0, 0.9]])   # seen only once moved 10 cm on
    seen = covisible(pts, np.eye(4), [view], [labels], 1, tol=0.02)
    assert seen.tolist() == [True, False, False, False, False, False, False]
    on = np.eye(4)
    on[2, 3] = 0.1
    assert covisible(pts[6:], on, [view], [labels], 1, tol=0.02).tolist() == [True]
    # a second view that does see the hidden point makes it covisible
    behind = _view(np.full((64, 64), 1.1, np.float32), np.ones((64, 64), int))
    assert covisible(pts[1:2], np.eye(4), [view, behind], [labels, np.ones((64, 64), int)], 1, tol=0.02).tolist() == [True]


def _slab(rng, n: int = 6000):
    """A 40 x 3 x 60 cm door slab hinged on the z axis: its front face (y = 0), its free edge and top."""
    front = rng.uniform([0, 0, 0], [0.4, 0, 0.6], (n, 3))
    edge = rng.uniform([0.4, -0.03, 0], [0.4, 0, 0.6], (n // 10, 3))
    top = rng.uniform([0, -0.03, 0.6], [0.4, 0, 0.6], (n // 15, 3))
    back = rng.uniform([0, -0.03, 0], [0.4, -0.03, 0.6], (n // 2, 3))
    return front, edge, top, back


def _turned_slab(noise: float, seed: int = 0):
    """The slab seen in two states 25 deg apart about the z axis, with ``noise`` (m) depth noise: the
    canonical state saw its front, free edge and top, the other state its front, free edge and back.
    (4,4) truth, (N,3) canonical points, (M,3) other-state points, and how many of each are front + edge."""
    rng = np.random.default_rng(seed)
    front, edge, top, back = _slab(rng)
    truth = _turn(25.0)
    src = np.vstack([front, edge, top])
    dst = _moved(np.vstack([front, edge, back]), truth)
    src, dst = src + rng.normal(0, noise, src.shape), dst + rng.normal(0, noise, dst.shape)
    return truth, src, dst, len(front) + len(edge)


def test_only_the_surface_both_states_saw_is_registered():
    """The canonical state saw the slab's front, free edge and top, the other state its front, free edge
    and back (the door turned 25 deg; 3 mm depth noise): each pass registers the points ``seen`` keeps
    and nothing else, and says so in its note."""
    truth, src, dst, n = _turned_slab(0.003)
    both_saw = (np.arange(len(src)) < n, np.arange(len(dst)) < n)
    start = truth @ _turn(1.0, (0, 1, 0)) @ _turn(0.5)
    start[:3, 3] += [0.005, 0.0, 0.005]
    kept, notes = register_part(src, dst, start, False, 0.01, lambda T, tol: both_saw, symmetric=False, hinge=False)
    alone, _ = register_part(src[:n], dst[:n], start, False, 0.01, None, symmetric=False, hinge=False)
    assert np.allclose(kept, alone, atol=1e-9)
    assert axis_angle_error(joint_from_motion(kept)[0], [0, 0, 1]) < 0.5
    assert len(notes) == 2 and all(f"{100 * n / len(src):.0f} / {100 * n / len(dst):.0f} % of the points covisible" in x
                                   for x in notes)
    # too few points kept: the pass registers the whole clouds instead
    few = (np.arange(len(src)) < 10, np.arange(len(dst)) < 10)
    whole, notes = register_part(src, dst, start, False, 0.01, lambda T, tol: few, symmetric=False, hinge=False,
                                 min_covisible=0.0)
    assert np.allclose(whole, register_part(src, dst, start, False, 0.01, None, symmetric=False, hinge=False)[0], atol=1e-9)
    assert not any("covisible" in x for x in notes)


def test_a_start_too_far_off_to_tell_what_is_covisible_registers_every_point_first():
    """A flap turned 40 deg about its own centre line, the start turned about a line 3 cm off: under
    it, 2 % of the points land on the other state's surface. Registering those alone leaves the axis
    centimetres off; every point registered first, the covisible passes then start close."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(9)
    front, edge, top, back = _slab(rng)
    src = np.vstack([front, edge, top, back]) - [0.2, 0.0, 0.3]  # centred on its own centre line (z)
    truth = _turn(40.0)
    dst = _moved(src, truth)
    start = np.eye(4)
    start[:3, :3] = truth[:3, :3]
    start[:3, 3] = [0.03, 0.0, 0.0] - truth[:3, :3] @ [0.03, 0.0, 0.0]  # about the line x = 3 cm

    def seen(T, tol):  # points within tol of the other cloud under T
        fwd = cKDTree(dst).query(_moved(src, T))[0] < tol
        back = cKDTree(src).query(_moved(dst, np.linalg.inv(T)))[0] < tol
        return fwd, back

    assert seen(start, 0.01)[0].mean() < 0.5

    def axis_pos(T):
        d, o, _, _ = screw_from_motion(T)
        return np.linalg.norm(np.cross(o, d)[:2]) if abs(d[2]) > 0.99 else np.inf  # the true axis is the z axis

    T, notes = register_part(src, dst, start, False, 0.005, seen, hinge=False)
    assert "all of them registered first" in notes[0]
    assert axis_pos(T) < 0.001 and axis_angle_error(screw_from_motion(T)[0], [0, 0, 1]) < 0.1
    stuck, _ = register_part(src, dst, start, False, 0.005, seen, hinge=False, min_covisible=0.0)
    assert axis_pos(stuck) > 0.005


def test_the_midpoint_of_two_motions_is_half_the_step_between_them_about_the_part():
    c = np.array([0.2, 0.0, 0.3])
    A = _turn(30.0)
    step = np.eye(4)
    step[:3, :3] = Rotation.from_rotvec([np.radians(2.0), 0, 0]).as_matrix()
    step[:3, 3] = c - step[:3, :3] @ c + [0.0, 0.0, 0.01]  # 2 deg about a line through c, 1 cm up
    half = np.eye(4)
    half[:3, :3] = Rotation.from_rotvec([np.radians(1.0), 0, 0]).as_matrix()
    half[:3, 3] = c - half[:3, :3] @ c + [0.0, 0.0, 0.005]
    M = midpoint(A, A @ step, c)
    assert np.allclose(M, A @ half, atol=1e-9)
    assert np.allclose(midpoint(A, A, c), A)
    assert np.isclose(geodesic_angle(M[:3, :3], A[:3, :3]), geodesic_angle(M[:3, :3], (A @ step)[:3, :3]))


def test_the_symmetric_registration_finds_the_motion_of_a_part_both_states_saw_whole():
    """Forwards and backwards averaged about the part's centre: on a box both states saw whole, the
    midpoint is the true motion (a wrong composition of the two would leave it between them and off)."""
    rng = np.random.default_rng(3)
    front, edge, top, back = _slab(rng)
    src = np.vstack([front, edge, top, back])
    truth = _turn(30.0)
    truth[:3, 3] = [0.02, -0.01, 0.0]
    dst = _moved(src, truth)
    start = truth @ _turn(1.5, (1, 0, 0)) @ _turn(1.0)
    T, notes = register_part(src, dst, start, False, 0.01, None, symmetric=True, hinge=False)
    assert len(notes) == 2
    assert np.degrees(geodesic_angle(T[:3, :3], truth[:3, :3])) < 0.05
    assert np.linalg.norm(_moved(src, T) - dst, axis=1).mean() < 0.001


def test_a_prismatic_part_keeps_its_rotation_and_finds_its_translation():
    rng = np.random.default_rng(5)
    front, edge, top, back = _slab(rng)
    src = np.vstack([front, edge, top, back])
    truth = np.eye(4)
    truth[:3, 3] = [0.0, -0.25, 0.0]
    start = truth.copy()
    start[:3, 3] += [0.004, 0.01, -0.003]
    T, _ = register_part(src, _moved(src, truth), start, True, 0.01, None)
    assert np.allclose(T[:3, :3], np.eye(3))
    assert np.linalg.norm(T[:3, 3] - truth[:3, 3]) < 0.001


def _disc(rng, n: int = 8000):
    """A round door: a disc of 25 cm radius in the plane y = 0 centred at (0.3, 0, 0.4), 3 cm thick
    (front face and rim), hinged on the vertical line x = 0.03, y = 0."""
    r = 0.25 * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    face = np.stack([0.3 + r * np.cos(a), np.zeros(n), 0.4 + r * np.sin(a)], 1)
    b = rng.uniform(0, 2 * np.pi, n // 4)
    rim = np.stack([0.3 + 0.25 * np.cos(b), rng.uniform(-0.03, 0, n // 4), 0.4 + 0.25 * np.sin(b)], 1)
    return np.vstack([face, rim])


def _about(deg: float, axis, point) -> np.ndarray:
    R = Rotation.from_rotvec(np.radians(deg) * np.asarray(axis, float)).as_matrix()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, np.asarray(point) - R @ np.asarray(point)
    return T


def test_a_round_doors_spin_about_its_centre_is_turned_back_onto_its_hinge():
    """Spun about its own centre, a round door's surface stays where it was, so depth cannot see the
    spin; but the motion is then a screw sliding along a tilted axis. The hinge's motion (no slide)
    at the same cost is the true one."""
    rng = np.random.default_rng(2)
    src = _disc(rng)
    truth = _about(50.0, (0, 0, 1), (0.03, 0, 0))
    dst = _moved(src, truth)
    spun = truth @ _about(2.0, (0, 1, 0), (0.3, 0, 0.4))  # 2 deg about the disc's own axis
    pair = IcpClouds(src, dst, 0.005)
    assert pair.fitness(spun, 0.01)[0] > 0.99  # the spun motion fits the depth as well
    assert axis_angle_error(joint_from_motion(spun)[0], [0, 0, 1]) > 2.0
    T, slide = hinge_motion(spun, pair, 0.01)
    assert slide > 0.005 and abs(screw_from_motion(T)[3]) < 1e-5
    assert axis_angle_error(joint_from_motion(T)[0], [0, 0, 1]) < 0.1
    assert np.degrees(geodesic_angle(T[:3, :3], truth[:3, :3])) < 0.1
    # a hinge's motion is left as it is
    same, none = hinge_motion(truth, pair, 0.01)
    assert np.allclose(same, truth, atol=1e-6) and none < 1e-6


def test_the_hinge_takes_a_slide_out_the_cheapest_way_the_depth_allows():
    """A slab whose registration found a screw (the turn and 4 mm up the hinge line): the slide can go
    by sliding back down (which its top and bottom faces resist) or by spinning the slab in its plane
    (which its top, bottom and free edge resist). What comes out has no slide and costs the
    registration no more than sliding back does; here that is mostly by spinning."""
    rng = np.random.default_rng(4)
    front, edge, top, back = _slab(rng)
    bottom = rng.uniform([0, -0.03, 0], [0.4, 0, 0], (len(top), 3))
    src = np.vstack([front, edge, top, back, bottom])
    screw = _turn(30.0)
    screw[2, 3] = 0.004
    pair = IcpClouds(src, _moved(src, screw), 0.005)
    _, idx = pair.tree.query(_moved(pair.points_a, screw))

    def cost(M):  # point-to-plane, each point with the one it is paired with under the registered motion
        return np.sum(np.sum(pair.normals_b[idx] * (_moved(pair.points_a, M) - pair.points_b[idx]), 1) ** 2)

    T, slide = hinge_motion(screw, pair, 0.01)
    assert abs(slide - 0.004) < 1e-6 and abs(screw_from_motion(T)[3]) < 1e-5
    down = screw.copy()
    down[2, 3] = 0.0
    assert cost(T) < 0.6 * cost(down)
    assert np.degrees(geodesic_angle(T[:3, :3], screw[:3, :3])) > 0.3


def test_dishwasher_s1378_the_fine_pass_is_repeated_until_the_hinge_line_settles():
    """A slab turned 25 deg (4 mm depth noise), the start's hinge line 12 mm off along the door's mean
    normal: the slide in the door's own plane that this is costs the depth little, and a pass
    registers only the points its start aligns, so one pass leaves the line most of the way off.
    Repeating the pass, its points chosen again each time, walks the line in (all-nuisance
    dishwasher 2p s1378: 10.0 mm after one pass, 1.9 mm repeated)."""
    from scipy.spatial import cKDTree

    truth, src, dst, _ = _turned_slab(0.004)
    normal = np.array([np.sin(np.radians(12.5)), -np.cos(np.radians(12.5)), 0.0])  # the front's, half way
    start = np.eye(4)
    start[:3, :3] = truth[:3, :3]
    start[:3, 3] = 0.012 * normal - truth[:3, :3] @ (0.012 * normal)

    def seen(T, tol):  # points within tol of the other cloud under T
        return (cKDTree(dst).query(_moved(src, T))[0] < tol,
                cKDTree(src).query(_moved(dst, np.linalg.inv(T)))[0] < tol)

    def off_mm(T):  # the line's distance from the true hinge (the z axis)
        d, o, _, _ = screw_from_motion(T)
        assert abs(d[2]) > 0.999
        return 1000 * np.linalg.norm((o - d * (o @ d))[:2])

    once, notes = register_part(src, dst, start, False, 0.006, seen, rounds=1)
    assert off_mm(once) > 7.0 and not any("repeated" in n for n in notes)
    repeated, notes = register_part(src, dst, start, False, 0.006, seen, rounds=8, settle=1e-4)
    assert off_mm(repeated) < 5.5
    assert any("the fine pass repeated" in n for n in notes)
    # a settle larger than any step ends the repeats after the first fine pass: one pass's answer
    assert np.allclose(register_part(src, dst, start, False, 0.006, seen, rounds=8, settle=1.0)[0], once, atol=1e-12)
