"""The segmentation's faster helpers against the library code each replaced, to the bit."""

import numpy as np
import pytest
from scipy import ndimage as ndi

from handviz.depth.segmentation import (
    _cross,
    _grown,
    _holes,
    _label,
    _label_sums,
    _mean3_of_mask,
    _median,
    _median3,
    _norms,
)

RNG = np.random.default_rng(12)


def _arrays(n: int = 300):
    """Random 1-D arrays of 1..40 values, some with ties (a few distinct values)."""
    for _ in range(n):
        x = RNG.normal(50.0, 20.0, RNG.integers(1, 41))
        yield np.round(x / 10) * 10 if RNG.random() < 0.3 else x


def test_median3_is_ndimages_median_filter_of_size_3():
    for x in _arrays():
        want = ndi.median_filter(x, size=3, mode="nearest")
        assert _median3(x).tobytes() == want.tobytes()


def test_median_is_numpys():
    for x in _arrays():
        assert np.float64(_median(x)).tobytes() == np.float64(np.median(x)).tobytes()


@pytest.mark.parametrize("density", [0.02, 0.2, 0.6])
def test_grown_is_a_binary_dilation_by_a_5x5_square(density):
    for _ in range(100):
        mask = RNG.random(RNG.integers(1, 30, 2)) < density
        want = ndi.binary_dilation(mask, np.ones((5, 5), dtype=bool))
        np.testing.assert_array_equal(_grown(mask), want)


def test_cross_is_numpys():
    for _ in range(200):
        a, b = RNG.normal(0, 100, 3), RNG.normal(0, 1, 3)
        assert _cross(a, b).tobytes() == np.cross(a, b).tobytes()


@pytest.mark.parametrize("density", [0.3, 0.5, 0.7, 0.9])
def test_holes_are_what_binary_fill_holes_fills(density):
    cross = ndi.generate_binary_structure(2, 1)
    for _ in range(100):
        mask = RNG.random(RNG.integers(1, 30, 2)) < density
        filled = ndi.binary_fill_holes(mask) & ~mask
        hv, hu, hole, n = _holes(mask)
        np.testing.assert_array_equal(np.stack([hv, hu]), np.stack(np.nonzero(filled)))
        # the same holes: the numbers split the pixels as the holes' own labelling does
        want, _ = ndi.label(filled, structure=cross)
        pairs = set(zip(hole.tolist(), want[hv, hu].tolist(), strict=True))
        assert len(pairs) == len(set(hole.tolist())) == len(set(want[hv, hu].tolist()))
        assert (hole >= 1).all() and (hole <= n).all()


@pytest.mark.parametrize("diagonal", [False, True])
def test_label_numbers_the_pieces_as_ndimage_does(diagonal):
    structure = ndi.generate_binary_structure(2, 2 if diagonal else 1)
    masks = [RNG.random(RNG.integers(1, 40, 2)) < RNG.random() for _ in range(400)]
    # the most pieces a mask can have (a checkerboard, odd sides), none, one, a blob's edges
    masks += [
        np.indices((7, 9)).sum(axis=0) % 2 == 0,
        np.zeros((3, 4), bool),
        np.ones((5, 2), bool),
    ]
    masks += [ndi.gaussian_filter(RNG.random((60, 80)), 3) > 0.5 for _ in range(20)]
    for mask in masks:
        want, n = ndi.label(mask, structure=structure)
        got, m = _label(mask, diagonal=diagonal)
        assert m == n and got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("diagonal", [False, True])
def test_label_sums_are_bincounts_and_the_boxes_find_objects(diagonal):
    for _ in range(200):
        shape = tuple(RNG.integers(1, 50, 2))
        mask = ndi.gaussian_filter(RNG.random(shape), 1.5) > 0.5
        # weights of magnitudes far apart: the sums' order shows
        weights = (RNG.random(shape) * 10.0 ** RNG.integers(-3, 6, shape)).astype(np.float32)
        labels, n = _label(mask, diagonal=diagonal)
        got, m, sums, boxes = _label_sums(mask, weights, diagonal=diagonal, boxes=True)
        np.testing.assert_array_equal(got, labels)
        want = np.bincount(labels.ravel(), weights=weights.ravel(), minlength=n + 1)
        assert m == n and sums[1:].tobytes() == want[1:].tobytes() and sums[0] == 0
        for k, (rows, cols) in enumerate(ndi.find_objects(labels), start=1):
            assert tuple(boxes[k]) == (rows.start, rows.stop - 1, cols.start, cols.stop - 1)


@pytest.mark.parametrize("density", [0.1, 0.5, 0.9])
def test_mean3_of_a_mask_is_ndimages_uniform_filter(density):
    for _ in range(200):
        mask = RNG.random(RNG.integers(1, 40, 2)) < density
        want = ndi.uniform_filter(mask.astype(np.float32), size=3, mode="constant")
        got = _mean3_of_mask(mask)
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes()


def test_norms_are_numpys():
    for _ in range(100):
        points = RNG.normal(0, 10.0 ** RNG.integers(-2, 4), (RNG.integers(1, 300), 3))
        assert _norms(points).tobytes() == np.linalg.norm(points, axis=1).tobytes()
