from functools import reduce

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from handviz.model import kinematics as K
from handviz.model.parameters import INDEX, LOWER, PARAMETER_NAMES, UPPER
from tests.conftest import random_poses

SEED_CHAINS = {
    "palm": "T8 T5 T6 T7",
    "I_proximal": "T8 T5 T6 T7 T4 T2 T3 T1",
    "I_middle": "T8 T5 T6 T7 T4 T2 T3 P3 P2 P1",
    "I_distal": "T8 T5 T6 T7 T4 T2 T3 P3 P2 N3 N2 N1",
    "T_distal": "T8 T5 T6 T7 T4 T2 T3 P3 P2 P1",
}


@pytest.mark.parametrize("segment,names", SEED_CHAINS.items())
def test_chain_has_the_seed_factor_names(model, segment, names):
    assert " ".join(f.name for f in model.chain(segment, {})) == names


@pytest.mark.parametrize("seed", range(5))
def test_every_rotation_factor_matches_scipy(model, seed):
    theta = random_poses(1, seed)[0]
    for segment in model.segment_names:
        for f in model.chain(segment, theta):
            if f.kind == "rotation":
                expected = Rotation.from_euler(f.axis, f.angle_deg, degrees=True).as_matrix()
                np.testing.assert_allclose(f.matrix[:3, :3], expected, atol=1e-12)
                np.testing.assert_array_equal(f.matrix[:3, 3], 0)
            else:
                np.testing.assert_array_equal(f.matrix[:3, :3], np.eye(3))


def test_factor_angles_come_from_the_right_parameters(model):
    theta = random_poses(1, 7)[0]
    chain = {f.name: f for f in model.chain("R_distal", theta)}
    assert chain["T5"].angle_deg == theta[INDEX["pitch"]]
    assert chain["T6"].angle_deg == theta[INDEX["yaw"]]
    assert chain["T7"].angle_deg == theta[INDEX["roll"]]
    assert chain["T2"].angle_deg == theta[INDEX["mcp_x_R"]]
    assert chain["T3"].angle_deg == theta[INDEX["mcp_z_R"]]
    assert chain["P2"].angle_deg == theta[INDEX["pip_R"]]
    assert chain["N2"].angle_deg == pytest.approx(theta[INDEX["pip_R"]] * 2 / 3)
    np.testing.assert_array_equal(chain["T8"].matrix[:3, 3], theta[:3])
    j = model.rest_joints()["R_mcp"]
    np.testing.assert_array_equal(chain["T4"].matrix[:3, 3], j)
    np.testing.assert_array_equal(chain["T1"].matrix[:3, 3] if "T1" in chain else -j, -j)


def test_palm_rotation_is_scipy_zxy(model):
    thetas = random_poses(200, 1)
    frames = model.frames_batch(thetas)
    rpy = thetas[:, [INDEX["roll"], INDEX["yaw"], INDEX["pitch"]]]
    expected = Rotation.from_euler("zxy", rpy, degrees=True).as_matrix()
    np.testing.assert_allclose(frames[:, 0, :3, :3], expected, atol=1e-12)
    np.testing.assert_allclose(frames[:, 0, :3, 3], thetas[:, :3])


def test_frames_are_the_product_of_the_factors(model):
    thetas = random_poses(30, 2)
    frames = model.frames_batch(thetas)
    for i, theta in enumerate(thetas):
        for s, segment in enumerate(model.segment_names):
            product = reduce(np.matmul, [f.matrix for f in model.chain(segment, theta)])
            np.testing.assert_allclose(frames[i, s], product, atol=1e-9)


def test_batch_equals_single(model):
    thetas = random_poses(50, 3)
    batch = model.forward_batch(thetas)
    for i, theta in enumerate(thetas):
        pose = model.forward(theta)
        np.testing.assert_allclose(batch[i], pose.joint_array, atol=1e-9)
        for k, name in enumerate(model.joint_names):
            np.testing.assert_allclose(pose.joints[name], batch[i, k], atol=1e-9)


def test_batch_of_strided_poses_on_a_scaled_hand_equals_the_frames_path(model):
    # a non-contiguous view of many poses, and other bone lengths than the default ones
    wide = np.zeros((5000, 42))
    wide[:, ::2] = random_poses(5000, 4)
    thetas = wide[:, ::2]
    scaled = model.with_scale(1.17)
    batch = scaled.forward_batch(thetas)
    frames = scaled.frames_batch(thetas)
    np.testing.assert_allclose(batch, K.joints_from_frames(frames, scaled._k), atol=1e-9)
    assert not np.allclose(batch, model.forward_batch(thetas), atol=1.0)


def test_rest_pose_is_identity(model):
    pose = model.forward({})
    for frame in pose.frames.values():
        np.testing.assert_allclose(frame, np.eye(4), atol=1e-15)
    for name, p in model.rest_joints().items():
        np.testing.assert_allclose(pose.joints[name], p)


def test_rest_geometry_facts(model):
    rest = model.rest_joints()
    assert len(rest) == 20 and list(rest) == list(model.joint_names)
    np.testing.assert_array_equal(rest["wrist"], 0)
    xs = [rest[f"{f}_mcp"][0] for f in "LRMIT"]
    assert xs == sorted(xs), "little, ring, middle, index, thumb along +x"
    for f, joints in {"T": "mcp dip tip", "I": "mcp pip dip tip", "L": "mcp pip dip tip"}.items():
        pts = np.array([rest[f"{f}_{j}"] for j in joints.split()])
        np.testing.assert_allclose(
            pts[:, [0, 2]], np.repeat(pts[:1, [0, 2]], len(pts), 0)
        )  # one line parallel to y
        assert np.all(np.diff(pts[:, 1]) > 0)
    assert rest["I_mcp"][1] == rest["M_mcp"][1] == rest["R_mcp"][1] > rest["L_mcp"][1]


def _bones(joints):
    out = []
    for f, names in (
        ("T", ["mcp", "dip", "tip"]),
        *((f, ["mcp", "pip", "dip", "tip"]) for f in "IMRL"),
    ):
        pts = np.stack([joints[..., list_index(f, n), :] for n in names], axis=-2)
        out.append(np.linalg.norm(np.diff(pts, axis=-2), axis=-1))
    return np.concatenate(out, axis=-1)


def list_index(f, n):
    from handviz.model.geometry import JOINT_NAMES

    return JOINT_NAMES.index(f"{f}_{n}")


def test_bone_lengths_do_not_change_with_pose(model):
    rest = np.array(list(model.rest_joints().values()))
    joints = model.forward_batch(random_poses(500, 5))
    np.testing.assert_allclose(_bones(joints), np.broadcast_to(_bones(rest), (500, 14)), atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(arrays(float, 21, elements=st.floats(0, 1)))
def test_frames_stay_rigid_over_the_whole_range(model, u):
    lo = np.where(np.isfinite(LOWER), LOWER, -2000)
    hi = np.where(np.isfinite(UPPER), UPPER, 2000)
    theta = lo + u * (hi - lo)
    pose = model.forward(theta)
    rot = pose.frame_array[:, :3, :3]
    np.testing.assert_allclose(
        rot @ rot.transpose(0, 2, 1), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)
    np.testing.assert_array_equal(pose.frame_array[:, 3], np.broadcast_to([0, 0, 0, 1], (15, 4)))
    assert np.isfinite(pose.joint_array).all()


@pytest.mark.parametrize("finger", "TIMRL")
@pytest.mark.parametrize("kind", ["mcp_x", "pip"])
def test_positive_flexion_moves_the_tip_to_the_palm_side(model, finger, kind):
    name = f"{kind}_{finger}" if not (finger == "T" and kind == "pip") else "dip_T"
    tip = f"{finger}_tip"
    rest = model.forward({}).joints[tip]
    for angle in (10, 45, 80):
        bent = model.forward({name: angle}).joints[tip]
        assert bent[2] > rest[2] + 1.0, f"{name}={angle} should move {tip} towards +z"


def test_extreme_abduction_spreads_every_finger_from_the_middle(model):
    rest = model.forward({}).joints
    neighbours = {"T": "I", "I": "M", "R": "M", "L": "R"}
    ranges = {"T": -90, "I": -30, "R": 25, "L": 30}
    for f, value in ranges.items():
        spread = model.forward({f"mcp_z_{f}": value}).joints
        n = neighbours[f]
        d_rest = np.linalg.norm(rest[f"{f}_tip"] - rest[f"{n}_tip"])
        d_spread = np.linalg.norm(spread[f"{f}_tip"] - spread[f"{n}_tip"])
        assert d_spread > d_rest + 5.0, f"mcp_z_{f}={value} must spread {f} away from {n}"
    # the middle finger's own range is symmetric: both ends move its tip sideways
    for value in (-5, 5):
        moved = model.forward({"mcp_z_M": value}).joints["M_tip"]
        assert abs(moved[0] - rest["M_tip"][0]) > 5 * 0.8


@pytest.mark.parametrize("finger", "IMRL")
def test_dip_follows_two_thirds_of_pip(model, finger):
    pip = 75.0
    pose = model.forward({f"pip_{finger}": pip})
    j = pose.joints
    middle = j[f"{finger}_dip"] - j[f"{finger}_pip"]
    distal = j[f"{finger}_tip"] - j[f"{finger}_dip"]
    angle = np.degrees(np.arccos(middle @ distal / np.linalg.norm(middle) / np.linalg.norm(distal)))
    assert angle == pytest.approx(pip * 2 / 3, abs=1e-9)


def test_thumb_ip_is_its_own_parameter(model):
    j = model.forward({"dip_T": 60}).joints
    prox = j["T_dip"] - j["T_mcp"]
    dist = j["T_tip"] - j["T_dip"]
    angle = np.degrees(np.arccos(prox @ dist / np.linalg.norm(prox) / np.linalg.norm(dist)))
    assert angle == pytest.approx(60, abs=1e-9)


def test_forward_errors_and_clamp(model):
    with pytest.raises(ValueError, match="'pip_I' = 130"):
        model.forward({"pip_I": 130})
    pose = model.forward({"pip_I": 130, "mcp_z_R": -4}, clamp=True)
    assert pose.clamped == ["pip_I", "mcp_z_R"]  # seed order
    assert pose.theta_dict["pip_I"] == 120 and pose.theta_dict["mcp_z_R"] == 0
    with pytest.raises(ValueError, match="unknown"):
        model.forward({"wrist_x": 1})
    with pytest.raises(ValueError, match=r"'yaw' \(pose 1\)"):
        bad = np.zeros((2, 21))
        bad[1, INDEX["yaw"]] = np.nan
        model.forward_batch(bad)
    assert model.forward_batch(np.zeros((0, 21))).shape == (0, 20, 3)


def test_sequence_and_mapping_give_the_same_pose(model):
    theta = random_poses(1, 9)[0]
    a = model.forward(theta.tolist()).joint_array
    b = model.forward(dict(zip(PARAMETER_NAMES, theta, strict=True))).joint_array
    np.testing.assert_array_equal(a, b)
