"""Presets, pose files and the /fk body."""

import json

import numpy as np
import pytest

from handviz.model.parameters import INDEX, LOWER, UPPER, ParameterError
from handviz.model.presets import PRESETS, preset_theta
from handviz.viewer.pose import parse_pose_document, pose_document, pose_text


@pytest.mark.parametrize("name", list(PRESETS))
def test_presets_are_in_range_and_keep_the_wrist(name):
    current = np.zeros(21)
    current[:6] = (10, -20, -500, 15, 30, 5)
    current[11] = 77.0  # pip_I: replaced, whatever it was
    theta = preset_theta(name, current)
    np.testing.assert_array_equal(theta[:6], current[:6])
    assert ((theta >= LOWER) & (theta <= UPPER)).all()
    expected = np.zeros(15)
    for k, v in PRESETS[name].items():
        expected[INDEX[k] - 6] = v
    np.testing.assert_array_equal(theta[6:], expected)


def _tip_gap(model, theta):
    j = model.forward(theta).joints
    return float(np.linalg.norm(j["T_tip"] - j["I_tip"]))


def test_pinch_and_ok_bring_thumb_and_index_tips_together(model):
    for name in ("pinch", "OK"):
        assert _tip_gap(model, preset_theta(name, np.zeros(21))) < 15.0
    assert _tip_gap(model, preset_theta("open hand", np.zeros(21))) > 60.0


def test_fist_curls_the_fingers_and_pointing_keeps_the_index(model):
    fist = model.forward(preset_theta("fist", np.zeros(21))).joints
    point = model.forward(preset_theta("pointing", np.zeros(21))).joints
    for f in "IMRL":
        # a curled finger's tip comes back to the palm: below its MCP height
        assert fist[f"{f}_tip"][1] < fist[f"{f}_mcp"][1]
        assert fist[f"{f}_tip"][2] > 0  # on the palm side
    # pointing: the index stays straight where the rest pose has it
    np.testing.assert_allclose(point["I_tip"], model.rest_joints()["I_tip"], atol=1e-9)
    assert point["M_tip"][1] < point["M_mcp"][1]


def test_pose_document_round_trip():
    theta = preset_theta("pinch", np.zeros(21))
    theta[:6] = (1234.5, -3.25, -800.0, 10.5, 20.25, -3.0)  # any position
    doc = pose_document(theta)
    assert doc["clamp"] is False and list(doc["theta"]) == list(INDEX)
    np.testing.assert_array_equal(parse_pose_document(json.dumps(doc)), theta)
    np.testing.assert_allclose(parse_pose_document(pose_text(theta)), theta, atol=1e-4)
    np.testing.assert_array_equal(parse_pose_document(list(theta)), theta)
    np.testing.assert_array_equal(parse_pose_document({"theta": list(theta)}), theta)


def test_pose_document_errors_name_the_problem():
    with pytest.raises(ParameterError, match="pip_I.*150.*range"):
        parse_pose_document('{"theta": {"pip_I": 150}}')
    with pytest.raises(ParameterError, match="unknown parameter.*'pip_X'"):
        parse_pose_document('{"theta": {"pip_X": 1}}')
    with pytest.raises(ValueError, match="not valid JSON"):
        parse_pose_document(b"{not json")
    with pytest.raises(ValueError, match="21"):
        parse_pose_document("[1, 2, 3]")
    with pytest.raises(ValueError, match="expected"):
        parse_pose_document('"a string"')
    # clamp: true in the body clamps, as POST /fk does
    theta = parse_pose_document('{"theta": {"pip_I": 150}, "clamp": true}')
    assert theta[INDEX["pip_I"]] == 120.0
