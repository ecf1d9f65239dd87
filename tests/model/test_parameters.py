import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from handviz import PARAMETERS
from handviz.model import parameters as P
from handviz.model.parameters import INDEX, PARAMETER_NAMES, ParameterError

SPEC_TABLE = [
    ("x", "mm", None, None), ("y", "mm", None, None), ("z", "mm", None, None),
    ("yaw", "deg", -90, 90), ("pitch", "deg", 0, 180), ("roll", "deg", -45, 180),
    ("mcp_x_T", "deg", 0, 90), ("mcp_z_T", "deg", -90, 0), ("dip_T", "deg", 0, 90),
    ("mcp_x_I", "deg", 0, 90), ("mcp_z_I", "deg", -30, 0), ("pip_I", "deg", 0, 120),
    ("mcp_x_M", "deg", 0, 95), ("mcp_z_M", "deg", -5, 5), ("pip_M", "deg", 0, 120),
    ("mcp_x_R", "deg", 0, 95), ("mcp_z_R", "deg", 0, 25), ("pip_R", "deg", 0, 120),
    ("mcp_x_L", "deg", 0, 95), ("mcp_z_L", "deg", 0, 30), ("pip_L", "deg", 0, 120),
]  # fmt: skip


def test_table_is_the_spec():
    assert [(p.name, p.unit, p.min, p.max) for p in PARAMETERS] == SPEC_TABLE


def test_derived_dip_range_is_the_seed_table():
    # Table 4-1 gives DIP 0..80 for I, M, R, L: 2/3 of the PIP range 0..120
    assert P.dip_from_pip(120.0) == pytest.approx(80.0)
    assert P.DIP_PER_PIP == pytest.approx(2 / 3)


def test_mapping_round_trip_and_missing_are_zero():
    theta = P.theta_from_mapping({"pip_I": 45, "x": -3.5})
    assert theta.shape == (21,)
    assert theta[P.INDEX["pip_I"]] == 45 and theta[0] == -3.5
    assert np.count_nonzero(theta) == 2
    back = P.theta_to_mapping(theta)
    assert list(back) == list(P.PARAMETER_NAMES) and back["pip_I"] == 45.0


def test_unknown_name_is_named():
    with pytest.raises(ValueError, match="pip_X"):
        P.theta_from_mapping({"pip_X": 1})


@pytest.mark.parametrize("n", [0, 20, 22])
def test_wrong_length_is_an_error(n):
    with pytest.raises(ValueError, match="21 values"):
        P.prepare_theta([0.0] * n)


def test_non_number_is_named():
    with pytest.raises(ValueError, match="'pip_M'.*must be a number"):
        P.prepare_theta({"pip_M": "ten"})
    with pytest.raises(ValueError, match="'yaw'.*must be a number"):
        P.prepare_theta([0, 0, 0, None] + [0] * 17)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("name", ["x", "yaw", "pip_L"])
def test_not_finite_is_named(name, bad):
    with pytest.raises(ValueError, match=f"'{name}'.*finite"):
        P.prepare_theta({name: bad})
    with pytest.raises(ValueError, match=f"'{name}'"):
        P.prepare_theta({name: bad}, clamp=True)  # clamping cannot repair NaN


@given(st.sampled_from([p for p in PARAMETERS if p.min is not None]), st.floats(0.001, 1e6))
def test_out_of_range_names_parameter_value_and_range(p, excess):
    for value in (p.min - excess, p.max + excess):
        with pytest.raises(P.ParameterError) as info:
            P.prepare_theta({p.name: value})
        msg = str(info.value)
        assert p.name in msg and f"{p.min:g}" in msg and f"{p.max:g}" in msg
        assert info.value.parameter == p.name


@given(st.lists(st.floats(-1e4, 1e4), min_size=21, max_size=21))
def test_clamp_lands_inside_and_reports_exactly_the_changed(values):
    theta = np.array(values)
    clamped, names = P.clamp_theta(theta)
    assert np.all(clamped >= P.LOWER) and np.all(clamped <= P.UPPER)
    changed = {P.PARAMETER_NAMES[i] for i in np.flatnonzero(clamped != theta)}
    assert set(names) == changed
    P.check_theta(clamped)  # no error after clamping


def test_batch_error_names_the_pose_row():
    thetas = np.zeros((5, 21))
    thetas[3, P.INDEX["pitch"]] = -1
    with pytest.raises(ValueError, match=r"'pitch' \(pose 3\)"):
        P.prepare_thetas(thetas)
    with pytest.raises(ValueError, match=r"\(N, 21\)"):
        P.prepare_thetas(np.zeros((5, 20)))


def test_the_finger_table_and_the_parameter_table_agree():
    from handviz.model.fingers import FINGER_TABLE, JOINT_NAMES, SEGMENT_NAMES

    assert PARAMETER_NAMES[6:] == tuple(p for f in FINGER_TABLE for p in f.parameters)
    assert [p.group for p in PARAMETERS[6:]] == [f.title for f in FINGER_TABLE for _ in range(3)]
    assert len(SEGMENT_NAMES) == 15 and len(JOINT_NAMES) == 20
    assert [f.flexion for f in FINGER_TABLE] == ["dip_T", "pip_I", "pip_M", "pip_R", "pip_L"]


def test_a_preset_name_is_a_pose_wherever_a_pose_is_taken(model):
    from handviz.model.presets import PRESETS, preset_theta

    fist = model.forward("fist")
    np.testing.assert_array_equal(fist.theta, preset_theta("fist"))
    assert fist.theta[:6].tolist() == [0.0] * 6  # a pose of its own: the wrist at the origin
    assert fist.theta[INDEX["pip_I"]] == PRESETS["fist"]["pip_I"]
    # case and separators do not matter
    np.testing.assert_array_equal(model.forward("Open_Hand").theta, preset_theta("open hand"))
    with pytest.raises(ParameterError, match="unknown preset 'claw'.*fist"):
        model.forward("claw")
