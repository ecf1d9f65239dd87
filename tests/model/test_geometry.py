import json

import numpy as np
import pytest

from handviz import HandModel
from handviz.model import GeometryError, HandGeometry, default_geometry


def test_default_has_14_cylinders_and_2_boxes(model):
    prims = model.primitives()
    assert sum(p.kind == "cylinder" for p in prims) == 14
    assert sum(p.kind == "box" for p in prims) == 2
    assert {p.segment for p in prims} == set(model.segment_names)
    for p in prims:
        if p.kind == "cylinder":
            radius, height = p.dimensions
            assert 7 <= radius <= 11 and height > 10


def test_cylinders_span_their_joints(model):
    rest = model.rest_joints()
    for p in model.primitives():
        if p.kind != "cylinder":
            continue
        f, seg = p.segment.split("_")
        axis = p.rest_transform[:3, :3] @ [0, 0, 1]
        np.testing.assert_allclose(axis, [0, 1, 0], atol=1e-12)
        ends = [p.rest_transform[:3, 3] + s * axis * p.dimensions[1] / 2 for s in (-1, 1)]
        names = ["mcp", "dip", "tip"] if f == "T" else ["mcp", "pip", "dip", "tip"]
        k = (
            ["proximal", "middle", "distal"].index(seg)
            if f != "T"
            else ["proximal", "distal"].index(seg)
        )
        np.testing.assert_allclose(ends[0], rest[f"{f}_{names[k]}"], atol=1e-9)
        np.testing.assert_allclose(ends[1], rest[f"{f}_{names[k + 1]}"], atol=1e-9)


def test_save_load_round_trip(tmp_path):
    g = default_geometry().scaled(1.1)
    path = tmp_path / "hand.json"
    g.save(path)
    assert HandGeometry.load(path) == g
    assert not list(tmp_path.glob("*.tmp"))


def test_scale_scales_every_length():
    a, b = HandModel(), HandModel().with_scale(0.9)
    ra, rb = a.rest_joints(), b.rest_joints()
    for name in ra:
        np.testing.assert_allclose(rb[name], 0.9 * ra[name])
    for pa, pb in zip(a.primitives(), b.primitives(), strict=True):
        np.testing.assert_allclose(pb.dimensions, 0.9 * np.array(pa.dimensions))


@pytest.mark.parametrize(
    "change,needle",
    [
        (lambda d: d["fingers"].pop("R"), "R"),
        (lambda d: d["fingers"]["I"]["lengths"].pop(), "finger I needs 3"),
        (lambda d: d["fingers"]["M"]["radii"].__setitem__(0, -2), "greater than 0"),
        (lambda d: d.__setitem__("scale", 0), "scale"),
        (lambda d: d["fingers"]["T"].__setitem__("mcp", [-80, 40, 0]), "ordered little"),
        (lambda d: d.__setitem__("colour", "red"), "colour"),
    ],
)
def test_bad_geometry_file_names_file_and_problem(tmp_path, change, needle):
    data = json.loads(default_geometry().to_json())
    change(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(GeometryError) as info:
        HandGeometry.load(path)
    assert str(path) in str(info.value) and needle in str(info.value)


def test_unreadable_geometry_file(tmp_path):
    with pytest.raises(GeometryError, match="missing.json"):
        HandGeometry.load(tmp_path / "missing.json")
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(GeometryError, match="not valid JSON"):
        HandGeometry.load(tmp_path / "broken.json")
