"""The palm's orientation: Euler angles inside their ranges, exact where they exist."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from handviz.model.orientation import palm_angles, palm_angles_batch, palm_rotation
from handviz.model.parameters import LOWER, ORIENTATION, UPPER
from tests.conftest import random_poses

LO, HI = LOWER[ORIENTATION], UPPER[ORIENTATION]


def test_reachable_orientations_give_their_angles_back():
    for theta in random_poses(300, seed=5):
        rotation = palm_rotation(*theta[ORIENTATION])
        angles, gap = palm_angles(rotation)
        assert gap == 0.0
        assert np.all(angles >= LO) and np.all(angles <= HI)
        again = palm_rotation(*angles)
        assert (again.inv() * rotation).magnitude() < 1e-9  # the same rotation


def test_an_unreachable_orientation_goes_to_the_nearest_reachable_one():
    rng = np.random.default_rng(3)
    reachable = Rotation.from_euler(
        "zxy", rng.uniform(LO[[2, 0, 1]], HI[[2, 0, 1]], size=(8000, 3)), degrees=True
    )
    misses = 0
    for rotation in Rotation.random(30, random_state=1):
        angles, gap = palm_angles(rotation)
        assert np.all(angles >= LO) and np.all(angles <= HI)
        got = (palm_rotation(*angles).inv() * rotation).magnitude()
        assert abs(np.degrees(got) - gap) < 1e-6
        # no sampled reachable orientation is nearer than the one found (within 0.5 degrees)
        nearest = np.degrees((reachable.inv() * rotation).magnitude().min())
        misses += np.degrees(got) > nearest + 0.5
    assert misses == 0


def test_the_batch_form_gives_what_each_rotation_gives_alone():
    rotations = Rotation.concatenate(
        [
            Rotation.from_euler("zxy", random_poses(20, seed=8)[:, [5, 3, 4]], degrees=True),
            Rotation.random(4, random_state=7),  # some of these are unreachable
        ]
    )
    angles, gaps = palm_angles_batch(rotations)
    assert angles.shape == (24, 3) and gaps.shape == (24,)
    assert np.all(gaps[:20] == 0.0) and np.any(gaps[20:] > 0.0)
    for k in range(24):
        one, gap = palm_angles(rotations[k])
        np.testing.assert_allclose(angles[k], one, atol=1e-9)
        assert gaps[k] == gap


def test_orientations_at_the_lower_bounds_are_reachable_as_they_are():
    # the rest orientation (pitch 0) and roll -45 decompose with rounding just below the bound
    rng = np.random.default_rng(0)
    yaw, other = rng.uniform(-90, 90, 200), rng.uniform(0, 180, 200)
    for angles in (
        np.stack([yaw, np.zeros(200), other], -1),
        np.stack([yaw, other, np.full(200, -45.0)], -1),
    ):
        got, gaps = palm_angles_batch(palm_rotation(*angles.T))
        assert np.all(gaps == 0.0)  # found exactly, not by the search for the nearest
        np.testing.assert_allclose(got, angles, atol=1e-9)


def test_no_local_search_from_the_nearest_found_gets_nearer():
    from scipy.optimize import minimize

    rotations = Rotation.random(60, random_state=12)
    angles, gaps = palm_angles_batch(rotations)
    assert np.count_nonzero(gaps) > 20
    for k in np.flatnonzero(gaps):

        def gap(a, k=k):
            return np.degrees((palm_rotation(*a).inv() * rotations[k]).magnitude())

        polished = minimize(
            gap, angles[k], method="L-BFGS-B", bounds=list(zip(LO, HI, strict=True))
        )
        assert polished.fun > gaps[k] - 1e-6
