"""POST /ik (issue 13): the model's solve_ik over HTTP, for either hand; every bad request a 422
with a stable code naming the joint or parameter."""

from __future__ import annotations

import numpy as np
import pytest

from handviz import HandModel
from handviz.api.schemas import IKRequest, IKResponse
from handviz.model import JOINT_NAMES, PARAMETER_NAMES
from handviz.model.fingers import FINGER_TABLE, FINGERTIPS
from handviz.model.ik import IKError, solve_ik
from handviz.model.parameters import INDEX, LOWER, UPPER
from tests.conftest import random_poses

RIGHT, LEFT = HandModel(), HandModel(side="left")
HANDS = {"right": RIGHT, "left": LEFT}
J = {name: i for i, name in enumerate(JOINT_NAMES)}


def post_ik(client, **body) -> dict:
    r = client.post("/ik", json=body)
    assert r.status_code == 200, r.text
    answer = r.json()
    IKResponse.model_validate(answer)  # the documented response schema
    return answer


def theta_of(answer: dict) -> np.ndarray:
    assert list(answer["theta"]) == list(PARAMETER_NAMES)
    return np.array([answer["theta"][n] for n in PARAMETER_NAMES])


def assert_is_the_solve(answer: dict, result, hand: HandModel) -> None:
    """The answer is ``result`` (solve_ik's), its joints the model's in that pose."""
    np.testing.assert_array_equal(theta_of(answer), result.theta)
    assert answer["reach_mm"].keys() == result.reach.keys()
    for name, d in result.reach.items():
        assert answer["reach_mm"][name] == pytest.approx(d, abs=1e-9)
    assert (answer["converged"], answer["reached"]) == (result.converged, result.reached)
    assert answer["iterations"] == result.iterations and answer["free"] == list(result.free)
    assert list(answer["joints"]) == list(JOINT_NAMES)
    joints = np.array([answer["joints"][n] for n in JOINT_NAMES])
    np.testing.assert_allclose(joints, hand.forward(result.theta).joint_array, rtol=0, atol=1e-9)


def random_cases(n: int, seed: int):
    """Varied requests (one finger, several fingers, the wrist, free sets, move_hand, weights,
    a preset start) and the solve_ik keyword arguments they mean."""
    rng = np.random.default_rng(seed)
    poses, starts = random_poses(n, seed), random_poses(n, seed + 1)
    for k in range(n):
        joints = RIGHT.forward(poses[k]).joint_array
        names = list(rng.choice(JOINT_NAMES, size=int(rng.integers(1, 4)), replace=False))
        targets = {name: joints[J[name]].tolist() for name in names}
        body: dict = {"targets": targets, "theta": starts[k].tolist()}
        if k % 4 == 1:
            body["move_hand"] = True
        if k % 4 == 2:
            body["free"] = ["yaw", "pitch", *FINGER_TABLE[k % 5].parameters]
        if k % 4 == 3:
            body["weights"] = {names[0]: 2.5}
            body["theta"] = "pinch"
        yield body


@pytest.mark.parametrize("side", ["right", "left"])
def test_ik_is_the_models_solve(client, side):
    hand = HANDS[side]
    for body in random_cases(12, seed=50 if side == "right" else 60):
        answer = post_ik(client, **body, side=side)
        result = solve_ik(
            hand,
            body["targets"],
            body["theta"],
            weights=body.get("weights"),
            free=body.get("free"),
            move_hand=body.get("move_hand", False),
        )
        assert_is_the_solve(answer, result, hand)


def test_the_default_start_is_the_rest_pose_and_the_default_hand_right(client):
    target = RIGHT.forward({"mcp_x_M": 30, "pip_M": 60}).joints["M_tip"].tolist()
    answer = post_ik(client, targets={"M_tip": target})
    assert_is_the_solve(answer, solve_ik(RIGHT, {"M_tip": target}, np.zeros(21)), RIGHT)
    assert answer["reached"] and answer["free"] == list(FINGER_TABLE[2].parameters)
    assert post_ik(client, targets={"M_tip": target}, theta={}, side="right") == answer


def test_joints_of_random_poses_are_reached_from_other_random_poses(client):
    poses, starts = random_poses(40, 70), random_poses(40, 71)
    rng = np.random.default_rng(72)
    reach = []
    for k in range(len(poses)):
        finger = FINGER_TABLE[rng.integers(5)]
        target = RIGHT.forward(poses[k]).joints[finger.tip]
        start = poses[k].copy()  # the same pose, the finger's three parameters from another
        cols = [INDEX[n] for n in finger.parameters]
        start[cols] = starts[k, cols]
        answer = post_ik(client, targets={finger.tip: target.tolist()}, theta=start.tolist())
        theta = theta_of(answer)
        assert np.all(theta >= LOWER) and np.all(theta <= UPPER)
        got = np.array(answer["joints"][finger.tip])
        # the reach is the distance of the answer's own joint from its target
        assert answer["reach_mm"][finger.tip] == pytest.approx(
            np.linalg.norm(got - target), abs=1e-9
        )
        reach.append(answer["reach_mm"][finger.tip])
    assert np.mean(np.array(reach) < 1.0) >= 0.9, sorted(reach)[-5:]


def test_five_fingertips_and_the_wrist_of_a_random_pose_are_reached(client):
    poses, starts = random_poses(6, 73), random_poses(6, 74)
    reached = 0
    for pose, start in zip(poses, starts, strict=True):
        joints = RIGHT.forward(pose).joints
        targets = {n: joints[n].tolist() for n in ("wrist", *FINGERTIPS)}
        answer = post_ik(client, targets=targets, theta=start.tolist(), move_hand=True)
        assert set(answer["free"]) == set(PARAMETER_NAMES)  # the wrist frees the palm
        reached += max(answer["reach_mm"].values()) < 1.0
    assert reached >= 5


def test_a_left_hand_solves_the_mirror_image_problem(client):
    """Mirrored about the start's wrist plane, a left hand's targets give the right hand's pose."""
    pose, other = random_poses(2, 75)
    pose[3:6] = 0.0  # the rest orientation: the index tip well on the thumb's side of the wrist
    joints = RIGHT.forward(pose).joints
    start = pose.copy()  # the fingers with targets from another pose
    for finger in ("I", "T", "R"):
        cols = [INDEX[n] for n in FINGER_TABLE["TIMRL".index(finger)].parameters]
        start[cols] = other[cols]
    targets = {n: joints[n] for n in ("I_tip", "T_tip", "R_dip")}
    mirrored = {n: [2 * start[0] - p[0], p[1], p[2]] for n, p in targets.items()}
    body = {"theta": start.tolist()}
    right = post_ik(client, targets={n: p.tolist() for n, p in targets.items()}, **body)
    left = post_ik(client, targets=mirrored, **body, side="left")
    np.testing.assert_allclose(theta_of(left), theta_of(right), rtol=0, atol=1e-9)
    assert left["reach_mm"] == pytest.approx(right["reach_mm"], abs=1e-9)
    for name, p in left["joints"].items():
        q = right["joints"][name]
        assert p == pytest.approx([2 * start[0] - q[0], q[1], q[2]], abs=1e-9)
    # the right hand's targets are not the left hand's: the index tip is on the other side
    wrong = post_ik(client, targets={"I_tip": targets["I_tip"].tolist()}, **body, side="left")
    assert right["reached"] and wrong["reach_mm"]["I_tip"] > 10.0


def test_a_scaled_hand_with_a_preset_start(client):
    hand = HandModel().with_scale(1.2)
    target = hand.forward({"pip_I": 80, "mcp_x_I": 20}).joints["I_tip"].tolist()
    answer = post_ik(client, targets={"I_tip": target}, theta="fist", scale=1.2)
    assert_is_the_solve(answer, solve_ik(hand, {"I_tip": target}, "fist"), hand)
    assert answer["reached"]


I_TIP = [30.0, 131.9, 76.3]

BAD = [
    # body, error code, the field naming it ("joint" or "parameter", and its value), words
    ({"targets": {"I_tipp": I_TIP}}, "unknown_joint", ("joint", "I_tipp"), ["'I_tipp'", "I_tip"]),
    ({"targets": {"I_tip": I_TIP, "wrist ": I_TIP}}, "unknown_joint", ("joint", "wrist "), []),
    ({"targets": {"I_tip": [1.0, 2.0]}}, "invalid_target", ("joint", "I_tip"), ["3 numbers"]),
    ({"targets": {"I_tip": [1, 2, 3, 4]}}, "invalid_target", ("joint", "I_tip"), ["3 numbers"]),
    ({"targets": {"T_tip": 5}}, "invalid_target", ("joint", "T_tip"), ["3 numbers"]),
    ({"targets": {"I_tip": {"x": 1}}}, "invalid_target", ("joint", "I_tip"), ["3 numbers"]),
    ({"targets": [I_TIP]}, "invalid_target", None, ["targets", "object"]),
    ({"targets": {"I_tip": [1, "2", 3]}}, "not_a_number", ("joint", "I_tip"), ["y = '2'"]),
    ({"targets": {"M_dip": [1, 2, None]}}, "not_a_number", ("joint", "M_dip"), ["z = None"]),
    ({"targets": {"M_dip": [True, 2, 3]}}, "not_a_number", ("joint", "M_dip"), ["x = True"]),
    ({"targets": {}}, "no_targets", None, ["targets", "at least one joint"]),
    ({"theta": {}}, "invalid_request", None, ["targets", "required"]),
    ({"targets": {"I_tip": I_TIP}, "free": "pip_I"}, "invalid_free", None, ["free", "list"]),
    ({"targets": {"I_tip": I_TIP}, "free": {"pip_I": 1}}, "invalid_free", None, ["free"]),
    ({"targets": {"I_tip": I_TIP}, "free": [1]}, "invalid_free", None, ["free", "[1]"]),
    ({"targets": {"I_tip": I_TIP}, "free": []}, "invalid_free", None, ["free", "empty"]),
    (
        {"targets": {"I_tip": I_TIP}, "free": ["pip_I", "pip_X"]},
        "unknown_parameter",
        ("parameter", "pip_X"),
        ["free", "'pip_X'", "mcp_x_I"],
    ),
    (
        {"targets": {"I_tip": I_TIP}, "theta": {"pip_I": 200}},
        "out_of_range",
        ("parameter", "pip_I"),
        ["start pose", "200", "[0, 120]"],
    ),
    (
        {"targets": {"I_tip": I_TIP}, "theta": [0.0] * 3 + [95.0] + [0.0] * 17},
        "out_of_range",
        ("parameter", "yaw"),
        ["start pose", "95"],
    ),
    (
        {"targets": {"I_tip": I_TIP}, "theta": {"pip_Q": 1}},
        "unknown_parameter",
        ("parameter", "pip_Q"),
        [],
    ),
    ({"targets": {"I_tip": I_TIP}, "theta": "fsit"}, "unknown_preset", None, ["'fsit'", "fist"]),
    (
        {"targets": {"I_tip": I_TIP}, "weights": {"M_tip": 2}},
        "invalid_weight",
        ("joint", "M_tip"),
        ["no target"],
    ),
    (
        {"targets": {"I_tip": I_TIP}, "weights": {"I_tip": 0}},
        "invalid_weight",
        ("joint", "I_tip"),
        ["positive"],
    ),
    (
        {"targets": {"I_tip": I_TIP}, "weights": {"I_tip": 10**400}},
        "invalid_weight",
        ("joint", "I_tip"),
        ["positive, finite", "0000..."],
    ),
    (
        {"targets": {"I_tip": I_TIP}, "weights": {"I_tip": "2"}},
        "invalid_weight",
        ("joint", "I_tip"),
        ["'2'"],
    ),
    (
        {"targets": {"I_tip": I_TIP}, "weights": {"I_tp": 1}},
        "unknown_joint",
        ("joint", "I_tp"),
        ["weights"],
    ),
    ({"targets": {"I_tip": I_TIP}, "side": "sinister"}, "invalid_side", None, ["'sinister'"]),
    ({"targets": {"I_tip": I_TIP}, "move_hand": "yes"}, "invalid_request", None, ["move_hand"]),
    ({"targets": {"I_tip": I_TIP}, "clamp": True}, "invalid_request", None, ["clamp"]),
    ({"targets": {"I_tip": I_TIP}, "scale": 9}, "invalid_request", None, ["scale"]),
]


@pytest.mark.parametrize(("body", "error", "named", "words"), BAD)
def test_a_bad_request_is_a_422_naming_the_problem(client, body, error, named, words):
    r = client.post("/ik", json=body)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"] == "application/json"
    answer = r.json()
    assert answer["error"] == error, answer
    if named is not None:
        field, value = named
        assert answer[field] == value, answer
        assert repr(value) in answer["detail"], answer["detail"]
    for word in words:
        assert word in answer["detail"], (word, answer["detail"])


@pytest.mark.parametrize(
    ("coordinate", "axis"),
    [(b"NaN", "x"), (b"Infinity", "y"), (b"-Infinity", "z"), (b"1e400", "x"), (b"1" * 400, "y")],
)
def test_a_target_that_is_not_finite_is_a_422_naming_it(client, coordinate, axis):
    point = {"x": b"[%s, 0, 0]", "y": b"[0, %s, 0]", "z": b"[0, 0, %s]"}[axis] % coordinate
    body = b'{"targets": {"I_tip": [1, 2, 3], "R_pip": ' + point + b"}}"
    r = client.post("/ik", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    answer = r.json()
    assert answer["error"] == "not_finite" and answer["joint"] == "R_pip"
    assert f"'R_pip' has {axis} = " in answer["detail"] and "finite" in answer["detail"]
    assert len(answer["detail"]) < 300  # a 400-digit integer is cut short


def test_targets_too_far_for_floats_are_a_422_not_a_500(client):
    r = client.post("/ik", json={"targets": {"I_tip": [1e300, 0.0, 0.0]}})
    assert r.status_code == 422 and r.json()["error"] == "not_representable"
    assert "1e+300" in r.json()["detail"]
    # far but representable is answered: the finger points at it
    answer = post_ik(client, targets={"I_tip": [1e12, 0.0, 0.0]})
    assert answer["reach_mm"]["I_tip"] == pytest.approx(1e12, rel=1e-6)


def test_what_the_solver_refuses_is_a_422_naming_the_joint(client, monkeypatch):
    # the schema checks first; the solver's own errors still become 422s, never a 500
    def refuse(*args, **kwargs):
        raise IKError("the target of 'I_tip' is refused", "I_tip")

    monkeypatch.setattr("handviz.api.routes.ik.solve_ik", refuse)
    r = client.post("/ik", json={"targets": {"I_tip": I_TIP}})
    assert r.status_code == 422
    assert r.json() == {
        "detail": "the target of 'I_tip' is refused",
        "error": "invalid_target",
        "joint": "I_tip",
    }


def test_ik_is_documented_with_its_schema_and_examples(client):
    schema = client.get("/openapi.json").json()
    op = schema["paths"]["/ik"]["post"]
    ref = op["requestBody"]["content"]["application/json"]["schema"]["$ref"]
    assert ref == "#/components/schemas/IKRequest"
    assert {"200", "400", "413", "415", "422"} <= set(op["responses"])
    answer = op["responses"]["200"]["content"]["application/json"]["schema"]["$ref"]
    assert answer == "#/components/schemas/IKResponse"
    components = schema["components"]["schemas"]
    request = components["IKRequest"]
    assert request["required"] == ["targets"]
    targets = request["properties"]["targets"]
    assert list(targets["properties"]) == list(JOINT_NAMES)
    assert targets["additionalProperties"] is False and targets["minProperties"] == 1
    assert targets["properties"]["I_tip"]["minItems"] == targets["properties"]["I_tip"]["maxItems"]
    assert request["properties"]["free"]["anyOf"][0]["items"]["enum"] == list(PARAMETER_NAMES)
    start = request["properties"]["theta"]
    assert start["anyOf"] == components["FKRequest"]["properties"]["theta"]["anyOf"]
    assert "start pose" in start["description"] and "clamp" not in start["description"]
    assert request["properties"]["side"]["anyOf"][0]["enum"] == ["right", "left"]
    assert set(components["IKResponse"]["properties"]) >= {
        "theta", "joints", "reach_mm", "converged", "iterations",
    }  # fmt: skip
    # the examples are requests the service answers, their targets reached
    examples = request["examples"]
    assert examples == IKRequest.model_json_schema()["examples"] and len(examples) >= 2
    for example in examples:
        assert post_ik(client, **example)["reached"], example
