"""The teaching view's numbers: each intermediate placement is a partial product of the chain."""

from functools import reduce

import numpy as np
import pytest

from handviz.model.geometry import SEGMENT_NAMES
from handviz.viewer.teaching import (
    chain_steps,
    describe_step,
    factor_path,
    segment_points,
)
from tests.conftest import random_poses


def _product(matrices):
    return reduce(np.matmul, matrices, np.eye(4))


def test_index_middle_chain_has_the_seeds_names(model):
    chain = model.chain("I_middle", np.zeros(21))
    assert [f.name for f in chain] == "T8 T5 T6 T7 T4 T2 T3 P3 P2 P1".split()
    steps = chain_steps(chain, np.zeros(3))
    # applied right to left: first P1, then P2, ..., last T8
    assert [s.factor.name for s in steps[1:]] == "P1 P2 P3 T3 T2 T4 T7 T6 T5 T8".split()


@pytest.mark.parametrize("segment", SEGMENT_NAMES)
def test_every_step_is_the_partial_product_and_the_last_is_the_world(model, segment):
    for theta in random_poses(3, seed=SEGMENT_NAMES.index(segment)):
        chain = model.chain(segment, theta)
        n = len(chain)
        world = model.forward(theta).frames[segment]
        for name, rest_point in segment_points(model, segment).items():
            steps = chain_steps(chain, rest_point)
            assert len(steps) == n + 1
            p = np.append(rest_point, 1.0)
            np.testing.assert_array_equal(steps[0].point, rest_point)
            for k, step in enumerate(steps):
                partial = _product([f.matrix for f in chain[n - k :]])
                np.testing.assert_allclose(step.partial, partial, atol=1e-9)
                np.testing.assert_allclose(step.point, (partial @ p)[:3], atol=1e-9)
                if k:
                    assert step.factor is chain[n - k]
                    # the frame the factor acts in, times what has been applied, is the world
                    np.testing.assert_allclose(step.frame_in_world @ step.partial, world, atol=1e-9)
            # the last placement is where forward kinematics puts the point
            np.testing.assert_allclose(steps[-1].point, (world @ p)[:3], atol=1e-9, err_msg=name)


def test_rotation_turns_about_the_joint_frame_at_the_origin(model):
    theta = np.zeros(21)
    theta[11] = 90.0  # pip_I
    chain = model.chain("I_middle", theta)
    tip = segment_points(model, "I_middle")["distal end (I_dip)"]
    steps = chain_steps(chain, tip)
    # P1 = Tr(-m) puts the PIP joint at the origin: the DIP is then Lm straight above it
    m = model.rest_joints()["I_pip"]
    np.testing.assert_allclose(steps[1].point, tip - m)
    # P2 = Rx(90 deg) turns +y towards +z (towards the palm side)
    length = np.linalg.norm(tip - m)
    np.testing.assert_allclose(steps[2].point, [0.0, 0.0, length], atol=1e-9)
    # the path of that step is an arc about the x axis: constant distance from it
    path = factor_path(steps[2].factor, steps[1].point)
    np.testing.assert_allclose(path[0], steps[1].point)
    np.testing.assert_allclose(path[-1], steps[2].point, atol=1e-9)
    np.testing.assert_allclose(np.hypot(path[:, 1], path[:, 2]), length)
    # the posed I_pip frame (factors left of P2) sits at the posed PIP joint
    posed_pip = model.forward(theta).joints["I_pip"]
    np.testing.assert_allclose(steps[2].frame_in_world[:3, 3], posed_pip, atol=1e-9)


def test_translation_path_is_straight(model):
    chain = model.chain("I_proximal", {"x": 40, "y": -20, "z": -300})
    steps = chain_steps(chain, np.array([30.0, 100.0, 0.0]))
    last = steps[-1]
    assert last.factor.name == "T8"
    path = factor_path(last.factor, steps[-2].point)
    np.testing.assert_allclose(path[-1] - path[0], [40.0, -20.0, -300.0])
    steps_along = np.diff(path, axis=0)
    np.testing.assert_allclose(steps_along, np.tile(steps_along[0], (len(steps_along), 1)))


def test_panel_text_names_the_factors_and_shows_their_numbers(model):
    theta = np.zeros(21)
    theta[11] = 30.0
    chain = model.chain("I_middle", theta)
    steps = chain_steps(chain, segment_points(model, "I_middle")["centre"])
    text = describe_step("I_middle", "centre", steps, 2)
    assert "T8 T5 T6 T7 T4 T2 T3 P3 **[P2]** P1" in text.replace("_", "")
    assert "P2 = Rx(pip_I)" in text and "30.0°" in text
    # the current factor's matrix, to three decimals: cos 30 and sin 30
    assert "0.866" in text and "-0.500" in text
    p = steps[2].point
    assert f"p2 = ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) mm" in text


def test_the_whole_product_maps_rest_coordinates_to_the_world(model):
    theta = np.zeros(21)
    theta[:3] = (-111.8, -99.2, -705.1)
    theta[11] = 40.0
    chain = model.chain("I_middle", theta)
    steps = chain_steps(chain, segment_points(model, "I_middle")["centre"])
    pip = model.rest_joints()["I_pip"]
    text = describe_step("I_middle", "centre", steps, len(chain), ("I_pip", pip))
    assert "maps rest-pose coordinates to world coordinates" in text
    assert "world frame" not in text
    t = steps[-1].partial[:3, 3]
    assert f"Its translation ({t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f}) mm" in text
    # the segment's joint goes where forward kinematics puts it, not to that translation
    posed = model.forward(theta).joints["I_pip"]
    assert f"**({posed[0]:.1f}, {posed[1]:.1f}, {posed[2]:.1f}) mm**" in text
    assert not np.allclose(posed, t, atol=1.0)
