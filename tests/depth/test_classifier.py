import numpy as np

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
