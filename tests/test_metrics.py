"""recon.metrics and recon.evaluate against hand-computed cases, and end to end on a synthetic capture."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh

from recon.evaluate import evaluate, format_table, load_trans_info, match_parts, rigid_groups
from recon.metrics import (
    axis_angle_error,
    axis_position_error,
    chamfer_distance,
    chamfer_points,
    filter_small_components,
    joint_from_motion,
    line_distance,
    part_motion_error,
    rotation_error_deg,
    sample_surface,
    translation_error,
)
from twin.geometry import joint_motion, make_transform, rotation_about_axis
from twin.model import Joint, Part, Twin

S2 = math.sqrt(2.0)


def unit_square(z: float = 0.0, duplicate_vertices: bool = False) -> trimesh.Trimesh:
    """The unit square [0,1]^2 at height z, two triangles (normal +z)."""
    v = np.array([[0, 0, z], [1, 0, z], [1, 1, z], [0, 1, z]], dtype=float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    if duplicate_vertices:  # each triangle with its own corners, as many PLY writers do
        v, f = v[f.reshape(-1)], np.arange(6).reshape(2, 3)
    return trimesh.Trimesh(v, f, process=False)


# ------------------------------------------------------------------------------------ axis angle
def test_axis_angle_hand_cases():
    assert axis_angle_error([1, 0, 0], [1 / S2, 1 / S2, 0]) == pytest.approx(45.0)
    assert axis_angle_error([0, 0, 1], [0, 0, -1]) == pytest.approx(0.0, abs=1e-6)  # d and -d: same axis
    assert axis_angle_error([1, 0, 0], [0, 3, 0]) == pytest.approx(90.0)  # lengths do not matter
    assert axis_angle_error([2, 0, 0], [-1, -1, 0]) == pytest.approx(45.0)  # 135 deg -> 45
    assert axis_angle_error([1, 0, 0], [math.cos(math.radians(30)), math.sin(math.radians(30)), 0]) == \
        pytest.approx(30.0)


# ------------------------------------------------------------------------------------ axis position
def test_parallel_lines_0p3_apart_report_3():
    assert line_distance([0, 0, 0], [0, 0, 1], [0.3, 0, 0], [0, 0, 1]) == pytest.approx(0.3)
    assert axis_position_error([0, 0, 0], [0, 0, 1], [0.3, 0, 0], [0, 0, 1]) == pytest.approx(3.0)
    # Opposite direction, origin elsewhere along the line, unnormalised: the same two lines.
    assert axis_position_error([0, 0, 5], [0, 0, -2], [0, 0.3, -1], [0, 0, 1]) == pytest.approx(3.0)


def test_skew_lines_by_hand():
    # x axis vs the line through (0, 0, 0.3) along (0, 1, 1)/sqrt2. Closest points: (0,0,0) and
    # (0, -0.15, 0.15) (minimise w^2 + (0.3 + w)^2 at w = -0.15): distance sqrt(0.045) = 0.3/sqrt2.
    d = 0.3 / S2
    assert line_distance([0, 0, 0], [1, 0, 0], [0, 0, 0.3], [0, 1, 1]) == pytest.approx(d)
    assert axis_position_error([0, 0, 0], [1, 0, 0], [0, 0, 0.3], [0, 1, 1]) == pytest.approx(10 * d)
    # Perpendicular lines at heights differing by 0.25, origins anywhere along them.
    assert line_distance([1, 2, 0], [1, 0, 0], [5, -3, 0.25], [0, 1, 0]) == pytest.approx(0.25)
    # Intersecting lines.
    assert line_distance([0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 1]) == pytest.approx(0.0, abs=1e-12)


# ------------------------------------------------------------------------------------ joint from motion
def test_revolute_joint_recovered_from_motion():
    d = np.array([1.0, 1.0, 1.0]) / math.sqrt(3)
    o = np.array([1.0, 0.0, 0.0])
    T = joint_motion("revolute", o, d, math.radians(30))
    axis, origin, angle = joint_from_motion(T[:3, :3], T[:3, 3], "revolute")
    np.testing.assert_allclose(axis, d, atol=1e-9)
    assert angle == pytest.approx(math.radians(30))
    # The point of the line closest to the origin: o - (o.d) d = (2/3, -1/3, -1/3).
    np.testing.assert_allclose(origin, [2 / 3, -1 / 3, -1 / 3], atol=1e-9)
    # A 4x4 works too, and the negative angle gives the opposite axis (the same joint).
    axis2, origin2, angle2 = joint_from_motion(joint_motion("revolute", o, d, -math.radians(30)), kind="rotate")
    np.testing.assert_allclose(axis2, -d, atol=1e-9)
    np.testing.assert_allclose(origin2, [2 / 3, -1 / 3, -1 / 3], atol=1e-9)
    assert angle2 == pytest.approx(math.radians(30))
    # The origin solves (I - R) o = t.
    R, t = T[:3, :3], T[:3, 3]
    np.testing.assert_allclose((np.eye(3) - R) @ origin, t, atol=1e-9)


def test_prismatic_joint_recovered_from_motion():
    axis, origin, dist = joint_from_motion(np.eye(3), [0.0, 0.3, 0.4], "prismatic")
    np.testing.assert_allclose(axis, [0, 0.6, 0.8])
    assert dist == pytest.approx(0.5)
    np.testing.assert_allclose(origin, 0.0)
    with pytest.raises(ValueError):
        joint_from_motion(np.eye(4), kind="revolute")
    with pytest.raises(ValueError):
        joint_from_motion(np.eye(4), kind="prismatic")


# ------------------------------------------------------------------------------------ part motion
@pytest.mark.parametrize("seed", range(5))
def test_part_motion_10_degrees_about_any_axis(seed):
    rng = np.random.default_rng(seed)
    R_g = rotation_about_axis(rng.normal(size=3), rng.uniform(0, math.pi))
    R_p = rotation_about_axis(rng.normal(size=3), math.radians(10)) @ R_g
    assert rotation_error_deg(R_p, R_g) == pytest.approx(10.0, abs=1e-6)
    T_p, T_g = make_transform(R_p, rng.normal(size=3)), make_transform(R_g, rng.normal(size=3))
    assert part_motion_error(T_p, T_g, "revolute") == pytest.approx(10.0, abs=1e-6)  # t ignored


def test_part_motion_prismatic():
    assert translation_error([0.1, 0, 0], [0.1, 0.03, 0.04]) == pytest.approx(0.05)
    T_p, T_g = make_transform(None, [0.1, 0, 0]), make_transform(None, [0.1, 0.03, 0.04])
    assert part_motion_error(T_p, T_g, "translate") == pytest.approx(0.05)
    assert part_motion_error(T_g, T_g, "prismatic") == 0.0


# ------------------------------------------------------------------------------------ Chamfer
def test_chamfer_points_by_hand():
    # P -> G: nearest of (0,0,0) is (1,0,0): 1. G -> P: (1 + 9) / 2 = 5. Sum 6.
    assert chamfer_points(np.zeros((1, 3)), np.array([[1.0, 0, 0], [3.0, 0, 0]])) == pytest.approx(6.0)


def test_sampling_is_uniform_seeded_and_on_the_surface():
    # Two triangles of areas 1 and 3 (a 1x2 and a 3x2 right triangle side by side).
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [10, 0, 0], [13, 0, 0], [10, 2, 0]], dtype=float)
    m = trimesh.Trimesh(v, [[0, 1, 2], [3, 4, 5]], process=False)
    p = sample_surface(m, 10000, seed=3)
    np.testing.assert_array_equal(p, sample_surface(m, 10000, seed=3))
    assert not np.array_equal(p, sample_surface(m, 10000, seed=4))
    np.testing.assert_allclose(p[:, 2], 0.0)
    second = p[:, 0] >= 10
    assert second.mean() == pytest.approx(0.75, abs=0.02)
    # Inside the triangles: x/1 + y/2 <= 1 for the first one.
    first = p[~second]
    assert np.all(first[:, 0] + first[:, 1] / 2 <= 1 + 1e-12) and np.all(first >= -1e-12)


def test_chamfer_of_a_mesh_with_itself_is_zero():
    sq = unit_square()
    assert chamfer_distance(sq, sq) == pytest.approx(0.0, abs=1e-12)
    # Independent samples of the same surface: only the sampling floor, 2 / (pi * 10^4) x 1000 ~ 0.064.
    a, b = sample_surface(sq, 10000, 0), sample_surface(sq, 10000, 1)
    assert 1000 * chamfer_points(a, b) < 0.1


def test_chamfer_unit_square_shifted_along_its_normal():
    # Every sample's nearest neighbour is its own copy 0.01 away: 2 * 0.01^2 * 1000 = 0.2.
    assert chamfer_distance(unit_square(0.0), unit_square(0.01)) == pytest.approx(0.2, rel=1e-6)
    # Duplicated PLY-style vertices do not change the surface.
    assert chamfer_distance(unit_square(0.0, True), unit_square(0.01)) == pytest.approx(0.2, rel=1e-6)


# ------------------------------------------------------------------------------------ component filter
def test_component_filter_drops_a_tiny_far_fragment():
    sq = unit_square(duplicate_vertices=True)  # not shattered by unmerged corners
    frag = trimesh.Trimesh([[5, 5, 5], [5.05, 5, 5], [5, 5.05, 5]], [[0, 1, 2]], process=False)
    half = trimesh.Trimesh([[0, 3, 0], [1, 3, 0], [0, 4, 0]], [[0, 1, 2]], process=False)  # 50% of the square
    noisy = trimesh.util.concatenate([sq, frag, half])
    clean = filter_small_components(noisy)
    assert len(clean.faces) == 3 and clean.vertices[:, 0].max() <= 1.0
    assert filter_small_components(sq).faces.shape == (2, 3)
    target = trimesh.util.concatenate([sq, half])
    # The fragment 5 m away costs a lot before filtering and nothing after.
    assert chamfer_distance(noisy, target) > 10 * chamfer_distance(clean, target)
    assert chamfer_distance(clean, target) < 0.2


# ------------------------------------------------------------------------------------ matching
@pytest.mark.parametrize("shape", [(3, 5), (5, 3), (6, 6), (4, 4)])
def test_permutations_and_hungarian_agree(shape):
    rng = np.random.default_rng(sum(shape))
    cost = rng.uniform(size=shape)
    exhaustive = match_parts(cost)
    hungarian = match_parts(cost, max_permutation=0)
    assert len(exhaustive) == min(shape)
    total = lambda pairs: sum(cost[r, c] for r, c in pairs)  # noqa: E731
    assert total(exhaustive) == pytest.approx(total(hungarian))
    assert len({r for r, _ in exhaustive}) == len({c for _, c in exhaustive}) == min(shape)


def test_trans_info_single_dict(tmp_path):
    e = {"axis": {"o": [0, 0, 0], "d": [0, 0, 2]}, "type": "rotate", "rotate": {"l": 10, "r": 40},
         "translate": {"l": 0, "r": 0}}
    (tmp_path / "trans.json").write_text(json.dumps({"trans_info": e}))
    info = load_trans_info(tmp_path / "trans.json")
    assert len(info) == 1 and info[0]["type"] == "revolute"
    assert info[0]["amount"] == pytest.approx(math.radians(30))
    np.testing.assert_allclose(info[0]["d"], [0, 0, 1])
    np.testing.assert_allclose(info[0]["motion"][:3, :3], rotation_about_axis([0, 0, 1], math.radians(30)))


def test_rigid_groups_follow_fixed_joints():
    box = trimesh.creation.box()
    parts = [Part(n, f"meshes/{n}.ply", trimesh=box.copy()) for n in ("base", "door", "knob", "plate")]
    z = np.zeros(3)
    joints = [Joint("j_door", "revolute", "base", "door", z, np.array([0, 0, 1.0]), 0, 1),
              Joint("j_knob", "fixed", "door", "knob", z, np.array([0, 0, 1.0])),
              Joint("j_plate", "fixed", "base", "plate", z, np.array([0, 0, 1.0]))]
    groups = rigid_groups(Twin("t", parts, joints))
    assert groups == {"base": ["base", "plate"], "door": ["door", "knob"]}


# ------------------------------------------------------------------------------------ end to end
@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    from twin.synth.objects import make_object
    from twin.synth.synthesize import SynthOptions, synthesize

    out = tmp_path_factory.mktemp("metrics") / "storage4"
    synthesize(make_object("storage", 4, 0), out, SynthOptions(views=4, test_views=0, resolution=32))
    return out


def gt_twin(capture) -> Twin:
    return Twin.load(capture / "gt" / "twin")


def by_name(result) -> dict:
    return {e["pred_part"]: e for e in result["joints"]}


def test_ground_truth_against_itself_is_perfect(capture):
    tw = gt_twin(capture)
    r = evaluate(tw, capture)
    json.dumps(r, allow_nan=False)  # plain JSON
    assert [e["pred_part"] for e in r["joints"]] == [j.child for j in tw.movable_joints]
    for e in r["joints"]:
        assert e["type_correct"] is True
        for key in ("axis_ang", "axis_pos", "part_motion", "cd_m"):
            assert e[key] == pytest.approx(0.0, abs=1e-6), key
    for key in ("axis_ang", "axis_pos", "part_motion", "cd_s", "cd_m", "cd_w"):
        assert r["mean"][key] == pytest.approx(0.0, abs=1e-6), key
    assert r["types_correct"] is True
    assert r["part_count"] == {"pred": 4, "gt": 4, "correct": True}
    assert r["missing_gt_parts"] == [] and r["extra_pred_parts"] == []
    # The peers' gt/ folder works as well as the capture folder.
    assert evaluate(tw, capture / "gt", n_samples=2000)["mean"]["cd_m"] == pytest.approx(0.0, abs=1e-6)
    table = format_table(r)
    assert "door_1" in table and "mean" in table and "CD-w" in table


def test_perturbed_twin_reports_the_perturbations(capture):
    tw = gt_twin(capture)
    door, drawer = tw.joint("joint_door_1"), tw.joint("joint_drawer_0")
    assert door.type == "revolute" and drawer.type == "prismatic"
    # Drawer: axis rotated 5 degrees about z.
    drawer.axis = rotation_about_axis([0, 0, 1], math.radians(5)) @ drawer.axis
    # Door: origin moved 2 cm perpendicular to the axis, end state moved by 0.1 rad.
    perp = np.cross(door.axis, [1.0, 0, 0])
    door.origin = door.origin + 0.02 * perp / np.linalg.norm(perp)
    door.states["end"] += 0.1
    r = by_name(evaluate(tw, capture))
    assert r["drawer_0"]["axis_ang"] == pytest.approx(5.0, abs=1e-6)
    assert r["drawer_0"]["axis_pos"] == 0.0
    q = abs(drawer.states["end"] - drawer.states["start"])
    assert r["drawer_0"]["part_motion"] == pytest.approx(2 * q * math.sin(math.radians(2.5)), rel=1e-6)
    assert r["door_1"]["axis_ang"] == pytest.approx(0.0, abs=1e-6)
    assert r["door_1"]["axis_pos"] == pytest.approx(0.2, abs=1e-6)
    assert r["door_1"]["part_motion"] == pytest.approx(math.degrees(0.1), abs=1e-6)  # 5.73 deg
    assert r["door_1"]["cd_m"] > 0.01
    assert r["drawer_2"]["axis_ang"] == pytest.approx(0.0, abs=1e-6)
    assert r["drawer_2"]["cd_m"] == pytest.approx(0.0, abs=1e-6)


def test_revolute_axis_tilted_5_degrees(capture):
    tw = gt_twin(capture)
    door = tw.joint("joint_door_1")
    tilt = np.cross(door.axis, [1.0, 0, 0])
    door.axis = rotation_about_axis(tilt, math.radians(5)) @ door.axis  # still through door.origin
    e = by_name(evaluate(tw, capture, n_samples=3000))["door_1"]
    assert e["axis_ang"] == pytest.approx(5.0, abs=1e-6)
    assert e["axis_pos"] == pytest.approx(0.0, abs=1e-6)  # the lines cross at the origin


def test_parts_listed_in_another_order_still_match(capture):
    tw = gt_twin(capture)
    tw.parts = [tw.parts[i] for i in (2, 0, 3, 1)]
    tw.joints = tw.joints[::-1]
    r = evaluate(tw, capture)
    assert [e["pred_part"] for e in r["joints"]] == ["drawer_0", "door_1", "drawer_2"]
    for key in ("axis_ang", "axis_pos", "part_motion", "cd_s", "cd_m"):
        assert r["mean"][key] == pytest.approx(0.0, abs=1e-6), key
    # The whole object is sampled in another face order: only the 10^4-sample floor remains.
    assert r["mean"]["cd_w"] < 1.0
    assert r["types_correct"] is True


def test_missing_parts_are_reported(capture):
    tw = gt_twin(capture)
    tw.joints = [j for j in tw.joints if j.child != "drawer_2"]
    tw.parts = [p for p in tw.parts if p.name != "drawer_2"]
    r = evaluate(tw, capture, n_samples=3000)
    json.dumps(r, allow_nan=False)
    assert r["missing_gt_parts"] == [2] and r["extra_pred_parts"] == []
    e2 = r["joints"][2]
    assert e2["gt_index"] == 2 and e2["pred_part"] is None and e2["type_correct"] is None
    assert all(e2[k] is None for k in ("axis_ang", "axis_pos", "part_motion", "cd_m"))
    assert [e["pred_part"] for e in r["joints"][:2]] == ["drawer_0", "door_1"]
    assert r["mean"]["cd_m"] == pytest.approx(0.0, abs=1e-6)  # over the matched joints
    assert r["part_count"] == {"pred": 3, "gt": 4, "correct": False}
    assert r["types_correct"] is False  # a true joint went unmatched
    assert "missing" in format_table(r)


def test_extra_parts_are_reported(capture):
    # Equal counts always match everything (as the peers do); one part more than the truth is left over.
    tw = gt_twin(capture)
    extra = trimesh.creation.box([0.05, 0.05, 0.05])
    extra.apply_translation([2.0, 2.0, 2.0])
    tw.parts.insert(1, Part("knob_x", "meshes/knob_x.ply", trimesh=extra))
    tw.joints.insert(0, Joint("joint_knob_x", "revolute", "base", "knob_x", np.array([2.0, 2.0, 2.0]),
                              np.array([1.0, 0, 0]), 0.0, 1.0, {"start": 0.2, "end": 0.5}))
    tw.validate()
    r = evaluate(tw, capture, n_samples=3000)
    assert r["extra_pred_parts"] == ["knob_x"] and r["missing_gt_parts"] == []
    assert [e["pred_part"] for e in r["joints"]] == ["drawer_0", "door_1", "drawer_2"]
    assert r["mean"]["cd_m"] == pytest.approx(0.0, abs=1e-6)
    assert r["part_count"] == {"pred": 5, "gt": 4, "correct": False}
    assert r["types_correct"] is True
    assert r["mean"]["cd_w"] > 0.1  # the extra geometry still counts in the whole object


def test_wrong_joint_type_is_reported(capture):
    tw = gt_twin(capture)
    door = tw.joint("joint_door_1")
    door.type = "prismatic"  # 2 prismatic + 1 revolute in truth: one type must disagree
    door.states = {"start": 0.0, "end": 0.1}
    r = evaluate(tw, capture, n_samples=3000)
    json.dumps(r, allow_nan=False)
    assert r["types_correct"] is False
    wrong = [e for e in r["joints"] if e["type_correct"] is False]
    assert len(wrong) == 1 and wrong[0]["gt_type"] == "revolute" and wrong[0]["pred_type"] == "prismatic"
    assert wrong[0]["axis_pos"] is None  # a translation has no axis line
    # The prismatic prediction does not rotate: the whole true rotation is the part motion error.
    gt_angle = math.degrees(abs(load_trans_info(capture / "gt" / "trans.json")[1]["amount"]))
    assert wrong[0]["part_motion"] == pytest.approx(gt_angle, abs=1e-6)
    assert sum(e["type_correct"] is True for e in r["joints"]) == 2


def test_component_filter_in_evaluation(capture):
    tw = gt_twin(capture)
    door = tw.part("door_1")
    frag = trimesh.creation.box([0.01, 0.01, 0.01])
    frag.apply_translation([3.0, 0, 0])
    door.trimesh = trimesh.util.concatenate([tw.mesh(door), frag])
    filtered = by_name(evaluate(tw, capture, n_samples=3000))["door_1"]["cd_m"]
    raw = by_name(evaluate(tw, capture, n_samples=3000, filter_components=False))["door_1"]["cd_m"]
    assert filtered == pytest.approx(0.0, abs=1e-6) and raw > 1.0


def test_many_parts_go_through_the_hungarian_algorithm(tmp_path):
    from twin.synth.objects import make_object
    from twin.synth.synthesize import SynthOptions, synthesize

    out = synthesize(make_object("storage", 9, 2), tmp_path / "storage9", SynthOptions(views=1, test_views=0,
                                                                                        resolution=16))
    tw = Twin.load(out / "gt" / "twin")
    truth = [j.child for j in tw.movable_joints]
    assert len(truth) == 8  # more than the 6 that are matched by trying permutations
    order = np.random.default_rng(0).permutation(len(tw.joints))
    tw.joints = [tw.joints[i] for i in order]
    tw.parts = tw.parts[::-1]
    r = evaluate(tw, out, n_samples=2000)
    assert [e["pred_part"] for e in r["joints"]] == truth
    assert r["types_correct"] is True
    assert r["mean"]["cd_m"] == pytest.approx(0.0, abs=1e-6)
    assert r["mean"]["axis_ang"] == pytest.approx(0.0, abs=1e-6)


@pytest.fixture(scope="module")
def cabinet(tmp_path_factory):
    """A `twin synth` capture (1 view) of a PartNet-style cabinet: body, door, a knob on the door on its
    own continuous joint, drawer."""
    from twin.synth.objects import urdf_object
    from twin.synth.partnet_style import write_cabinet
    from twin.synth.synthesize import SynthOptions, synthesize

    tmp = tmp_path_factory.mktemp("cabinet")
    model = write_cabinet(tmp / "model", size=(0.8, 0.45, 1.0), seed=7)
    return synthesize(urdf_object(model.urdf, seed=5), tmp / "cap", SynthOptions(views=1, test_views=0, resolution=16,
                                                                               seed=5))


def test_a_nested_joint_is_scored_on_its_own_motion(cabinet):
    """The knob's joint is the knob's turn on the door: a door hinge 0.1 rad off moves the knob with
    it, but the knob's own joint is exact."""
    tw = Twin.load(cabinet / "gt" / "twin")
    assert tw.joint("joint_knob").parent == "link_door"
    tw.joint("joint_door").states["end"] += 0.1
    r = by_name(evaluate(tw, cabinet, n_samples=2000))
    assert r["link_door"]["part_motion"] == pytest.approx(math.degrees(0.1), abs=1e-6)
    for key in ("axis_ang", "axis_pos", "part_motion"):
        assert r["link_knob"][key] == pytest.approx(0.0, abs=1e-6), key
    assert r["link_knob"]["cd_m"] > 0.01  # the knob's surfaces did move with the door


def test_a_small_part_thrown_far_keeps_its_own_match(cabinet):
    """The cabinet's knob given a nonsense motion (its end copy 2.5 m off, past the door) is still
    matched to the true knob, and the door to the true door: a part is identified by the state its
    shape fits best. Scoring both states' mean let the far knob, nearer the large door's surface than
    its own, take the door's match (Axis Ang 79 deg on a door that was exact)."""
    from recon.metrics import screw_from_motion
    from twin.geometry import invert

    gt = Twin.load(cabinet / "gt" / "twin")
    poses = {s: gt.part_poses(gt.state_config(s)) for s in ("start", "end")}

    def centre(name: str, state: str) -> np.ndarray:
        m = gt.mesh(name).copy()
        m.apply_transform(poses[state][name])
        return m.centroid

    parts, joints = [], []  # the truth as a flat twin in its start state, every joint on the body
    for p in gt.parts:
        m = gt.mesh(p).copy()
        m.apply_transform(poses["start"][p.name])
        parts.append(Part(p.name, f"meshes/{p.name}.ply", trimesh=m))
    for j in gt.movable_joints:
        d, o, angle, along = screw_from_motion(poses["end"][j.child] @ invert(poses["start"][j.child]))
        if j.child == "link_knob":  # half a turn about a line 1.25 m from the knob, towards the door's end copy
            k, door = centre("link_knob", "start"), centre("link_door", "end")
            d, o, angle = np.array([0.0, 0.0, 1.0]), k + 1.25 * (door - k) / np.linalg.norm(door - k), math.pi
        joints.append(Joint(f"joint_{j.child}", j.type, gt.root.name, j.child, o, d, -3.0, 3.0,
                            {"start": 0.0, "end": angle if j.type == "revolute" else along}))
    pred = Twin("pred", parts, joints, canonical_state="start")
    r = by_name(evaluate(pred, cabinet, n_samples=2000))
    assert r["link_door"]["axis_ang"] == pytest.approx(0.0, abs=1e-6)
    assert r["link_drawer"]["axis_ang"] == pytest.approx(0.0, abs=1e-6)
    assert r["link_knob"]["axis_ang"] > 10.0
