"""The static body's square frame and joint axes snapped onto it (recon/body_frame.py, recon/refine.py)."""

import numpy as np
from scipy.spatial.transform import Rotation

from recon.body_frame import AxisSnap, Face, body_frame, faces, nearest_direction
from recon.metrics import axis_angle_error
from recon.motion_init import IcpClouds
from recon.refine import register_part
from twin.geometry import screw_from_motion


def _box_faces(rng, lo, hi, per_m2: float, inward: bool = False) -> list[tuple[np.ndarray, np.ndarray]]:
    """Points on the six faces of the box between corners ``lo`` and ``hi``, ``per_m2`` per square
    metre, each face with the camera centres it was seen from (1 m off it, outside the box, or inside
    with ``inward``)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    out = []
    for axis in range(3):
        for side, sign in ((lo, -1.0), (hi, 1.0)):
            a, b = [i for i in range(3) if i != axis]
            n = int(per_m2 * (hi[a] - lo[a]) * (hi[b] - lo[b]))
            P = rng.uniform(lo, hi, (n, 3))
            P[:, axis] = side[axis]
            eyes = P.copy()
            eyes[:, axis] += -sign if inward else sign
            out.append((P, eyes))
    return out


def _hollow_body(rng, R: np.ndarray, noise: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """A 60 x 40 x 80 cm cabinet body with 2 cm walls, open at the front (y = 0), turned by ``R``:
    its outer faces but the front, its inner faces, the front edges of its walls, a trim 8 mm proud
    along the front of its top, with depth-like noise (``noise`` m) and 2 % flying pixels strewn in
    front of it; and the camera centres (N,3) each point was seen from. The trim lies within a
    face's search band and tilts a plain least-squares fit."""
    outer = _box_faces(rng, [0, 0, 0], [0.6, 0.4, 0.8], 20000)
    inner = _box_faces(rng, [0.02, 0.0, 0.02], [0.58, 0.38, 0.78], 20000, inward=True)
    keep = [outer[i] for i in (0, 1, 3, 4, 5)] + [inner[i] for i in (0, 1, 3, 4, 5)]
    rim = rng.uniform([0, 0, 0], [0.6, 0, 0.8], (4000, 3))
    rim = rim[(rim[:, 0] < 0.02) | (rim[:, 0] > 0.58) | (rim[:, 2] < 0.02) | (rim[:, 2] > 0.78)]
    trim = rng.uniform([0, 0, 0.808], [0.6, 0.04, 0.808], (1000, 3))
    flying = rng.uniform([0, -0.1, 0], [0.6, 0, 0.8], (len(rim) * 5, 3))
    keep += [(rim, rim - [0, 1, 0]), (trim, trim + [0, 0, 1]), (flying, flying - [0, 1, 0])]
    P = np.vstack([p for p, _ in keep])
    P[:-len(flying)] += rng.normal(0, noise, (len(P) - len(flying), 3))
    return P @ R.T, np.vstack([e for _, e in keep]) @ R.T


def test_the_frame_of_a_turned_hollow_cabinet_is_found_to_a_tenth_of_a_degree():
    rng = np.random.default_rng(3)
    R = Rotation.from_euler("zyx", [28.7, 3.0, -2.0], degrees=True).as_matrix()
    P, eyes = _hollow_body(rng, R)
    snap = AxisSnap()
    found = faces(P, eyes, 0.005, snap)
    frame = body_frame(found, snap)
    assert frame.shape == (3, 3)
    for k in range(3):  # each of the body's true axes has a frame direction within 0.1 deg
        _, off = nearest_direction(R[:, k], frame)
        assert off < 0.1
    # the same points give the same frame (RANSAC's stream is seeded)
    assert np.array_equal(frame, body_frame(faces(P, eyes, 0.005, snap), snap))


def test_a_thin_walls_two_faces_are_told_apart_by_the_side_they_were_seen_from():
    """A wall 6 mm thick: its outer face seen whole from outside, its inner face only its upper half
    (from above, over the rim). Both lie within the search band; fitted together, the plane tilts
    towards the inner face at the top. Each face is the points seen from one side."""
    rng = np.random.default_rng(5)
    outer = rng.uniform([0, 0, 0], [0.4, 0, 0.3], (12000, 3))
    inner = rng.uniform([0, 0.006, 0.15], [0.4, 0.006, 0.3], (6000, 3))
    P = np.vstack([outer, inner]) + rng.normal(0, 0.001, (18000, 3))
    eyes = np.vstack([outer - [0, 1, 0], inner + [0, 1, 0]])
    snap = AxisSnap()
    found = faces(P, eyes, 0.005, snap)
    assert len(found) == 2 and all(axis_angle_error(f.normal, [0, 1, 0]) < 0.1 for f in found)
    mixed = faces(P, P - [0, 1, 0], 0.005, snap)  # every point as if seen from outside
    assert axis_angle_error(mixed[0].normal, [0, 1, 0]) > 0.3


def test_a_body_with_one_round_flat_face_has_one_direction_and_no_points_none():
    rng = np.random.default_rng(4)
    r, a = 0.5 * np.sqrt(rng.uniform(0, 1, 20000)), rng.uniform(0, 2 * np.pi, 20000)
    disk = np.column_stack([r * np.cos(a), rng.normal(0, 0.001, len(r)), r * np.sin(a)])  # a round top, on edge
    snap = AxisSnap()
    frame = body_frame(faces(disk, disk - [0, 1, 0], 0.005, snap), snap)
    assert frame.shape == (1, 3) and axis_angle_error(frame[0], [0, 1, 0]) < 0.05
    assert body_frame(faces(np.zeros((0, 3)), np.zeros((0, 3)), 0.005, snap), snap).shape == (0, 3)


def test_a_window_frames_two_faces_give_the_other_directions_by_their_outlines():
    """A window's frame seen from the front and from behind: two flat faces, rectangular rings 12 cm
    apart, turned 0.3 deg in their plane. Their normal is one direction; the rings' outer edges,
    fitted, give the other two where both outlines agree. One face's outline alone is not taken."""
    rng = np.random.default_rng(5)

    def ring(y: float) -> np.ndarray:
        P = rng.uniform([-0.6, y, -0.5], [0.6, y, 0.5], (60000, 3))
        return P[(np.abs(P[:, 0]) > 0.54) | (np.abs(P[:, 2]) > 0.44)]  # 6 cm round the opening

    front, back = ring(0.0), ring(0.12)
    turn = Rotation.from_rotvec(np.radians(0.3) * np.array([0, 1.0, 0])).as_matrix()
    P = np.vstack([front, back]) @ turn.T
    P[:, [0, 2]] += rng.uniform(-0.005, 0.005, (len(P), 2))  # each point anywhere in its 1 cm pixel: ragged edges
    P += rng.normal(0, 0.001, P.shape)
    eyes = np.vstack([front - [0, 1, 0], back + [0, 1, 0]]) @ turn.T
    snap = AxisSnap()
    frame = body_frame(faces(P, eyes, 0.005, snap), snap)
    assert frame.shape == (3, 3)
    for truth in turn.T:  # the turned x, y and z
        assert min(axis_angle_error(f, truth) for f in frame) < 0.05
    alone = faces(P[:len(front)], eyes[:len(front)], 0.005, snap)
    assert len(alone) == 1 and alone[0].outline is not None and body_frame(alone, snap).shape == (1, 3)
    strict = AxisSnap(outline_fill=1.01)  # no hull fills more than its rectangle: no outline, one direction
    assert body_frame(faces(P, eyes, 0.005, strict), strict).shape == (1, 3)


def _slab(rng, n: int = 6000) -> np.ndarray:
    """A 40 x 3 x 60 cm slab hinged on the z axis: front, back, free edge, top and bottom."""
    front = rng.uniform([0, 0, 0], [0.4, 0, 0.6], (n, 3))
    back = rng.uniform([0, -0.03, 0], [0.4, -0.03, 0.6], (n // 2, 3))
    edge = rng.uniform([0.4, -0.03, 0], [0.4, 0, 0.6], (n // 10, 3))
    top = rng.uniform([0, -0.03, 0.6], [0.4, 0, 0.6], (n // 15, 3))
    bottom = rng.uniform([0, -0.03, 0], [0.4, 0, 0], (n // 15, 3))
    return np.vstack([front, back, edge, top, bottom])


def _turn(deg: float, axis, point=(0, 0, 0)) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians(deg) * axis).as_matrix()
    T[:3, 3] = np.asarray(point) - T[:3, :3] @ np.asarray(point)
    return T


def _moved(P: np.ndarray, T: np.ndarray) -> np.ndarray:
    return P @ T[:3, :3].T + T[:3, 3]


def _tilted(deg: float) -> np.ndarray:
    """The vertical tilted by ``deg`` towards +x."""
    return np.array([np.sin(np.radians(deg)), 0.0, np.cos(np.radians(deg))])


def test_a_door_registered_a_degree_off_its_bodys_edge_is_moved_onto_it_at_least_cost():
    """The depth says the slab turned about a line 1 deg off vertical. With the body's frame, the
    motion becomes a turn about a vertical line, chosen in the registration's cost: cheaper there
    than the same turn about the vertical through the measured axis's point."""
    rng = np.random.default_rng(6)
    src = _slab(rng)
    measured = _turn(40.0, _tilted(1.0), (0.0, 0.0, 0.3))
    dst = _moved(src, measured)
    frame = np.eye(3)
    T, notes = register_part(src, dst, measured, False, 0.01, None, frame=frame, snap_deg=2.0)
    d, o, angle, slide = screw_from_motion(T)
    assert axis_angle_error(d, [0, 0, 1]) < 1e-4 and abs(slide) < 1e-6
    assert "square direction 1.00 deg away" in notes[-1]
    pair = IcpClouds(src, dst, 0.005)
    _, idx = pair.tree.query(_moved(pair.points_a, measured))

    def cost(M):  # point-to-plane, each point with its partner under the measured motion
        return np.sum(np.sum(pair.normals_b[idx] * (_moved(pair.points_a, M) - pair.points_b[idx]), 1) ** 2)

    naive = _turn(np.degrees(angle), [0, 0, 1], screw_from_motion(measured)[1])
    assert cost(T) < 0.8 * cost(naive)
    # without a frame, or with the axis further off than snap_deg (an oblique hinge), it stays
    for kw in ({}, dict(frame=frame, snap_deg=0.5), dict(frame=np.zeros((0, 3)), snap_deg=2.0)):
        kept, _ = register_part(src, dst, measured, False, 0.01, None, **kw)
        assert axis_angle_error(screw_from_motion(kept)[0], _tilted(1.0)) < 0.01


def test_a_short_slide_a_degree_off_its_cabinets_side_is_moved_onto_it():
    rng = np.random.default_rng(7)
    src = _slab(rng)
    t = 0.06 * np.array([np.sin(np.radians(1.4)), -np.cos(np.radians(1.4)), 0.0])  # 6 cm, 1.4 deg off -y
    measured = np.eye(4)
    measured[:3, 3] = t
    dst = _moved(src, measured)
    frame = Rotation.from_euler("z", 0.0).as_matrix()
    T, notes = register_part(src, dst, measured, True, 0.01, None, frame=frame, snap_deg=2.0)
    assert np.allclose(T[:3, :3], np.eye(3), atol=1e-9)
    assert axis_angle_error(T[:3, 3], [0, -1, 0]) < 1e-4
    assert abs(np.linalg.norm(T[:3, 3]) - 0.06) < 0.001
    kept, _ = register_part(src, dst, measured, True, 0.01, None, frame=frame, snap_deg=1.0)
    assert axis_angle_error(kept[:3, 3], t) < 0.01


def test_the_side_of_a_cylinder_gives_no_face_but_its_flat_end_does():
    """Any tangent strip of a cylinder's side is nearly flat; taken as faces, they would make a frame
    in whatever direction the search began. They bow, so they are not faces: only the flat end is."""
    rng = np.random.default_rng(8)
    a, z = rng.uniform(0, 2 * np.pi, 30000), rng.uniform(0, 0.3, 30000)
    side = np.stack([0.15 * np.cos(a), 0.15 * np.sin(a), z], 1)
    r, b = 0.15 * np.sqrt(rng.uniform(0, 1, 8000)), rng.uniform(0, 2 * np.pi, 8000)
    end = np.stack([r * np.cos(b), r * np.sin(b), np.zeros(8000)], 1)
    P = np.vstack([side, end]) + rng.normal(0, 0.001, (38000, 3))
    eyes = np.vstack([side * [10, 10, 1], end - [0, 0, 1]])  # seen from outside
    snap = AxisSnap()
    found = faces(P, eyes, 0.003, snap)
    assert len(found) == 1 and axis_angle_error(found[0].normal, [0, 0, 1]) < 0.1
    assert body_frame(found, snap).shape == (1, 3)


def test_a_face_that_disagrees_with_the_frame_is_dropped_and_a_frame_it_alone_turned_is_not_kept():
    """A table seen from above: its top and shelf face up; one more face (the fronts of two legs,
    which RANSAC joined) stands 3 deg off square. Fitted with it, the frame's turn about the vertical
    would be that face's say alone; dropped, the frame is the vertical only. With a true side face
    too, the frame is the square one and the bad face leaves it."""
    up = Face(np.array([0.0, 0.0, 1.0]), 2e7, 16000)
    shelf = Face(_tilted(0.1), 4e6, 3400)
    legs = Face(Rotation.from_rotvec([np.radians(3.0), 0, 0]).apply([0.0, 1.0, 0.0]), 4e5, 1500)
    snap = AxisSnap()
    frame = body_frame([up, shelf, legs], snap)
    assert frame.shape == (1, 3) and axis_angle_error(frame[0], [0, 0, 1]) < 0.1
    side = Face(Rotation.from_rotvec([0, 0, np.radians(0.05)]).apply([1.0, 0.0, 0.0]), 3e6, 3000)
    frame = body_frame([up, shelf, legs, side], snap)
    assert frame.shape == (3, 3)
    assert nearest_direction(np.array([0, 1.0, 0]), frame)[1] < 0.1


def test_where_the_hinge_step_tilts_the_axis_past_the_snap_icps_own_axis_decides():
    """ICP ends on a screw about the vertical with 4 mm of slide; the hinge step takes the slide out
    by turning (the cheaper way here), tilting the axis 1.2 deg. With a snap of 1 deg, the frame
    direction is still the vertical ICP's own axis lies on, and the motion is moved onto it."""
    rng = np.random.default_rng(4)
    src = _slab(rng)
    screw = _turn(30.0, [0, 0, 1])
    screw[2, 3] = 0.004
    dst = _moved(src, screw)
    T, notes = register_part(src, dst, screw, False, 0.005, None, frame=np.eye(3), snap_deg=1.0)
    d, _, _, slide = screw_from_motion(T)
    assert any("onto a hinge" in x for x in notes) and "square direction 0.00 deg away" in notes[-1]
    assert axis_angle_error(d, [0, 0, 1]) < 1e-4 and abs(slide) < 1e-6
