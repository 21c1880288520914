"""Parts carried by a moving part (recon/carriers.py): a knob on a door hung below the door."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from recon.carriers import CarryRule, carried_parts, turn_about
from recon.metrics import axis_angle_error
from twin.geometry import joint_motion, rotation_about_axis

HINGE_O, HINGE_D = np.array([-0.25, -0.15, 0.0]), np.array([0.0, 0.0, 1.0])
KNOB_AXIS = np.array([0.0, -1.0, 0.0])  # the door's outward normal


def cabinet() -> list[trimesh.Trimesh]:
    """Body, a door on its front (y = -0.15), a round knob on the door, two equal drawers below."""
    body = trimesh.creation.box([0.5, 0.3, 0.6])
    body.apply_translation([0, 0, 0.3])
    door = trimesh.creation.box([0.5, 0.02, 0.3])
    door.apply_translation([0, -0.16, 0.45])
    knob = trimesh.creation.cylinder(radius=0.02, height=0.03, sections=24)
    knob.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], KNOB_AXIS))
    knob.apply_translation([0.18, -0.185, 0.45])
    drawers = []
    for z in (0.08, 0.22):
        d = trimesh.creation.box([0.5, 0.02, 0.12])
        d.apply_translation([0, -0.16, z])
        drawers.append(d)
    return [body, door, knob] + drawers


def motions(knob_spin: float, knob_extra: np.ndarray | None = None):
    """(5,3,3), (5,3): the body still, the door 0.6 rad about its hinge, the knob on the door turned
    by ``knob_spin`` about its own axis (then moved by ``knob_extra`` (4,4) if given), both drawers
    out 0.1 m."""
    door = joint_motion("revolute", HINGE_O, HINGE_D, 0.6)
    knob = door @ joint_motion("revolute", np.array([0.18, -0.185, 0.45]), KNOB_AXIS, knob_spin)
    if knob_extra is not None:
        knob = knob_extra @ knob
    slide = joint_motion("prismatic", np.zeros(3), np.array([0.0, -1.0, 0.0]), 0.1)
    Ms = [np.eye(4), door, knob, slide, slide]
    return np.array([M[:3, :3] for M in Ms]), np.array([M[:3, 3] for M in Ms])


def test_a_knob_on_a_door_is_carried_by_it_and_turns_about_the_doors_normal():
    R, T = motions(0.7)
    found = carried_parts(cabinet(), R, T, static=0)
    assert set(found) == {2}  # equal drawers side by side, both slid alike, are not a carrier and its load
    c = found[2]
    assert c.carrier == 1
    assert axis_angle_error(c.axis, KNOB_AXIS) < 0.05
    off = c.origin - np.array([0.18, -0.185, 0.45])
    assert np.linalg.norm(off - (off @ KNOB_AXIS) * KNOB_AXIS) < 1e-3  # on the knob's own axis
    assert c.value == pytest.approx(0.7 * np.sign(c.axis @ KNOB_AXIS), abs=1e-6)


def test_a_part_its_own_motion_takes_off_the_door_is_not_carried():
    away = np.eye(4)
    away[:3, 3] = [0.0, -0.2, 0.0]  # 20 cm further out than the door takes it: not a motion about itself
    R, T = motions(0.7, away)
    assert carried_parts(cabinet(), R, T, static=0) == {}


def test_a_knob_that_does_not_touch_the_door_is_not_carried():
    meshes = cabinet()
    meshes[2].apply_translation([0.0, -0.05, 0.0])  # 5 cm in front of the door
    R, T = motions(0.0)
    R[2], T[2] = R[1], T[1]
    assert carried_parts(meshes, R, T, static=0) == {}
    assert carried_parts(cabinet(), R, T, static=0, rule=CarryRule(size_ratio=0.0)) == {}  # off


def test_turn_about_is_the_twist_of_a_rotation_about_the_axis():
    axis = np.array([0.0, 0.6, 0.8])
    swing = rotation_about_axis(np.cross(axis, [1.0, 0, 0]), 0.3)
    assert turn_about(rotation_about_axis(axis, 2.5), axis) == pytest.approx(2.5)
    assert turn_about(rotation_about_axis(axis, -1.0), -axis) == pytest.approx(1.0)
    assert turn_about(rotation_about_axis(axis, 3.5), axis) == pytest.approx(3.5 - 2 * math.pi)
    assert abs(turn_about(swing, axis)) < 1e-9


def test_a_small_drawer_beside_a_door_that_barely_moved_is_not_its_load():
    """A drawer a quarter of a door's size, touching it: the door turns 1 deg, the drawer slides 3 cm.
    Relative to the door it moves less than its own size, but the door does not explain its motion."""
    body = trimesh.creation.box([0.5, 0.3, 0.6])
    door = trimesh.creation.box([0.5, 0.02, 0.6])
    door.apply_translation([0, -0.16, 0.0])
    drawer = trimesh.creation.box([0.12, 0.05, 0.06])
    drawer.apply_translation([0.0, -0.195, -0.25])  # on the door's front
    door_m = joint_motion("revolute", HINGE_O, HINGE_D, math.radians(1.0))
    slide = joint_motion("prismatic", np.zeros(3), np.array([0.0, -1.0, 0.0]), 0.03)
    R = np.array([np.eye(3), door_m[:3, :3], slide[:3, :3]])
    T = np.array([np.zeros(3), door_m[:3, 3], slide[:3, 3]])
    assert carried_parts([body, door, drawer], R, T, static=0) == {}
    assert set(carried_parts([body, door, drawer], R, T, static=0, rule=CarryRule(in_place=10.0))) == {2}
