"""Inverse kinematics against forward kinematics: reach, bounds, free sets, errors, left hands."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from handviz import HandModel
from handviz.model.fingers import FINGER, FINGER_TABLE, FINGERTIPS, JOINT_NAMES
from handviz.model.ik import (
    PALM_PARAMETERS,
    IKError,
    default_free,
    place_palm,
    solve_ik,
)
from handviz.model.orientation import palm_angles
from handviz.model.parameters import (
    INDEX,
    LOWER,
    ORIENTATION,
    PARAMETER_NAMES,
    UPPER,
    ParameterError,
)
from tests.conftest import random_poses

RIGHT = HandModel()
LEFT = HandModel(side="left")
J = {name: i for i, name in enumerate(JOINT_NAMES)}


def _columns(finger) -> list[int]:
    return [INDEX[n] for n in finger.parameters]


def _finger_cases(n: int, seed: int, kind: str):
    """(target joint, target, start): a joint of a random pose, the start the same pose with
    that finger's three parameters from another random pose."""
    rng = np.random.default_rng(seed)
    poses, others = random_poses(n, seed), random_poses(n, seed + 1000)
    joints = RIGHT.forward_batch(poses)
    for k in range(n):
        finger = FINGER_TABLE[rng.integers(5)]
        names = finger.joint_names
        joint = names[-1] if kind == "tip" else names[rng.integers(1, len(names) - 1)]
        start = poses[k].copy()
        start[_columns(finger)] = others[k, _columns(finger)]
        yield joint, joints[k, J[joint]], start


@pytest.mark.parametrize("kind", ["tip", "pip or dip"])
def test_joints_of_random_poses_are_reached_from_other_random_poses(kind):
    reach = []
    for joint, target, start in _finger_cases(150, seed=21, kind=kind):
        result = solve_ik(RIGHT, {joint: target}, start)
        reach.append(result.reach[joint])
        assert np.all(result.theta >= LOWER) and np.all(result.theta <= UPPER)
        # the reach is the forward kinematics' distance, not the solver's own figure
        got = RIGHT.forward(result.theta).joints[joint]
        assert result.reach[joint] == pytest.approx(np.linalg.norm(got - target), abs=1e-9)
    assert np.mean(np.array(reach) < 1.0) >= 0.95


def test_five_fingertips_and_the_wrist_are_reached_from_other_random_poses():
    poses, starts = random_poses(40, seed=31), random_poses(40, seed=32)
    joints = RIGHT.forward_batch(poses)
    reach = []
    for k in range(len(poses)):
        targets = {n: joints[k, J[n]] for n in ("wrist", *FINGERTIPS)}
        result = solve_ik(RIGHT, targets, starts[k], move_hand=True)
        assert set(result.free) == set(PARAMETER_NAMES)  # the wrist moves the palm
        reach += list(result.reach.values())
    assert np.mean(np.array(reach) < 1.0) >= 0.95


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    start=st.integers(0, 10_000),
    joints=st.lists(st.sampled_from(JOINT_NAMES), min_size=1, max_size=6, unique=True),
    spread=st.sampled_from([10.0, 300.0, 3000.0]),
    move_hand=st.booleans(),
)
def test_poses_never_leave_the_ranges(start, joints, spread, move_hand):
    rng = np.random.default_rng(start)
    theta0 = random_poses(1, seed=start)[0]
    targets = {n: rng.normal(scale=spread, size=3) for n in joints}  # mostly out of reach
    result = solve_ik(RIGHT, targets, theta0, move_hand=move_hand)
    assert np.isfinite(result.theta).all()
    assert np.all(result.theta >= LOWER) and np.all(result.theta <= UPPER)
    fixed = [i for i, n in enumerate(PARAMETER_NAMES) if n not in result.free]
    np.testing.assert_array_equal(result.theta[fixed], theta0[fixed])


def test_free_holds_every_other_parameter_exactly():
    theta0 = random_poses(1, seed=4)[0]
    target = RIGHT.forward(random_poses(1, seed=5)[0]).joints["I_tip"]
    free = ["pip_I", "mcp_x_I", "yaw"]
    result = solve_ik(RIGHT, {"I_tip": target}, theta0, free=free)
    assert result.free == ("yaw", "mcp_x_I", "pip_I")  # in the seed's order
    others = [i for i, n in enumerate(PARAMETER_NAMES) if n not in free]
    np.testing.assert_array_equal(result.theta[others], theta0[others])
    assert not np.array_equal(result.theta, theta0)  # something did move


def test_the_default_free_set_is_the_fingers_that_carry_the_targets():
    assert default_free(["I_tip"]) == ("mcp_x_I", "mcp_z_I", "pip_I")
    assert default_free(["I_dip", "T_tip"]) == (
        "mcp_x_T",
        "mcp_z_T",
        "dip_T",
        *FINGER["I"].parameters,
    )
    assert default_free(["wrist"]) == PALM_PARAMETERS
    theta0 = random_poses(1, seed=6)[0]
    target = RIGHT.forward(random_poses(1, seed=7)[0]).joints["M_tip"]
    result = solve_ik(RIGHT, {"M_tip": target}, theta0)
    assert result.free == FINGER["M"].parameters
    moved = np.flatnonzero(result.theta != theta0)
    assert set(PARAMETER_NAMES[i] for i in moved) <= set(FINGER["M"].parameters)


def test_move_hand_frees_the_palm_only_when_the_finger_cannot_reach():
    theta0 = np.zeros(21)
    near = RIGHT.forward({"mcp_x_I": 40, "pip_I": 30}).joints["I_tip"]
    result = solve_ik(RIGHT, {"I_tip": near}, theta0, move_hand=True)
    assert result.free == FINGER["I"].parameters and result.reached
    np.testing.assert_array_equal(result.theta[:6], 0.0)  # the palm stayed
    far = near + np.array([0.0, 150.0, 0.0])  # beyond the stretched finger
    held = solve_ik(RIGHT, {"I_tip": far}, theta0)
    assert not held.reached and held.reach["I_tip"] > 100.0
    moved = solve_ik(RIGHT, {"I_tip": far}, theta0, move_hand=True)
    assert set(PALM_PARAMETERS) <= set(moved.free) and moved.reached
    assert moved.reach["I_tip"] < 0.01


def test_an_mcp_moves_only_with_the_hand():
    theta0 = random_poses(1, seed=8)[0]
    mcp = RIGHT.forward(theta0).joints["R_mcp"]
    target = mcp + [5.0, -3.0, 2.0]
    held = solve_ik(RIGHT, {"R_mcp": target}, theta0)
    np.testing.assert_array_equal(held.theta, theta0)  # no finger parameter moves an MCP
    assert held.converged and held.reach["R_mcp"] == pytest.approx(np.linalg.norm([5, -3, 2]))
    moved = solve_ik(RIGHT, {"R_mcp": target}, theta0, move_hand=True)
    assert moved.reach["R_mcp"] < 0.01


def _dense_best(theta0, finger, joint, target, n=30):
    """The nearest any pose on a dense grid of the finger's three parameters comes."""
    cols = _columns(finger)
    axes = [np.linspace(LOWER[c], UPPER[c], n) for c in cols]
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T
    poses = np.repeat(theta0[None], len(grid), axis=0)
    poses[:, cols] = grid
    return np.linalg.norm(RIGHT.forward_batch(poses)[:, J[joint]] - target, axis=1).min()


def test_unreachable_targets_get_the_best_reach_in_the_ranges():
    rng = np.random.default_rng(9)
    poses = random_poses(40, seed=10)
    for k in range(len(poses)):
        finger = FINGER_TABLE[k % 5]
        joint = finger.joint_names[1 + k % (len(finger.joint_names) - 1)]
        mcp = RIGHT.forward(poses[k]).joints[finger.joint_names[0]]
        target = mcp + rng.normal(size=3) * rng.uniform(60.0, 250.0)
        result = solve_ik(RIGHT, {joint: target}, poses[k])
        assert result.converged and np.all(result.theta >= LOWER) and np.all(result.theta <= UPPER)
        best = _dense_best(poses[k], finger, joint, target)
        assert result.reach[joint] <= best + 1e-6, (k, joint, result.reach[joint], best)


def test_a_far_target_in_reachable_direction_gets_the_finger_pointing_at_it():
    theta0 = random_poses(1, seed=12)[0]
    straight = theta0.copy()
    straight[_columns(FINGER["I"])] = [35.0, -12.0, 0.0]
    joints = RIGHT.forward(straight).joints
    direction = joints["I_tip"] - joints["I_mcp"]
    target = joints["I_mcp"] + 4.0 * direction  # three finger lengths beyond the tip
    result = solve_ik(RIGHT, {"I_tip": target}, theta0)
    got = RIGHT.forward(result.theta).joints
    pointing = got["I_tip"] - got["I_mcp"]
    cos = pointing @ direction / np.linalg.norm(pointing) / np.linalg.norm(direction)
    assert cos > np.cos(np.radians(0.5))
    np.testing.assert_allclose(result.theta[_columns(FINGER["I"])], [35.0, -12.0, 0.0], atol=0.5)


def test_weights_pull_towards_the_heavier_target():
    theta0 = np.zeros(21)
    tip = RIGHT.forward({"mcp_x_L": 30, "pip_L": 60}).joints["L_tip"]
    dip = RIGHT.forward({"mcp_x_L": 70, "pip_L": 10}).joints["L_dip"]  # another pose's DIP
    targets = {"L_tip": tip, "L_dip": dip}
    tip_heavy = solve_ik(RIGHT, targets, theta0, weights={"L_tip": 100.0})
    dip_heavy = solve_ik(RIGHT, targets, theta0, weights={"L_dip": 100.0})
    assert tip_heavy.reach["L_tip"] < dip_heavy.reach["L_tip"]
    assert dip_heavy.reach["L_dip"] < tip_heavy.reach["L_dip"]


def test_the_start_pose_takes_any_pose_shape():
    target = RIGHT.forward({"mcp_x_T": 30, "mcp_z_T": -40, "dip_T": 20}).joints["T_tip"]
    by_name = solve_ik(RIGHT, {"T_tip": target}, "fist")
    by_mapping = solve_ik(RIGHT, {"T_tip": target}, {"mcp_x_T": 60, "mcp_z_T": -5, "dip_T": 45})
    assert by_name.reached and by_mapping.reached
    np.testing.assert_array_equal(by_name.theta[6:9], by_mapping.theta[6:9])


def test_the_result_is_honest_about_iterations_and_convergence():
    theta0 = random_poses(1, seed=13)[0]
    joints = RIGHT.forward(theta0).joints
    already = solve_ik(RIGHT, {"I_tip": joints["I_tip"]}, theta0)
    assert (already.iterations, already.starts, already.converged) == (0, 1, True)
    np.testing.assert_array_equal(already.theta, theta0)

    start, goal = theta0.copy(), theta0.copy()
    start[_columns(FINGER["I"])] = [5.0, 0.0, 5.0]
    goal[_columns(FINGER["I"])] = [80.0, -20.0, 100.0]
    target = RIGHT.forward(goal).joints["I_tip"]
    cut = solve_ik(RIGHT, {"I_tip": target}, start, max_iterations=1, restarts=False)
    assert (cut.iterations, cut.starts, cut.converged, cut.reached) == (1, 1, False, False)
    full = solve_ik(RIGHT, {"I_tip": target}, start)
    assert full.converged and full.reached and full.iterations > 1
    assert full.reach["I_tip"] <= full.tolerance

    far = joints["I_mcp"] + [0.0, 0.0, -400.0]
    unreachable = solve_ik(RIGHT, {"I_tip": far}, theta0)
    # it stopped at the best reach (a stationary point), not at the iteration limit
    assert unreachable.converged and not unreachable.reached and unreachable.starts > 1


def test_the_result_serialises_for_a_rest_reply():
    target = RIGHT.forward("pointing").joints["I_tip"]
    result = solve_ik(RIGHT, {"I_tip": target}, "open hand")
    data = json.loads(json.dumps(result.as_dict()))
    assert set(data["theta"]) == set(PARAMETER_NAMES)
    assert data["reached"] is True and data["free"] == list(FINGER["I"].parameters)
    assert data["positions"]["I_tip"] == pytest.approx(list(target), abs=0.01)


def test_a_left_solve_is_the_mirrored_right_solve():
    poses, starts = random_poses(12, seed=15), random_poses(12, seed=16)
    for k in range(len(poses)):
        names = ("wrist", *FINGERTIPS) if k % 3 == 0 else ("I_tip", "R_dip")
        left_joints = LEFT.forward(poses[k]).joints
        targets = {n: left_joints[n] for n in names}
        start = starts[k] if k % 3 == 0 else poses[k].copy()
        if k % 3:
            for f in "IR":
                start[_columns(FINGER[f])] = starts[k, _columns(FINGER[f])]
        left = solve_ik(LEFT, targets, start, move_hand=True)
        x0 = start[0]
        mirrored = {n: [2 * x0 - p[0], p[1], p[2]] for n, p in targets.items()}
        right = solve_ik(RIGHT, mirrored, start, move_hand=True)
        expected = right.theta.copy()
        expected[0] = 2 * x0 - right.theta[0]
        np.testing.assert_allclose(left.theta, expected, atol=1e-9)
        assert left.reach == pytest.approx(right.reach, abs=1e-6)
        assert left.reached  # and the left hand's own kinematics put the joints there
        got = LEFT.forward(left.theta).joints
        for n in names:
            assert np.linalg.norm(got[n] - targets[n]) <= left.tolerance + 1e-9


BAD_TARGETS = [
    ({"I_tip": (0.0, float("nan"), 0.0)}, "'I_tip' has y = nan"),
    ({"wrist": (float("inf"), 0.0, 0.0)}, "'wrist' has x = inf"),
    ({"I_tp": (0.0, 0.0, 0.0)}, "unknown joint 'I_tp'"),
    ({}, "no targets"),
    ({"I_tip": (1.0, 2.0)}, "'I_tip' must be 3 numbers"),
    ({"I_tip": "up"}, "'I_tip' must be 3 numbers"),
    ([("I_tip", (0, 0, 0))], "targets must map joint names"),
]


@pytest.mark.parametrize("targets, message", BAD_TARGETS)
def test_bad_targets_are_errors_that_name_the_problem(targets, message):
    with pytest.raises(IKError, match=message.replace("(", r"\(")) as info:
        solve_ik(RIGHT, targets, "fist")
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"free": "pip_I"}, ParameterError, "free must be a list of parameter names"),
        ({"free": ["pip_I", "pip_X"]}, ParameterError, "unknown parameter 'pip_X' in free"),
        ({"free": []}, ParameterError, "free is empty"),
        ({"free": 7}, ParameterError, "free must be a list"),
        ({"weights": {"I_tip": -1.0}}, IKError, "weight of 'I_tip' must be positive"),
        ({"weights": {"M_tip": 2.0}}, IKError, "weight given for 'M_tip', which has no target"),
        ({"tolerance": 0.0}, ValueError, "tolerance must be a positive"),
        ({"tolerance": float("inf")}, ValueError, "tolerance must be a positive, finite"),
        ({"max_iterations": 0}, ValueError, "max_iterations must be a positive integer"),
    ],
)
def test_bad_options_are_errors_that_name_the_problem(kwargs, error, message):
    with pytest.raises(error, match=message):
        solve_ik(RIGHT, {"I_tip": (0.0, 150.0, 0.0)}, "fist", **kwargs)


def test_a_start_pose_out_of_range_is_an_error_naming_the_parameter():
    theta = np.zeros(21)
    theta[INDEX["pip_M"]] = 130.0
    with pytest.raises(ParameterError, match=r"start pose: parameter 'pip_M' = 130"):
        solve_ik(RIGHT, {"I_tip": (0.0, 150.0, 0.0)}, theta)
    with pytest.raises(ParameterError, match="unknown parameter name"):
        solve_ik(RIGHT, {"I_tip": (0.0, 150.0, 0.0)}, {"pip_Q": 3})


# -- the palm from a world rotation ---------------------------------------------------------------


@pytest.mark.parametrize("model", [RIGHT, LEFT], ids=["right", "left"])
def test_place_palm_sets_a_reachable_rotation_and_the_wrist_exactly(model):
    theta0 = random_poses(1, seed=17)[0]
    for target_pose in random_poses(20, seed=18):
        frame = model.forward(target_pose).frames["palm"]
        placed = place_palm(model, theta0, frame[:3, :3], position=(10.0, -20.0, -400.0))
        assert placed.gap_deg == 0.0
        got = model.forward(placed.theta).frames["palm"]
        np.testing.assert_allclose(got[:3, :3], frame[:3, :3], atol=1e-9)
        np.testing.assert_allclose(got[:3, 3], [10.0, -20.0, -400.0], atol=1e-9)
        np.testing.assert_array_equal(placed.theta[6:], theta0[6:])  # the fingers keep theirs


def test_place_palm_takes_an_unreachable_rotation_to_the_nearest_reachable_one():
    theta0 = random_poses(1, seed=19)[0]
    for rotation in Rotation.random(4, random_state=2):
        placed = place_palm(LEFT, theta0, rotation)
        assert np.all(placed.theta >= LOWER) and np.all(placed.theta <= UPPER)
        got = Rotation.from_matrix(LEFT.forward(placed.theta).frames["palm"][:3, :3])
        gap = np.degrees((got.inv() * rotation).magnitude())
        assert gap == pytest.approx(placed.gap_deg, abs=1e-6)
        mirror = np.diag([-1.0, 1.0, 1.0])  # the left palm's frame is S G S
        _, right_gap = palm_angles(mirror @ rotation.as_matrix() @ mirror)
        assert placed.gap_deg == pytest.approx(right_gap, abs=1e-6)
        np.testing.assert_array_equal(placed.theta[:3], theta0[:3])  # no position given


def test_place_palm_rejects_what_is_not_a_rotation_or_a_position():
    with pytest.raises(ValueError, match="proper rotation"):
        place_palm(RIGHT, "fist", np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="3x3 matrix"):
        place_palm(RIGHT, "fist", np.eye(4))
    with pytest.raises(ValueError, match="3x3 matrix"):
        place_palm(RIGHT, "fist", "upright")
    with pytest.raises(ParameterError, match="pose: parameter 'yaw'"):
        place_palm(RIGHT, {"yaw": 100.0}, np.eye(3))
    with pytest.raises(ValueError, match="position has z = nan"):
        place_palm(RIGHT, "fist", position=(0.0, 0.0, float("nan")))
    placed = place_palm(RIGHT, "fist", Rotation.identity())
    np.testing.assert_array_equal(placed.theta[ORIENTATION], 0.0)
