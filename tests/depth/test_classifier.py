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
