"""Mass properties from a part's surface taken as walls (export.mass.from_surface) against closed forms."""

import numpy as np
import pytest
import trimesh

from export.mass import from_surface
from twin.meshes import repaired

RHO, WALL, MAX_WALL = 600.0, 0.018, 0.06
W, D, H, T = 1.0, 0.5, 0.8, 0.018  # an open-front box (front at +y), 18 mm boards


def _boards():
    return [((W, D, T), (0, 0, H / 2 - T / 2)), ((W, D, T), (0, 0, -H / 2 + T / 2)),
            ((T, D, H - 2 * T), (W / 2 - T / 2, 0, 0)), ((T, D, H - 2 * T), (-W / 2 + T / 2, 0, 0)),
            ((W - 2 * T, T, H - 2 * T), (0, -D / 2 + T / 2, 0))]


def _closed_form():
    """Mass, centre of mass and inertia of the five solid boards."""
    boards = _boards()
    masses = [RHO * np.prod(e) for e, _ in boards]
    M = sum(masses)
    com = sum(m * np.array(c) for m, (_, c) in zip(masses, boards)) / M
    inertia = np.zeros((3, 3))
    for m, (e, c) in zip(masses, boards):
        a, b, cc = e
        r = np.array(c) - com
        inertia += m / 12 * np.diag([b * b + cc * cc, a * a + cc * cc, a * a + b * b]) + m * (r @ r * np.eye(3) - np.outer(r, r))
    return M, com, inertia


def _as_closed_boards():
    parts = []
    for e, c in _boards():
        b = trimesh.creation.box(extents=e)
        b.apply_translation(c)
        parts.append(b)
    return trimesh.util.concatenate(parts)


def _as_sheet_pairs():
    """Every board as its two large sides only, open sheets 18 mm apart (no edge faces)."""
    sheets = []
    for e, c in _boards():
        axis = int(np.argmin(e))
        for side in (-0.5, 0.5):
            b = trimesh.creation.box(extents=e)
            b.apply_translation(c)
            n = np.zeros(3)
            n[axis] = np.sign(side)
            keep = np.flatnonzero(b.face_normals @ n > 0.99)
            sheets.append(b.submesh([keep], append=True))
    return trimesh.util.concatenate(sheets)


@pytest.mark.parametrize("build", [_as_closed_boards, _as_sheet_pairs], ids=["closed boards", "sheet pairs"])
def test_hollow_box_weighs_its_boards(build):
    M, com, inertia = _closed_form()
    mp = from_surface(repaired(build()), RHO, WALL, MAX_WALL)
    assert mp.mass == pytest.approx(M, rel=0.01)
    assert np.allclose(mp.com, com, atol=2e-3)
    assert np.allclose(np.diag(mp.inertia), np.diag(inertia), rtol=0.04)
    assert np.all(np.linalg.eigvalsh(mp.inertia) > 0)


def test_one_sided_sheets_are_walls_of_the_default_thickness():
    box = trimesh.creation.box(extents=(W, D, H))
    sheet = box.submesh([np.flatnonzero(box.face_normals[:, 1] < 0.5)], append=True)  # open at +y
    mp = from_surface(repaired(sheet), RHO, WALL, MAX_WALL)
    assert mp.mass == pytest.approx(RHO * WALL * sheet.area, rel=1e-6)


def test_a_closed_body_too_thick_to_be_a_wall_is_a_shell_not_a_solid():
    box = trimesh.creation.box(extents=(W, D, H))
    mp = from_surface(box, RHO, WALL, MAX_WALL)
    assert mp.mass == pytest.approx(RHO * WALL * box.area, rel=1e-6)
    assert mp.mass < 0.2 * RHO * box.volume


@pytest.mark.parametrize("edge", [0.03, 0.1])
def test_a_small_closed_piece_is_never_heavier_than_its_solid(edge):
    cube = trimesh.creation.box(extents=(edge,) * 3)
    mp = from_surface(cube, RHO, WALL, MAX_WALL)
    assert mp.mass == pytest.approx(RHO * edge ** 3, rel=1e-6)
    assert np.allclose(mp.inertia, RHO * edge ** 5 / 6 * np.eye(3), rtol=1e-6)  # solid cube: m a^2 / 6


def test_duplicated_shards_count_once():
    board = trimesh.creation.box(extents=(0.8, 0.6, T))
    shard = board.copy()
    shard.apply_translation([1e-4, 1e-4, 1e-4])
    one = from_surface(repaired(board), RHO, WALL, MAX_WALL).mass
    two = from_surface(repaired(trimesh.util.concatenate([board, shard])), RHO, WALL, MAX_WALL).mass
    assert one == pytest.approx(RHO * board.volume, rel=1e-6)
    assert two == pytest.approx(one, rel=0.02)


def test_repair_merges_split_vertices_and_drops_defects():
    box = trimesh.creation.box(extents=(0.4, 0.3, 0.2))
    tri = box.vertices[box.faces].reshape(-1, 3)  # every vertex repeated per face, as OBJ exports have it
    faces = np.arange(len(tri)).reshape(-1, 3)
    faces[:3] = faces[:3, ::-1]  # three flipped faces
    tri = np.vstack([tri, tri[:1], [[5.0, 5.0, 5.0]]])  # a vertex for a zero-area face, an unreferenced one
    faces = np.vstack([faces, [[0, len(tri) - 2, 1]]])
    raw = trimesh.Trimesh(tri, faces, process=False)
    assert not raw.is_watertight
    m = repaired(raw)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert len(m.vertices) == 8 and len(m.faces) == 12


def test_boards_butted_together_are_two_bodies():
    """Coincident faces of two closed boards butted face to face are two bodies touching, not one
    surface twice: each board keeps all its material (the hollow box's back board weighed 0.75 of
    itself where the ray caster met its neighbours' faces)."""
    from export.mass import wall_thickness

    a = trimesh.creation.box(extents=(0.2, 0.2, 0.018))
    b = trimesh.creation.box(extents=(0.1, 0.12, 0.018))
    b.apply_translation((0, 0, 0.018))  # a smaller board on top of a, touching it
    _, share = wall_thickness(repaired(trimesh.util.concatenate([a, b])), WALL, MAX_WALL, 0.9, 1e-3)
    assert np.all(share == 1.0)
