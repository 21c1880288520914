"""Part discovery: per-view inconsistent masks made consistent, mask-free discovery from motion, and the
path `twin reconstruct` takes by what the capture holds."""

import numpy as np
import pytest

from recon.parts import part_labels_for, score_labels
from recon.parts.consistency import drop_merged_masks, label_view, merge_unseen_together
from recon.parts.turns import polish_turn, ridge_scan
from twin.capture import load_capture


def test_merge_unseen_together_joins_two_faces_but_not_two_parts():
    # 4 components of 50 points in 6 views. 0 and 1: the two faces of a door, never read by one view
    # together. 0 and 2: a door and the cabinet, read together (as different masks) in views 0-2.
    # 3: a 5-point fragment adjacent to both 0 and 2, read nowhere: it must not chain them.
    comp = np.repeat([0, 1, 2, 3], [50, 50, 50, 5])
    L = np.full((len(comp), 6), -1)
    L[comp == 0, 0:3] = 1
    L[comp == 1, 3:6] = 4
    L[comp == 2, 0:3] = 2
    L[comp == 2, 3:6] = 7
    idx = {c: np.nonzero(comp == c)[0] for c in range(4)}
    pairs = [(idx[0][i], idx[1][i]) for i in range(10)] + [(idx[0][i], idx[2][i]) for i in range(10)]
    pairs += [(idx[3][i], idx[0][i]) for i in range(5)] + [(idx[3][i], idx[2][i]) for i in range(5)]
    a, b = np.array(pairs).T
    out = merge_unseen_together(comp, a, b, L, min_size=30, min_views=3)
    assert out[idx[0][0]] == out[idx[1][0]]
    assert out[idx[0][0]] != out[idx[2][0]]
    assert len(np.unique(out)) == 3


def test_merge_unseen_together_joins_pieces_apart_that_every_view_reads_as_one_mask():
    # 0: a drawer's front, 1: its inside, touching nothing of it in the lifted points but read as the
    # front's mask by the 4 views that see both. 2: the base, touching 0. 3: another drawer, apart,
    # read as the base's mask by 3 views of 4 (a segmenter merging them there) and apart in one.
    comp = np.repeat([0, 1, 2, 3], 50)
    L = np.full((len(comp), 6), -1)
    L[comp == 0, 0:4] = 1
    L[comp == 1, 0:4] = 1
    L[comp == 2, 0:6] = 2
    L[comp == 3, 2:6] = [2, 2, 2, 5]
    idx = {c: np.nonzero(comp == c)[0] for c in range(4)}
    a, b = np.array([(idx[0][i], idx[2][i]) for i in range(10)]).T
    out = merge_unseen_together(comp, a, b, L, min_size=30, min_views=3)
    assert out[idx[0][0]] == out[idx[1][0]]
    assert len({out[idx[0][0]], out[idx[2][0]], out[idx[3][0]]}) == 3
    # read together in fewer than min_views views: not enough to join
    L2 = L.copy()
    L2[comp == 1, 2:4] = -1
    out = merge_unseen_together(comp, a, b, L2, min_size=30, min_views=3)
    assert out[idx[0][0]] != out[idx[1][0]]


def test_drop_merged_masks_removes_a_mask_spanning_two_parts():
    # 5 views; parts A (points 0-99, a big base) and B (100-109, a small drawer beside it). View 0
    # gives both its mask 5; views 1-4 keep them apart. Points 110-209 are A again, lifted from view 1.
    L = np.full((210, 5), -1)
    L[:110, 0] = 5
    for w in range(1, 5):
        L[:100, w], L[100:110, w], L[110:, w] = 0, 1, 0
    L[110:, 0] = 5
    src_view = np.repeat([0, 1], [110, 100])
    src_mask = np.concatenate([np.full(110, 5), np.zeros(100, int)])
    out = L.copy()
    merged = drop_merged_masks(out, src_view, src_mask, min_hits=10)
    assert merged == [(0, 5)]
    assert (out[:, 0] == -1).all() and (out[:, 1:] == L[:, 1:]).all()  # view 0's readings of mask 5 are gone


def test_pixels_far_from_every_voted_point_follow_their_mask_not_a_distant_part():
    # A 10x10 view. Mask 0 (rows 0-4) is one drawer: its covered pixels vote part 1, but its bottom
    # row (a drawer floor seen by too few views to link up) lies far from every voted point and its
    # nearest voted part is the base (0). Mask 1 (rows 5-9) merged the base (cols 0-4) and a door
    # (cols 5-9, part 2); the door's last column is uncovered and its vote says base.
    masks = np.repeat([0, 1], 5)[:, None].repeat(10, 1)
    pix = np.argwhere(masks >= 0)
    r, c = pix[:, 0], pix[:, 1]
    pix_part = np.where(r < 5, 1, np.where(c < 5, 0, 2))
    far = ((r == 4) | ((r >= 5) & (c == 9)))
    pix_part[far] = 0
    out = label_view(masks, pix, pix_part, ~far, merged={1}, n_parts=3)
    assert (out[:5] == 1).all()  # the whole clean mask, its floor included
    assert (out[5:, :5] == 0).all() and (out[5:, 5:] == 2).all()  # the merge split, the far column with its door
    # Without the coverage rule the far pixels would take their (distant) votes: the test can fail.
    naive = label_view(masks, pix, pix_part, np.ones(len(pix), bool), merged={1}, n_parts=3)
    assert (naive[4] == 0).all() and (naive[5:, 9] == 0).all()


@pytest.mark.slow
def test_inconsistent_masks_become_consistent(make_capture):
    # At twin synth's default size (32 views, 128 px): with half the views the vote is less reliable.
    size = {"views": 32, "resolution": 128, "test_views": 0}
    truth = part_labels_for(load_capture(make_capture("st3_c", "storage", 3, seed=2, **size), splits=("train",)))
    cap = load_capture(make_capture("st3_i", "storage", 3, seed=2, masks="inconsistent", **size), splits=("train",))
    pl = part_labels_for(cap)  # auto: the masks disagree across views, so the consistency path
    assert pl.source == "consistency"
    assert pl.n_parts == 3
    acc = score_labels(pl.labels, truth.labels)["accuracy"]
    assert min(acc.values()) > 0.98, acc


def _mask_free(make_capture, category: str, parts: int, seed: int, one_colour: bool = False):
    """(ground-truth labels, labels discovered without masks) of one object at the default capture
    size (``one_colour``: every part painted one colour)."""
    size = {"views": 32, "resolution": 128, "test_views": 0, "one_colour": one_colour}
    name = f"{category}{parts}_{seed}" + ("_1c" if one_colour else "")
    truth = part_labels_for(load_capture(make_capture(name + "_c", category, parts, seed=seed, **size),
                                         splits=("train",)))
    cap = load_capture(make_capture(name + "_n", category, parts, seed=seed, masks="none", **size), splits=("train",))
    return truth, part_labels_for(cap)


@pytest.mark.slow
def test_no_masks_finds_the_moving_part_from_motion(make_capture):
    # A laptop's lid at the default capture size: the mask-free path itself works.
    truth, pl = _mask_free(make_capture, "laptop", 2, 0)
    assert pl.source == "motion" and pl.n_parts == 2
    assert any("cannot be told apart" in n for n in pl.notes)
    acc = score_labels(pl.labels, truth.labels)["accuracy"]
    assert min(acc.values()) > 0.95, acc


def test_a_small_part_one_state_shows_is_joined_to_its_neighbour():
    from recon.parts.consistency import absorb_one_state_fragments

    class FakeView:  # a 1 x 20 strip of pixels at x = 0..19 cm
        def points(self, mask):
            pix = np.argwhere(mask)
            return np.c_[pix[:, 1] * 0.01, np.zeros((len(pix), 2))], pix

    class FakeCapture:
        def train(self, state):
            return [FakeView(), FakeView()]

    strip = np.array([[0] * 10 + [1] * 10])
    start = [strip.copy(), strip.copy()]
    end = [strip.copy(), strip.copy()]
    end[1][0, 18:] = 2  # a 2-pixel piece of part 1, split off in one view of one state
    labels, n = absorb_one_state_fragments(FakeCapture(), {"start": start, "end": end})
    assert n == 1
    assert (labels["end"][1] == strip).all() and (labels["start"][0] == strip).all()
    # A big part only one state shows stays a part of its own.
    end[1][0, 10:] = 2
    end[0][0, 10:] = 2
    labels, n = absorb_one_state_fragments(FakeCapture(), {"start": start, "end": end})
    assert n == 0 and labels["end"][0].max() == 2


def test_region_growing_follows_texture_where_geometry_fits_both_motions():
    # A strip of points that both motions carry onto the other state's surface (a drawer's bottom
    # sliding along itself): seeds of motion 0 at the left end, of motion 1 at the right end. Motion
    # 0 carries the texture onto a different texture over the right 70 %, so motion 1 must win
    # there although motion 0's seed is nearer to the middle.
    from recon.parts.growing import grow

    M = 100
    x = np.arange(M, dtype=float) * 0.003
    nbr = np.stack([np.clip(np.arange(M) - 1, 0, M - 1), np.clip(np.arange(M) + 1, 0, M - 1)], 1)
    dist = np.abs(x[nbr] - x[:, None]) + 1e-6
    cost = np.zeros((M, 2))
    contra = np.zeros((M, 2), bool)
    seeds = np.zeros((M, 2), bool)
    seeds[0, 0] = seeds[M - 1, 1] = True
    texture = np.zeros((M, 2))
    labels, reached = grow(cost, contra, seeds, nbr, dist, texture)
    assert reached.all() and (labels[:50] == 0).all() and (labels[50:] == 1).all()  # the plain race
    texture[30:, 0] = 0.1
    labels, _ = grow(cost, contra, seeds, nbr, dist, texture)
    assert (labels[:30] == 0).all() and (labels[35:] == 1).all(), labels
    # A point that motion 1 contradicts (it lands in free space) is not reached by it.
    contra[60:, 1] = True
    contra[:, 0] = False
    seeds[M - 1, 1] = False
    seeds[40, 1] = True
    labels, _ = grow(cost, contra, seeds, nbr, dist, np.zeros((M, 2)))
    assert (labels[60:] == 0).all()


def test_region_growing_stops_at_a_colour_edge():
    # The same strip, both motions fitting everywhere and no texture term: motion 1's seed is at the
    # right end, but the points right of a colour edge at 30 % are reached from motion 0's side
    # only across it, so the race is decided at the colour edge instead of the middle.
    from recon.parts.config import MotionConfig
    from recon.parts.evidence import edge_lengths
    from recon.parts.growing import grow

    M = 100
    pts = np.c_[np.arange(M) * 0.003, np.zeros((M, 2))]
    nbr = np.stack([np.arange(M), np.clip(np.arange(M) - 1, 0, M - 1), np.clip(np.arange(M) + 1, 0, M - 1)], 1)
    dist = np.linalg.norm(pts[nbr] - pts[:, None], axis=2)
    normals = np.tile([0.0, 0.0, 1.0], (M, 1))
    colour = np.arange(M) >= 30
    edge = colour[nbr[:, 1:]] != colour[:, None]
    assert MotionConfig().colour_edge > 0
    w = edge_lengths(nbr, dist, normals, edge)
    seeds = np.zeros((M, 2), bool)
    seeds[0, 0] = seeds[M - 1, 1] = True
    cost, contra, texture = np.zeros((M, 2)), np.zeros((M, 2), bool), np.zeros((M, 2))
    labels, _ = grow(cost, contra, seeds, nbr[:, 1:], w, texture)
    assert (labels[:30] == 0).all() and (labels[30:] == 1).all(), labels
    labels, _ = grow(cost, contra, seeds, nbr[:, 1:], edge_lengths(nbr, dist, normals, np.zeros_like(edge)), texture)
    assert (labels[:45] == 0).all() and (labels[55:] == 1).all()  # without the edge: the plain race


def test_a_face_seen_at_a_grazing_angle_is_not_seen_through_but_free_space_is():
    # A plane whose depth grows by 2.5 cm per pixel (seen at ~79 degrees from its normal): points
    # on it that fall between pixel centres differ from their pixel's depth by more than the
    # 1-cm tolerance, yet the view sees them in place. Points 10 cm in front of it, and past the
    # object's silhouette, are free space.
    from recon.parts.evidence import free_space_votes
    from twin.camera import Camera
    from twin.capture import View

    H = W = 64
    fx, a = 200.0, 5.0  # plane z = 1 + a x in the camera frame
    cam = Camera(K=np.array([[fx, 0, W / 2], [0, fx, H / 2], [0, 0, 1]]), c2w=np.eye(4), width=W, height=H)
    jj, ii = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    depth = 1.0 / (1.0 - a * (jj - W / 2) / fx)
    alpha = np.ones((H, W), np.float32)
    alpha[:, 48:] = 0.0  # the object ends at column 48
    depth = np.where(alpha > 0.5, depth, 0.0).astype(np.float32)
    view = View("v", "end", "train", cam, np.zeros((H, W, 3), np.float32), alpha, depth)
    rng = np.random.default_rng(0)
    u, v = rng.uniform(12, 44, 2000), rng.uniform(12, 52, 2000)  # continuous pixel coordinates
    x = (u - W / 2) / fx
    t = 1.0 / (1.0 - a * x)
    on_plane = np.stack([x * t, (v - H / 2) / fx * t, t], 1)
    same, through = free_space_votes(on_plane, [view], tol=0.01)
    assert through.mean() < 0.01 and same.mean() > 0.5, (through.mean(), same.mean())
    in_front = on_plane * ((t - 0.1) / t)[:, None]
    assert free_space_votes(in_front, [view], tol=0.01)[1].mean() > 0.99
    u_off = rng.uniform(49.5, 60, 500)  # two pixels or more past the silhouette's last column
    off = np.stack([(u_off - W / 2) / fx, (rng.uniform(12, 52, 500) - H / 2) / fx, np.ones(500)], 1)
    assert free_space_votes(off, [view], tol=0.01)[1].mean() > 0.99


def test_matches_outvote_a_motion_only_for_one_that_fits_its_region():
    # A door turning 30 deg with no matches of its own, whose region took in a strip of the drawer
    # beside it: the strip's 8 matches back the drawer's slide, which fits a sliver of the region,
    # so the door keeps its turn. Matches on the door backing its true turn outvote a turn 4 deg
    # off, which fits the region less but still well enough to be an alternative.
    from scipy.spatial.transform import Rotation

    from recon.correspondence import Matches
    from recon.motion_init import PartMotion
    from recon.parts.evidence import IDENTITY
    from recon.parts.selection import outvoted

    rng = np.random.default_rng(4)
    base = _plate([0, 0, -0.3], 0.6, 4000, rng, 2)
    door = _plate([0.0, -0.2, 0.0], 0.3, 3000, rng, 0)  # in the plane x = 0, hinge at y = -0.35
    strip = _plate([0.0, 0.0, 0.0], 0.1, 300, rng, 0)
    hinge = np.array([0.0, -0.35, 0.0])

    def turn(deg):
        R = Rotation.from_rotvec(np.radians(deg) * np.array([0, 0, 1.0])).as_matrix()
        return PartMotion(R, hinge - R @ hinge, 0.0, 0.0, 0)

    slide = PartMotion(np.eye(3), np.array([0.1, 0, 0]), 0.0, 0.0, 0)
    door_turn = turn(30.0)
    start = np.vstack([base, door, strip])
    end = np.vstack([base, door @ door_turn.R.T + door_turn.T, strip + slide.T])
    lab = np.r_[np.zeros(len(base), int), np.full(len(door) + len(strip), 2)]
    labels = {"start": lab, "end": lab.copy()}
    on_strip = strip[:8]
    far_edge = door[np.argsort(door[:, 1])[-8:]]  # where the two turns' matches are over 1.5 cm apart
    for motions, p, q, out in (
            ([IDENTITY, slide, door_turn], on_strip, on_strip + slide.T, None),
            ([IDENTITY, door_turn, turn(26.0)], far_edge, far_edge @ door_turn.R.T + door_turn.T, 2)):
        scene = _scene(start, end)
        scene.matches = Matches(p, q, np.zeros(len(p), int), np.zeros(len(p), int))
        assert outvoted(scene, motions, labels) == out


def _plate(centre, size, n, rng, normal_axis):
    """(n, 3) points on a square plate of ``size`` (m) around ``centre`` normal to ``normal_axis``."""
    p = rng.uniform(-size / 2, size / 2, (n, 3))
    p[:, normal_axis] = 0.0
    return p + np.asarray(centre)


def _scene(start, end, rgb=None, eyes=None, extent=1.0, tol=0.01):
    from recon.parts.evidence import Scene
    from recon.correspondence import Matches

    z = np.zeros((0, 3))
    rgb = rgb or {s: np.full((len(c), 3), 0.5) for s, c in (("start", start), ("end", end))}
    return Scene({"start": start, "end": end}, rgb, {"start": [], "end": []}, tol=tol, match_tol=1.5 * tol,
                 extent=extent, min_size=200, matches=Matches(z, z, np.zeros(0, int), np.zeros(0, int)), eyes=eyes)


def test_a_slab_shifted_by_its_thickness_lands_on_the_back_of_its_faces():
    # A 2-cm slab seen from both sides. Shifted by its thickness along its normal, its front face
    # lies on the plane of its back face: unoriented point-to-plane distances fit that as well as
    # the slab staying put. With normals oriented toward the cameras that saw the points (as the
    # polish of a turn lands them), the front face lands on the back of a surface and does not fit.
    import trimesh

    slab = trimesh.creation.box(extents=[0.4, 0.02, 0.6])
    clouds, eyes = {}, {}
    for k, s in enumerate(("start", "end")):
        p, face = trimesh.sample.sample_surface(slab, 8000, seed=k)
        clouds[s], eyes[s] = p, p + 1.0 * slab.face_normals[face]  # each point seen from its face's side
    scene = _scene(clouds["start"], clouds["end"], eyes=eyes)
    big = np.abs(scene.normals["start"][:, 1]) > 0.9
    front = big & (clouds["start"][:, 1] > 0)  # the face the shift moves onto the back face's plane
    shifted = clouds["start"] + np.array([0.0, -0.02, 0.0])
    n = scene.facing["start"]
    assert (scene.landing("end", clouds["start"], n)[0] < scene.fit_tol).mean() > 0.95
    assert (scene.landing("end", shifted)[0][front] < scene.fit_tol).mean() > 0.9
    assert (scene.landing("end", shifted, n)[0][front] < scene.fit_tol).mean() < 0.05


def test_a_flat_door_turn_a_few_degrees_off_is_polished_onto_its_turn():
    # A door panel (60 x 40 cm, 2 cm thick) on a base turns 30 degrees about a vertical line at
    # its edge. From a turn 3 degrees off about a line tilted 3 degrees and 1 cm away, the polish
    # finds the door's turn: within 0.5 degree, its far edge within 3 mm.
    import trimesh
    from scipy.spatial.transform import Rotation

    from recon.motion_init import PartMotion, hinge_axis

    rng = np.random.default_rng(0)
    base = _plate([0.0, -0.3, -0.35], 0.7, 4000, rng, 2)
    panel = trimesh.creation.box(extents=[0.4, 0.02, 0.6])
    panel.apply_translation([0.2, 0.0, 0.0])
    line = np.zeros(3)
    R = Rotation.from_rotvec(np.radians(30.0) * np.array([0.0, 0.0, 1.0])).as_matrix()
    door_s, door_e = panel.sample(6000, seed=1), panel.sample(6000, seed=2) @ R.T
    scene = _scene(np.vstack([base, door_s]), np.vstack([base, door_e]))
    tilt = np.array([0.05, 0.0, 1.0]) / np.linalg.norm([0.05, 0.0, 1.0])
    R0 = Rotation.from_rotvec(np.radians(33.0) * tilt).as_matrix()
    pivot = line + np.array([0.01, 0.0, 0.0])
    off = PartMotion(R0, pivot - R0 @ pivot, 0.0, 0.0, 0)
    sel = {s: np.r_[np.zeros(len(base), bool), np.ones(6000, bool)] for s in ("start", "end")}
    got = polish_turn(scene, off, sel)
    assert scene.soft_fit(got, sel) > scene.soft_fit(off, sel) + 1000
    assert abs(got.angle_deg - 30.0) < 0.5, got.angle_deg
    edge = np.array([0.4, 0.0, 0.3])
    assert np.linalg.norm(got.R @ edge + got.T - R @ edge) < 0.003
    assert abs(got.T @ hinge_axis(got.R, got.T)[1]) < 1e-9  # still a turn about a line
    assert polish_turn(scene, got, sel) is got  # at its best: nothing to gain, kept as it is


def test_the_polish_starts_from_the_best_line_along_the_door_s_flat_ridge():
    # A turn about a line moved by dp shifts the door by (I - R) dp; along one direction that
    # shift slides the door along its own width, which only its edges see, and the soft fit there
    # has dips a local search stalls on (storage 7p s0: the true line 3.1 cm of slide away, over
    # a dip). The scan that starts the polish searches that ridge. Its loss here has a small peak
    # at the line given and the true one 3.1 cm of slide along the turned door's width; the door's
    # points come with a strip of base the turn does not fit, which must not turn the ridge.
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    door = np.c_[rng.uniform(0.0, 0.4, 3000), rng.uniform(-0.01, 0.01, 3000), rng.uniform(-0.3, 0.3, 3000)]
    strip = _plate([-0.3, -0.3, -0.35], 0.3, 1500, rng, 2)
    pts = np.vstack([door, strip])
    fits = np.r_[np.full(len(door), 0.8), np.zeros(len(strip))]
    R = Rotation.from_rotvec(np.radians(20.8) * np.array([0.0, 0.0, 1.0])).as_matrix()
    u, e1, e2 = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0])
    target = -0.031 * (R @ np.array([1.0, 0.0, 0.0]))

    def loss(x):
        shift = (np.eye(3) - R) @ (x[3] * e1 + x[4] * e2)
        return -(np.exp(-(shift @ shift) / 0.003 ** 2) + 2 * np.exp(-((shift - target) @ (shift - target)) / 0.003 ** 2))

    scene = _scene(pts, pts)
    x = ridge_scan(scene, loss, -loss(np.zeros(5)), pts, fits, R, u, e1, e2)
    assert -loss(x) > 1.5, (x, -loss(x))  # on the true line's peak (within 2 mm of slide), not the first
    assert np.all(x[:3] == 0)  # the scan moves the line only; the turn stays
    flat = lambda x: -np.exp(-(x[3:] @ x[3:]) / 0.01 ** 2)  # nothing better along the ridge: stay
    assert np.all(ridge_scan(scene, flat, -flat(np.zeros(5)), pts, fits, R, u, e1, e2) == 0)


def test_cover_keeps_two_drawers_apart_that_a_blurred_motion_fits_within_tolerance():
    # Two drawer fronts slide out along x by 94 and 82 mm; a motion of 88 mm lies within the
    # consistency tolerance of both. The greedy cover must still take both precise motions.
    from recon.motion_init import PartMotion
    from recon.parts.evidence import IDENTITY
    from recon.parts.selection import cover

    rng = np.random.default_rng(0)
    base = _plate([0, 0, -0.3], 0.6, 4000, rng, 2)
    fa, fb = _plate([0.3, -0.15, 0], 0.25, 3000, rng, 0), _plate([0.3, 0.15, 0], 0.25, 3000, rng, 0)
    start = np.vstack([base, fa, fb])
    end = np.vstack([base, fa + [0.094, 0, 0], fb + [0.082, 0, 0]])
    scene = _scene(start, end)
    assert scene.fit_tol < 0.01  # calibrated on the static points, below the 12 mm between the drawers
    move = lambda t: PartMotion(np.eye(3), np.array([t, 0, 0]), 0.0, 0.0, 0)
    blur, a, b = move(0.088), move(0.094), move(0.082)
    chosen = cover(scene, [IDENTITY, blur, a, b])
    assert any(m is a for m in chosen) and any(m is b for m in chosen), [m.T for m in chosen]


def _two_fronts(rng, gap_y):
    """A base plate and two 15 cm drawer fronts centred at y = -/+ ``gap_y``, both sliding 10 cm
    along x: (start, end) points, (M,) labels (base 0, fronts 1), the two motions and the fronts'
    ``moved`` flags."""
    from recon.motion_init import PartMotion
    from recon.parts.evidence import IDENTITY

    base = _plate([0, 0, -0.3], 0.6, 4000, rng, 2)
    fa, fb = _plate([0.3, -gap_y, 0], 0.15, 1500, rng, 0), _plate([0.3, gap_y, 0], 0.15, 1500, rng, 0)
    t = np.array([0.1, 0, 0])
    lab = np.r_[np.zeros(4000, int), np.ones(3000, int)]
    motions = [IDENTITY, PartMotion(np.eye(3), t, 0.0, 0.0, 0)]
    moved = {s: lab.astype(bool) for s in ("start", "end")}
    return np.vstack([base, fa, fb]), np.vstack([base, fa + t, fb + t]), lab, motions, moved


def _fronts_apart(labels):
    """Each front carries one label of its own in both states."""
    for s in ("start", "end"):
        a, b = labels[s][4000:5500], labels[s][5500:]
        assert len(set(a)) == 1 and len(set(b)) == 1 and a[0] != b[0]


def test_parts_with_one_motion_are_split_where_their_surfaces_do_not_touch():
    from recon.parts.splitting import split_disconnected

    rng = np.random.default_rng(1)
    start, end, lab, motions, moved = _two_fronts(rng, 0.2)
    scene = _scene(start, end)
    labels, n = split_disconnected(scene, motions, {"start": lab, "end": lab.copy()}, moved)
    assert n == 3
    _fronts_apart(labels)
    for s in ("start", "end"):
        assert (labels[s][:4000] == 0).all() and set(labels[s][4000:]) == {1, 2}
    # touching pieces stay one part
    start, end, lab, motions, moved = _two_fronts(rng, 0.075)
    _, n = split_disconnected(_scene(start, end), motions, {"start": lab, "end": lab.copy()}, moved)
    assert n == 2


def test_fragments_of_a_split_label_join_the_part_they_lie_next_to():
    # Two fronts far apart under one motion, and a few dozen points 5 cm past the smaller one's
    # edge (a strip of its side, cut off by a sampling hole): too few to be a part, they belong to
    # the front next to them, not to the larger front that keeps the label.
    from recon.parts.splitting import split_disconnected

    rng = np.random.default_rng(3)
    start, end, lab, motions, moved = _two_fronts(rng, 0.2)
    fragment = _plate([0.3, 0.33, 0], 0.02, 40, rng, 0)
    t = motions[1].T
    start, end = np.vstack([start, fragment]), np.vstack([end, fragment + t])
    lab = np.r_[lab, np.ones(40, int)]
    moved = {s: lab.astype(bool) for s in ("start", "end")}
    labels, n = split_disconnected(_scene(start, end), motions, {"start": lab, "end": lab.copy()}, moved)
    assert n == 3
    for s in ("start", "end"):
        near, far = labels[s][5500:7000], labels[s][4000:5500]
        assert len(set(near)) == 1 and near[0] != far[0]
        assert (labels[s][7000:] == near[0]).all(), (s, np.unique(labels[s][7000:], return_counts=True), near[0])


def test_parts_with_one_motion_are_split_where_their_colour_changes():
    # Two drawer fronts that touch and open by the same amount: one motion, one connected surface.
    # Their colours differ, so they are two parts; the same fronts in one colour stay one.
    from recon.parts.splitting import split_disconnected

    rng = np.random.default_rng(2)
    start, end, lab, motions, moved = _two_fronts(rng, 0.075)
    shade = rng.uniform(0.3, 1.0, (len(start), 1))  # brightness varies, chromaticity does not
    rgb = np.vstack([np.tile([0.5, 0.5, 0.5], (4000, 1)), np.tile([0.8, 0.3, 0.2], (1500, 1)),
                     np.tile([0.2, 0.4, 0.8], (1500, 1))]) * shade
    one = np.tile([0.8, 0.3, 0.2], (len(start), 1)) * shade
    for colours, parts in ((rgb, 3), (one, 2)):
        scene = _scene(start, end, {"start": colours, "end": colours.copy()})
        labels, n = split_disconnected(scene, motions, {"start": lab, "end": lab.copy()}, moved)
        assert n == parts
        if parts == 3:
            _fronts_apart(labels)
    # A piece the identity fits (the base's colour, grown into by the drawer's label) stays with it.
    scene = _scene(start, end, {"start": rgb, "end": rgb.copy()})
    no_motion = lab.astype(bool).copy()
    no_motion[5500:] = False
    _, n = split_disconnected(scene, motions, {"start": lab, "end": lab.copy()}, {"start": no_motion, "end": no_motion})
    assert n == 2


@pytest.mark.slow
def test_no_masks_finds_two_drawers_on_one_axis_and_a_door(make_capture):
    # storage 4p seed 1: two drawers on one axis opening 116.8 and 120.5 mm (one motion within
    # the noise) and a door between them; the previous mask-free discovery found 3 parts here.
    truth, pl = _mask_free(make_capture, "storage", 4, 1)
    assert pl.n_parts == 4
    r = score_labels(pl.labels, truth.labels)
    # measured 0.88 here (0.96 on the benchmark's capture of the same object): the drawers' insides
    # are where the labels still err; the count and the split are what this checks
    assert r["min_iou"] >= 0.85 and min(r["accuracy"].values()) >= 0.95, r


def _drawer(x, y, n, rng):
    """(n, 3) points of a 20 cm drawer: its front (normal x) at ``x`` and two sides (normal y)
    behind it, centred at ``y``."""
    front = _plate([x, y, 0], 0.2, n // 2, rng, 0)
    sides = [_plate([x - 0.1, y + d, 0], 0.2, n // 4, rng, 1) for d in (-0.1, 0.1)]
    return np.vstack([front] + sides)


def test_refit_on_a_label_holding_two_drawers_keeps_the_motion_of_the_one_that_holds_most():
    # Drawers slide 100 and 107 mm along x. A label holding all of the first and a third as many
    # points of the second: plain ICP settles between the two; the scored refit keeps the first.
    from recon.motion_init import PartMotion
    from twin.capture import STATES
    from recon.parts.turns import refit, refit_labelled

    rng = np.random.default_rng(1)
    base = _plate([0, 0, -0.3], 0.8, 4000, rng, 2)
    a, b = _drawer(0.3, -0.15, 3000, rng), _drawer(0.3, 0.15, 1000, rng)
    start = np.vstack([base, a, b])
    end = np.vstack([base, a + [0.100, 0, 0], b + [0.107, 0, 0]])
    scene = _scene(start, end)
    m = PartMotion(np.eye(3), np.array([0.100, 0, 0]), 0.0, 0.0, 0)
    sel = {s: np.r_[np.zeros(4000, bool), np.ones(4000, bool)] for s in STATES}
    plain = refit(scene, m, start[sel["start"]], end[sel["end"]])
    scored = refit_labelled(scene, m, sel)
    assert np.abs(plain.T - m.T).max() > 0.001, plain.T  # the blur this guards against
    assert np.abs(scored.T - m.T).max() < 0.0005 and scored.angle_deg < 0.05, scored.T


def test_motions_no_point_tells_apart_are_one_and_a_door_two_degrees_off_is_not():
    from recon.motion_init import PartMotion
    from recon.parts.evidence import IDENTITY
    from recon.parts.selection import distinct, needed
    from twin.capture import STATES
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(2)
    base = _plate([0, 0, -0.3], 0.8, 4000, rng, 2)
    door = _plate([0.3, 0.2, 0], 0.4, 3000, rng, 0)  # hinged at its edge y = 0, x = 0.3

    def hinge(deg):
        R = Rotation.from_euler("z", deg, degrees=True).as_matrix()
        pivot = np.array([0.3, 0.0, 0.0])
        return PartMotion(R, pivot - R @ pivot, 0.0, 0.0, 0)

    a, a2, b = hinge(30.0), hinge(30.05), hinge(32.0)
    start = np.vstack([base, door])
    end = np.vstack([base, door @ a.R.T + a.T])
    scene = _scene(start, end)
    assert len(distinct(scene, [IDENTITY, a, a2])) == 2
    assert len(distinct(scene, [IDENTITY, a, b])) == 3
    lab = {s: np.r_[np.zeros(4000, int), np.ones(3000, int)] for s in STATES}
    lab_b = {s: np.r_[np.zeros(4000, int), np.full(1500, 1), np.full(1500, 2)] for s in STATES}
    # The door's points lose nothing to a motion a twentieth of a degree off; half of them lose
    # their fit to one 2 degrees off (the far half misses by over a centimetre).
    assert needed(scene, [IDENTITY, a, a2], lab_b)[2] < scene.min_size / 2
    assert needed(scene, [IDENTITY, a, b], lab)[1] > scene.min_size


def test_a_turn_that_screws_along_its_axis_is_made_a_hinge_and_a_hinge_is_kept():
    # A door's own turn about a line off the origin stays as it is; the same turn with a 30-cm shift
    # along its axis (what carries a door onto an identical door above it) loses the shift and
    # keeps where the line is; a 2-cm shift (an axis fitted a degree off) is kept.
    from recon.motion_init import PartMotion
    from recon.parts.turns import hinged
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(np.radians(26.0) * np.array([0.0, 0.6, 0.8])).as_matrix()
    pivot = np.array([0.3, -0.2, 0.1])
    door = PartMotion(R, pivot - R @ pivot, 0.0, 0.0, 0)
    assert hinged(door, 0.1, 5.0) is door
    screw = PartMotion(R, door.T + 0.3 * np.array([0.0, 0.6, 0.8]), 0.0, 0.0, 0)
    fixed = hinged(screw, 0.1, 5.0)
    assert np.allclose(fixed.R, R) and np.allclose(fixed.T, door.T, atol=1e-9), (fixed.T, door.T)
    noisy = PartMotion(R, door.T + 0.02 * np.array([0.0, 0.6, 0.8]), 0.0, 0.0, 0)
    assert hinged(noisy, 0.1, 5.0) is noisy  # an axis's noise, not a screw
    slide = PartMotion(np.eye(3), np.array([0.0, 0.0, 0.2]), 0.0, 0.0, 0)
    assert hinged(slide, 0.1, 5.0) is slide  # a slide is not a turn


def test_a_slide_off_its_neighbours_direction_is_snapped_where_its_sides_say_so():
    # A drawer (front and two sides) slides 10 cm along x; its slide was found 4.5 degrees off,
    # 8 mm sideways, which its front fits but its sides do not. Its neighbour's slide along x gives
    # the direction. A drawer that really slides 4.5 degrees off keeps its own direction.
    from recon.motion_init import PartMotion
    from recon.parts.selection import parallel
    from twin.capture import STATES

    rng = np.random.default_rng(3)
    base = _plate([0, 0, -0.3], 0.8, 4000, rng, 2)
    drawer = _drawer(0.3, 0.0, 3000, rng)
    off = np.array([np.cos(np.radians(4.5)), np.sin(np.radians(4.5)), 0.0]) * 0.1
    neighbour = PartMotion(np.eye(3), np.array([0.12, 0.0, 0.0]), 0.0, 0.0, 0)
    sel = {s: np.r_[np.zeros(4000, bool), np.ones(3000, bool)] for s in STATES}
    found = PartMotion(np.eye(3), off, 0.0, 0.0, 0)
    for truth in (np.array([0.1, 0.0, 0.0]), off):
        scene = _scene(np.vstack([base, drawer]), np.vstack([base, drawer + truth]))
        out = parallel(scene, found, [neighbour], sel)
        if truth[1] == 0:
            assert abs(out.T[1]) < 1e-9 and abs(out.T[0] - 0.1 * np.cos(np.radians(4.5))) < 1e-9, out.T
        else:
            assert out is found, out.T
    rotated = PartMotion(np.eye(3), np.array([0.0, 0.1, 0.0]), 0.0, 0.0, 0)  # 90 degrees off: not tried
    assert parallel(scene, rotated, [neighbour], sel) is rotated


def test_a_piece_another_motion_fits_clearly_better_takes_its_label():
    # Two fronts apart, both in the label of a 10-cm slide; the second really slides 14 cm and its
    # motion is in the set: it takes that label. A base plate the identity fits is left alone.
    from recon.motion_init import PartMotion
    from recon.parts.evidence import IDENTITY
    from recon.parts.splitting import reassign_pieces

    rng = np.random.default_rng(4)
    start, _, lab, motions, _ = _two_fronts(rng, 0.2)
    end = start.copy()
    end[4000:5500] += [0.10, 0, 0]
    end[5500:] += [0.14, 0, 0]
    motions = [IDENTITY, motions[1], PartMotion(np.eye(3), np.array([0.14, 0, 0]), 0.0, 0.0, 0)]
    out = reassign_pieces(_scene(start, end), motions, {"start": lab, "end": lab.copy()})
    for s in ("start", "end"):
        assert (out[s][:4000] == 0).all() and (out[s][4000:5500] == 1).all() and (out[s][5500:] == 2).all()
    # Both fronts truly slide 10 cm: nothing changes hands.
    start, end, lab, motions, _ = _two_fronts(rng, 0.2)
    motions = motions + [PartMotion(np.eye(3), np.array([0.14, 0, 0]), 0.0, 0.0, 0)]
    out = reassign_pieces(_scene(start, end), motions, {"start": lab, "end": lab.copy()})
    assert all((out[s] == lab).all() for s in ("start", "end"))


def test_a_seed_may_rule_a_motion_out_where_its_points_land_in_the_other_state():
    # 50 points of a middle drawer's front, consistent with its own slide (1) only. The longer
    # slide (2) carries them into free space; the shorter one (0) carries them behind the front,
    # hidden, and is contradicted only at the points they land on in the other state (the end
    # pose moved back lands in front of the start pose). That rules it out too.
    from recon.parts.growing import seeds as find_seeds

    M, K = 50, 3
    cost = np.tile([0.014, 0.001, 0.008], (M, 1))
    contra = np.zeros((M, K), bool)
    contra[:, 2] = True
    land = np.tile(np.arange(M)[:, None], (1, K))
    nbr = np.stack([(np.arange(M) + d) % M for d in (1, 2, 3, 4)], 1)
    hidden = np.zeros((M, K), bool)
    assert not find_seeds(cost, contra, land, hidden, nbr, tol=0.003).any()
    seen = hidden.copy()
    seen[:, 0] = True
    seeds = find_seeds(cost, contra, land, seen, nbr, tol=0.003)
    assert seeds[:, 1].all() and not seeds[:, [0, 2]].any()
    # The partner's contradiction of the point's own motion does not stand in for another's.
    own = hidden.copy()
    own[:, 1] = True
    assert not find_seeds(cost, contra, land, own, nbr, tol=0.003).any()


@pytest.mark.slow
def test_table_4p_s7_one_colour_touching_drawers_sliding_a_centimetre_apart_are_found_apart(make_capture):
    # Three touching drawers on one axis, one colour, sliding 13.4, 14.5 and 15.9 cm: the residual
    # pass registered the two nearer slides as one cluster (no colour edge parts them), a 13.9-cm
    # blur that each drawer's front misses by half a centimetre, and the object came out in two
    # parts. Patches of the points nothing explains, refitted from the motions found so far, give
    # each front its own slide.
    truth, pl = _mask_free(make_capture, "table", 4, 7, one_colour=True)
    assert pl.n_parts == 4
    score = score_labels(pl.labels, truth.labels)
    assert score["min_iou"] > 0.9, score["ious"]


def test_colour_edges_can_be_turned_off():
    # Two touching plates, red and blue: with colour on, neighbours across the seam are a colour
    # edge (their step in the graph costs ~colour_edge times its length); MotionConfig(colour=False)
    # leaves only geometry, so the seam costs what any step does.
    from recon.correspondence import Matches
    from recon.parts.config import MotionConfig
    from recon.parts.evidence import Scene

    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-0.2, 0.2, 6000), rng.uniform(-0.2, 0.2, 6000), np.zeros(6000)]
    rgb = np.where((pts[:, 0] < 0)[:, None], [0.8, 0.2, 0.2], [0.2, 0.2, 0.8])
    z = np.zeros((0, 3))
    scenes = [Scene({"start": pts, "end": pts}, {"start": rgb, "end": rgb}, {"start": [], "end": []}, tol=0.01,
                    match_tol=0.015, extent=1.0, min_size=200, matches=Matches(z, z, np.zeros(0, int), np.zeros(0, int)),
                    cfg=MotionConfig(colour=c)) for c in (True, False)]
    across = (pts[:, 0] < 0)[:, None] != (pts[:, 0] < 0)[scenes[0].nbr["start"]]
    on, off = (sc.nbr_dist["start"] for sc in scenes)
    assert np.isfinite(scenes[0].colour_tol) and np.isinf(scenes[1].colour_tol)
    assert np.median(on[across]) > 1e4 * np.median(on[~across])
    assert np.median(off[across]) < 10 * np.median(off[~across])


def _touching_fronts(rng, apart, noise):
    """Two touching 15 cm drawer fronts of one colour under one label, sliding 10 cm and 10 cm +
    ``apart`` along x, each point's depth (along x, the fronts' normal) off by ``noise`` (m, std):
    (scene, labels, motions)."""
    start, end, lab, motions, _ = _two_fronts(rng, 0.075)
    end[5500:, 0] += apart
    for p in (start, end):
        p[4000:, 0] += rng.normal(0, noise, len(p) - 4000)
    return _scene(start, end), {"start": lab, "end": lab.copy()}, motions


def test_touching_drawers_of_one_colour_sliding_a_few_millimetres_apart_are_cut_apart():
    # No gap and no colour edge parts them, and one motion fits both within the fit tolerance; but
    # each front is one plane, and the two planes lie 3 mm apart along the slide, well above 0.3 mm
    # of depth noise.
    from recon.parts.splitting import split_slides

    rng = np.random.default_rng(4)
    scene, lab, motions = _touching_fronts(rng, 0.003, 0.0003)
    labels, n = split_slides(scene, motions, lab, 2)
    assert n == 3
    for s in ("start", "end"):  # each front one label of its own, but for the odd point on the seam
        a, b = np.bincount(labels[s][4000:5500], minlength=3), np.bincount(labels[s][5500:], minlength=3)
        assert a.max() >= 0.99 * 1500 and b.max() >= 0.99 * 1500 and a.argmax() != b.argmax() and 0 not in (a.argmax(), b.argmax())
        assert (labels[s][:4000] == 0).all()


def test_drawers_sliding_alike_or_apart_by_less_than_the_depth_noise_stay_one_label():
    # The same fronts pulled out by the same length, and 3 mm apart under 3 mm of depth noise:
    # nothing in the depth tells them apart, so no cut (a cut of one drawer's noise would be a
    # part that is not there).
    from recon.parts.splitting import split_slides

    rng = np.random.default_rng(5)
    for apart, noise in ((0.0, 0.0003), (0.003, 0.003)):
        scene, lab, motions = _touching_fronts(rng, apart, noise)
        _, n = split_slides(scene, motions, lab, 2)
        assert n == 2, (apart, noise)


def test_usb_2p_s1138_a_small_object_s_pieces_are_apart_by_a_gap_of_its_own_size():
    # The same two fronts and base at a tenth of the size (a USB stick's): the fronts lie 1.5 cm
    # apart, under the 2 cm gap of a cabinet-sized object but a tenth of this object's size, so
    # they are two parts. (A fixed 2 cm there also linked every point to thousands of others:
    # the clustering took over 50 CPU minutes on usb 2p s1138.)
    from recon.motion_init import PartMotion
    from recon.parts.splitting import split_disconnected

    rng = np.random.default_rng(6)
    start, end, lab, motions, moved = _two_fronts(rng, 0.15)
    start, end = 0.1 * start, 0.1 * end
    motions = [motions[0], PartMotion(np.eye(3), 0.1 * motions[1].T, 0.0, 0.0, 0)]
    scene = _scene(start, end, extent=0.1, tol=0.001)
    labels, n = split_disconnected(scene, motions, {"start": lab, "end": lab.copy()}, moved)
    assert n == 3
    _fronts_apart(labels)
    assert scene.gap < 0.005


def test_window_2p_s1110_a_label_left_with_no_part_s_worth_of_points_is_dropped():
    # A sash sliding in its own plane: its motion was selected, but the grown labels give it a
    # handful of points. It is no part: its points join the nearest kept label, and the labels
    # after it move down.
    from types import SimpleNamespace
    from recon.parts.motion import drop_small

    rng = np.random.default_rng(7)
    base, door = _plate([0, 0, 0], 0.6, 3000, rng, 2), _plate([0.6, 0, 0], 0.3, 1000, rng, 2)
    stray = door[:20] + [0, 0, 0.001]
    pts = np.vstack([base, door, stray])
    scene = SimpleNamespace(min_size=200, clouds={"start": pts, "end": pts})
    lab = np.r_[np.zeros(3000, int), np.full(1000, 2), np.full(20, 1)]
    labels, n = drop_small(scene, {"start": lab, "end": lab.copy()}, 3)
    assert n == 2
    for s in ("start", "end"):
        assert (labels[s][:3000] == 0).all() and (labels[s][3000:] == 1).all()
    same, n = drop_small(scene, {"start": labels["start"], "end": labels["end"]}, 2)
    assert n == 2 and (same["start"] == labels["start"]).all()


def test_table_4p_s1155_only_faces_across_the_slide_in_both_states_give_a_slide_length():
    # A drawer's front (normal x, the slide) and its side (normal y) meeting at an edge. A side
    # point by the edge lands on the other state's front, whose normal faces the slide; the length
    # it gives is noise, and on table 4p s1155 such points went to the wrong drawer.
    from recon.parts.splitting import slide_lengths

    rng = np.random.default_rng(8)
    front = _plate([0.3, 0, 0], 0.15, 3000, rng, 0)
    side = _plate([0.225, 0.075, 0], 0.15, 3000, rng, 1)
    start = np.vstack([front, side])
    t = np.array([0.1, 0.0, 0.0])
    end = np.vstack([_plate([0.3, 0, 0], 0.15, 3000, rng, 0), _plate([0.225, 0.075, 0], 0.15, 3000, rng, 1)]) + t
    eye = {"start": start + [1.0, 0.5, 0.2], "end": end + [1.0, 0.5, 0.2]}
    scene = _scene(start, end, eyes=eye)
    length = slide_lengths(scene, "start", t, np.arange(len(start)))
    assert np.isfinite(length[:3000]).mean() > 0.9
    assert np.abs(length[:3000][np.isfinite(length[:3000])] - 0.1).max() < 0.002
    assert not np.isfinite(length[3000:]).any()
