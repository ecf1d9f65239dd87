"""The fine stage of segmentation (handviz.depth.fine): the hand's pixels checked one by one."""

from dataclasses import replace

import numpy as np
import pytest

from handviz.depth.classifier import FOREST_FILE, PixelForest
from handviz.depth.fine import FINE_CHANNELS, FINE_FOREST_FILE, fine_forest, fine_mask, fine_window
from handviz.depth.scenes import random_scenes
from handviz.depth.segmentation import SegmentationParams, _Coarse, segment_hand


def test_the_window_holds_the_hand_and_a_ring_at_its_depth():
    depth = np.zeros((120, 160), dtype=np.float32)
    depth[30:90, 40:120] = 500.0  # a surface at the hand's depth
    depth[30:90, 100:120] = 700.0  # ... and, beside the hand, one far behind it
    crop = np.zeros((20, 20), dtype=bool)
    crop[:, :] = True  # the hand: rows 50..69, columns 60..79
    fx = 500.0  # 10 mm at 500 mm is 10 px
    win, d, m, region = fine_window(depth, crop, (50, 60), fx, ring_mm=10.0, gate_mm=40.0)
    assert m.sum() == 400 and d.dtype == np.float32
    full = np.zeros(depth.shape, dtype=bool)
    full[win] = region
    assert full[50:70, 60:80].all()  # the hand itself
    assert full[45, 65] and full[60, 55]  # the ring: 5 px away, at its depth
    assert not full[35, 65] and not full[60, 45]  # 15 px away: beyond the ring
    assert not full[60, 100]  # within the ring, but 200 mm behind: not the hand's
    assert not full[20, 65]  # no reading


def _stub(hand_share: float) -> PixelForest:
    """A one-leaf forest that gives every pixel this hand share."""
    return PixelForest(
        offsets=np.zeros((1, 4), dtype=np.float32),
        feature=np.array([-1], dtype=np.int32),
        threshold=np.zeros(1, dtype=np.float32),
        left=np.array([-1], dtype=np.int32),
        right=np.array([-1], dtype=np.int32),
        value=np.array([[1 - hand_share, hand_share]], dtype=np.float32),
        roots=np.array([0], dtype=np.int32),
        classes=("other", "hand"),
        channels=np.array([0], dtype=np.int32),
    )


@pytest.fixture(scope="module")
def scene_and_coarse():
    scene = next(iter(random_scenes(1, 3, kind="frontal")))
    frame = scene.frame()
    p = SegmentationParams(fine=False)
    hand = segment_hand(frame, p)
    return frame, _Coarse(frame.depth, frame.intrinsics, p), hand, p


def test_the_forest_decides_which_pixels_stay_and_which_join(scene_and_coarse):
    frame, coarse, hand, p = scene_and_coarse
    intr = frame.intrinsics
    corner = hand.bbox[1], hand.bbox[0]
    crop = hand.crop_depth > 0
    args = (frame.depth, intr.fx, intr.fy, crop, corner, coarse, p.fine_ring_mm, p.fine_gate_mm)
    win, region_d, m, region = fine_window(
        frame.depth, crop, corner, intr.fx, p.fine_ring_mm, p.fine_gate_mm
    )
    # sure it is all hand: the hand and its ring, but for crumbs of the ring that do not touch it
    _, keep, prob = fine_mask(*args, p.fine_budget, 0.3, 0.5, forest=_stub(0.9))
    assert keep[m].all() and not keep[~region].any()
    assert keep.sum() > m.sum() + 0.9 * (region & ~m).sum()
    assert np.allclose(prob[region], 0.9)
    # unsure (0.4): the coarse hand's pixels stay (>= 0.3), the ring's do not join (< 0.5)
    _, keep, _ = fine_mask(*args, p.fine_budget, 0.3, 0.5, forest=_stub(0.4))
    np.testing.assert_array_equal(keep, m)
    # sure it is not: nothing
    _, keep, _ = fine_mask(*args, p.fine_budget, 0.3, 0.5, forest=_stub(0.1))
    assert not keep.any()


def test_a_forest_that_keeps_too_little_leaves_the_coarse_hand(scene_and_coarse, monkeypatch):
    import handviz.depth.fine as fine

    frame, _, coarse_hand, p = scene_and_coarse
    monkeypatch.setattr(fine, "fine_forest", lambda: _stub(0.1))
    hand = segment_hand(frame, replace(p, fine=True))
    np.testing.assert_array_equal(hand.mask, coarse_hand.mask)
    assert hand.info["fine"].startswith("the coarse hand (0 of its")


def test_the_shipped_fine_forest_reads_the_depth_and_the_channels():
    # all three forests ship with the package: together under 10 MB
    shipped = list(FOREST_FILE.parent.glob("pixel_forest*.npz"))
    assert len(shipped) == 3 and sum(f.stat().st_size for f in shipped) < 10e6
    assert FINE_FOREST_FILE.is_file()
    forest = fine_forest()
    assert forest.classes == ("other", "hand")
    assert set(forest.channels.tolist()) <= set(range(-1, len(FINE_CHANNELS)))
    assert (forest.channels == -1).any() and (forest.channels >= 0).any()


def test_the_fine_stage_takes_held_objects_out_of_the_hand():
    # held objects the coarse cells mix with the fingers: over a few such scenes, the fine
    # stage's hands hold more of the hand and less of the rest (scenes no forest was trained on)
    with_fine, without = [], []
    for k, scene in enumerate(random_scenes(12, 21, kind="held_object")):
        frame = scene.frame(k)
        hand = scene.target & (scene.depth > 0)
        for params, out in ((SegmentationParams(), with_fine),
                            (SegmentationParams(fine=False), without)):  # fmt: skip
            try:
                mask = segment_hand(frame, params).mask
            except ValueError:
                mask = np.zeros_like(hand)
            hit = (mask & hand).sum()
            out.append((hit / max(hand.sum(), 1), hit / max(mask.sum(), 1)))
    recall, precision = np.mean(with_fine, axis=0)
    recall0, precision0 = np.mean(without, axis=0)
    assert precision > precision0 + 0.03
    assert recall > recall0 - 0.02


def test_what_may_leave_the_hand_depends_on_what_touches_it(scene_and_coarse, monkeypatch):
    # A fine forest that would take the hand's tip half away: something touching the hand in
    # depth (a held object) lets it, at the held object's bar (fine_held_share); something
    # touching it in the image only (a torso far behind) lets it trim only the last
    # fine_wrist_mm before the wrist; nothing touching it: only the ring is read.
    import handviz.depth.segmentation as segmentation

    frame, coarse, hand, p = scene_and_coarse
    p = replace(p, fine=True)
    asked = []
    cv, cu = np.nonzero(hand.crop_depth > 0)
    along = (hand.points - hand.info["wrist"]) @ hand.info["axis"]
    tip_half = along > np.median(along)
    near_wrist = along < p.fine_wrist_mm
    assert near_wrist.any() and (~near_wrist & ~tip_half).any()

    def fine_mask(depth, fx, fy, crop, corner, coarse, ring, gate, budget, keep_share, add):
        asked.append(keep_share)
        win = (
            slice(corner[0], corner[0] + crop.shape[0]),
            slice(corner[1], corner[1] + crop.shape[1]),
        )
        keep = crop.copy()
        if keep_share > 0:  # the tip half and the pixels next to the wrist leave
            keep[cv[tip_half | near_wrist], cu[tip_half | near_wrist]] = False
        return win, keep, keep.astype(np.float32)

    monkeypatch.setattr(segmentation, "fine_mask", fine_mask)
    held = segmentation._checked(frame, coarse, hand, (True, True), p)
    beside = segmentation._checked(frame, coarse, hand, (True, False), p)
    alone = segmentation._checked(frame, coarse, hand, (False, False), p)
    assert asked == [p.fine_held_share, p.fine_keep_share, 0.0]
    assert held.n_points == (~tip_half & ~near_wrist).sum()
    assert beside.n_points == (~near_wrist).sum()
    assert alone.n_points == hand.n_points
