"""Part discovery: per-view inconsistent masks made consistent, mask-free discovery from motion, and the
path `twin reconstruct` takes by what the capture holds."""

import numpy as np
import pytest

from recon.discovery import part_labels_for
from recon.labels import score_labels
from recon.mask_consistency import drop_merged_masks, merge_unseen_together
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


@pytest.mark.slow
def test_no_masks_finds_the_moving_part_from_motion(make_capture):
    # A laptop's lid at the default capture size; the mask-free path is far from its targets on
    # multi-part objects (docs/part_discovery.md), this checks that the path itself works.
    size = {"views": 32, "resolution": 128, "test_views": 0}
    truth = part_labels_for(load_capture(make_capture("lp2_c", "laptop", 2, seed=0, **size), splits=("train",)))
    cap = load_capture(make_capture("lp2_n", "laptop", 2, seed=0, masks="none", **size), splits=("train",))
    pl = part_labels_for(cap)
    assert pl.source == "motion" and pl.n_parts == 2
    assert any("cannot be told apart" in n for n in pl.notes)
    acc = score_labels(pl.labels, truth.labels)["accuracy"]
    assert min(acc.values()) > 0.95, acc


def test_a_small_part_one_state_shows_is_joined_to_its_neighbour():
    from recon.mask_consistency import absorb_one_state_fragments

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
