import numpy as np
import pytest

from handviz.depth.classifier import FOREST_FILE, coarse_grid, pixel_forest
from handviz.depth.labels import HAND, LABEL_CLASSES
from handviz.depth.scenes import random_scene


def test_the_shipped_forest_is_small_and_finds_the_hand_of_a_scene():
    # the package ships it: it must stay under 10 MB
    assert FOREST_FILE.stat().st_size < 10e6
    forest = pixel_forest()
    assert forest.classes == LABEL_CLASSES
    scene = random_scene(np.random.default_rng([5, 0]), kind="frontal")
    depth, labels, intr = coarse_grid(scene.depth, scene.intrinsics, scene.labels)
    rows, cols = np.nonzero(depth > 0)
    shares = forest.predict(depth, rows, cols, intr.fx, intr.fy)
    np.testing.assert_allclose(shares.sum(axis=1), 1.0, atol=1e-5)
    called = shares.argmax(axis=1)
    hand = labels[rows, cols] == HAND
    assert (called[hand] == HAND).mean() > 0.8
    assert (labels[rows, cols][called == HAND] == HAND).mean() > 0.8


def test_the_second_stage_reads_the_first_stages_shares_and_says_so_without_them(tmp_path):
    from handviz.depth.classifier import CONTEXT_FOREST_FILE, PixelForest, context_forest
    from handviz.depth.segmentation import SegmentationParams, _Coarse

    # both stages ship with the package: together under 10 MB
    assert FOREST_FILE.stat().st_size + CONTEXT_FOREST_FILE.stat().st_size < 10e6
    second = context_forest()
    assert second.classes == LABEL_CLASSES and second.channels is not None
    assert set(second.channels.tolist()) <= set(range(-1, len(LABEL_CLASSES)))
    # it saves and loads as it was (the first stage's format, with the channels added)
    again = PixelForest.load(second.save(tmp_path / "second.npz"))
    np.testing.assert_array_equal(again.channels, second.channels)
    np.testing.assert_array_equal(again.offsets, second.offsets)
    assert pixel_forest().channels is None
    scene = random_scene(np.random.default_rng([5, 0]), kind="frontal")
    coarse = _Coarse(scene.depth, scene.intrinsics, SegmentationParams(context=False))
    rows, cols = np.nonzero(coarse.context_mask)
    assert len(rows) > 50
    fx, fy = scene.intrinsics.fx / coarse.s, scene.intrinsics.fy / coarse.s
    with pytest.raises(ValueError, match="first stage's shares"):
        second.predict(coarse.d, rows, cols, fx, fy)
    shares = second.predict(coarse.d, rows, cols, fx, fy, coarse.first_shares)
    np.testing.assert_allclose(shares.sum(axis=1), 1.0, atol=1e-5)
    # the shares it reads matter: without the first stage's (all zero) it answers otherwise
    blind = second.predict(coarse.d, rows, cols, fx, fy, np.zeros_like(coarse.first_shares))
    assert np.abs(blind - shares).max() > 0.2
    labels = scene.labels[:: coarse.s, :: coarse.s][rows, cols]
    assert (shares.argmax(axis=1)[labels == HAND] == HAND).mean() > 0.8


def _walked(forest, feats: np.ndarray) -> np.ndarray:
    """The forest's mean class shares from each pixel's features, one tree walk at a time in
    Python (float32 sums in the trees' order, as the compiled loop adds them)."""
    out = np.zeros((len(feats), len(forest.classes)), dtype=np.float32)
    for i, row in enumerate(feats):
        for root in forest.roots:
            node = root
            while forest.feature[node] >= 0:
                go_left = row[forest.feature[node]] <= forest.threshold[node]
                node = forest.left[node] if go_left else forest.right[node]
            out[i] += forest.value[node]
    return out / np.float32(len(forest.roots))


def test_both_stages_walk_their_trees_as_a_plain_walk_over_the_training_features():
    from handviz.depth.classifier import context_features, context_forest, features
    from handviz.depth.segmentation import SegmentationParams, _Coarse

    scene = random_scene(np.random.default_rng([5, 3]), kind="frontal")
    coarse = _Coarse(scene.depth, scene.intrinsics, SegmentationParams())
    d, (h, w) = coarse.d, coarse.d.shape
    fx, fy = scene.intrinsics.fx / coarse.s, scene.intrinsics.fy / coarse.s
    rows, cols = np.nonzero(d > 0)
    # pixels all over: by the image's edges (probes outside) and by pixels without reading
    pick = np.random.default_rng(0).choice(len(rows), 300, replace=False)
    rows, cols = rows[pick], cols[pick]
    assert rows.min() < 5 or cols.min() < 5 or rows.max() > h - 5 or cols.max() > w - 5
    first = pixel_forest()
    got = first.predict(d, rows, cols, fx, fy)
    want = _walked(first, features(d, rows, cols, fx, fy, first.offsets))
    assert got.tobytes() == want.tobytes()
    second = context_forest()
    shares = coarse.first_shares
    got = second.predict(d, rows, cols, fx, fy, shares)
    feats = context_features(d, shares, rows, cols, fx, fy, second.offsets, second.channels)
    assert got.tobytes() == _walked(second, feats).tobytes()


def test_a_forest_not_in_depth_first_order_is_refused():
    from dataclasses import replace

    forest = pixel_forest()
    # swap a split's children: the left child is no longer the next node
    k = int(np.flatnonzero(forest.feature >= 0)[0])
    left, right = forest.left.copy(), forest.right.copy()
    left[k], right[k] = right[k], left[k]
    with pytest.raises(ValueError, match="depth-first order"):
        replace(forest, left=left, right=right).predict(
            np.full((4, 4), 500.0, np.float32), np.array([1]), np.array([1]), 100.0, 100.0
        )
