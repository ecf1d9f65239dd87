"""Left hands: the mirror image of the right hand in the same pose (spec, "Left hands")."""

from __future__ import annotations

from functools import reduce

import numpy as np
import pytest

from handviz import HandModel
from handviz.model.parameters import INDEX
from handviz.model.sdf import signed_distance
from tests.conftest import random_poses

LEFT = HandModel(side="left")
RIGHT = HandModel()


def _mirrored(points: np.ndarray, theta: np.ndarray) -> np.ndarray:
    out = np.array(points, dtype=float)
    out[..., 0] = 2.0 * theta[0] - out[..., 0]  # about the plane x = theta.x
    return out


def test_the_left_forward_kinematics_of_any_pose_is_the_right_mirrored():
    thetas = random_poses(200, seed=11)
    left, right = LEFT.forward_batch(thetas), RIGHT.forward_batch(thetas)
    for k in range(len(thetas)):
        np.testing.assert_allclose(left[k], _mirrored(right[k], thetas[k]), atol=1e-9)
    single = LEFT.forward(thetas[3])
    np.testing.assert_allclose(single.joint_array, left[3], atol=1e-9)
    # every left frame is a proper rigid motion and carries the left rest joints to the joints
    frames = LEFT.frames_batch(thetas)
    assert np.allclose(np.linalg.det(frames[..., :3, :3]), 1.0)
    rest = np.array(list(LEFT.rest_joints().values()))
    carrier = frames[:, RIGHT._k.joint_segment]
    from_frames = (carrier[..., :3, :3] @ rest[:, :, None])[..., 0] + carrier[..., :3, 3]
    np.testing.assert_allclose(from_frames, left, atol=1e-9)


def test_the_left_chain_multiplies_to_its_frames():
    theta = random_poses(1, seed=4)[0]
    frames = LEFT.forward(theta).frames
    for segment in LEFT.segment_names:
        chain = LEFT.chain(segment, theta)
        assert chain[0].name == "Sw" and chain[-1].name == "S"
        product = reduce(np.matmul, [f.matrix for f in chain])
        np.testing.assert_allclose(product, frames[segment], atol=1e-9)


def test_the_left_rest_pose_has_the_thumb_at_minus_x():
    rest = LEFT.rest_joints()
    xs = [rest[f"{f}_mcp"][0] for f in "LRMIT"]
    assert xs == sorted(xs, reverse=True)  # little at +x ... thumb at -x
    np.testing.assert_allclose(rest["T_tip"] * [-1, 1, 1], RIGHT.rest_joints()["T_tip"])


@pytest.mark.parametrize("finger, name", [("I", "mcp_z_I"), ("L", "mcp_z_L"), ("T", "mcp_z_T")])
def test_abduction_still_spreads_the_fingers_apart(finger, name):
    lo, hi = (-30.0, 0.0) if name != "mcp_z_L" else (0.0, 30.0)
    if name == "mcp_z_T":
        lo, hi = -90.0, 0.0
    spread = "hi" if name == "mcp_z_L" else "lo"
    for model in (LEFT, RIGHT):
        gaps = []
        for value in (lo, hi):
            theta = np.zeros(21)
            theta[INDEX[name]] = value
            joints = model.forward(theta).joints
            gaps.append(np.linalg.norm(joints[f"{finger}_tip"] - joints["M_tip"]))
        wide = gaps[0] if spread == "lo" else gaps[1]
        assert wide > min(gaps) + 5.0  # the spread end of the range is the wider one


def test_flexion_still_closes_the_fist_towards_the_palm():
    theta = np.zeros(21)
    theta[INDEX["pip_I"]] = 90.0
    for model in (LEFT, RIGHT):
        tip = model.forward(theta).joints["I_tip"]
        assert tip[2] > 30.0  # the palm faces +z: a flexed finger turns towards +z


def test_left_meshes_and_distances_are_the_mirror_images():
    theta = random_poses(1, seed=9)[0]
    left, right = LEFT.mesh(theta), RIGHT.mesh(theta)
    assert left.is_volume and left.volume == pytest.approx(right.volume)
    np.testing.assert_allclose(
        np.sort(left.vertices[:, 0]), np.sort(_mirrored(right.vertices, theta)[:, 0]), atol=1e-6
    )
    points = np.random.default_rng(0).normal(scale=50.0, size=(300, 3)) + theta[:3]
    d_left = signed_distance(points, LEFT.primitives(), LEFT.forward(theta).frame_array)
    d_right = signed_distance(
        _mirrored(points, theta), RIGHT.primitives(), RIGHT.forward(theta).frame_array
    )
    np.testing.assert_allclose(d_left, d_right, atol=1e-9)


def test_a_side_that_is_not_left_or_right_is_an_error():
    with pytest.raises(ValueError, match="side must be 'right' or 'left'"):
        HandModel(side="both")
    assert LEFT.with_scale(0.9).side == "left" and LEFT.with_side("right").side == "right"
