import numpy as np
import pytest
import trimesh

from handviz.model.mesh import export_mesh, save_mesh
from tests.conftest import random_poses


def test_every_part_is_watertight_and_posed(model):
    theta = random_poses(1, 11)[0]
    parts = model.mesh_parts(theta)
    assert len(parts) == 16
    frames = model.forward(theta).frames
    for part, prim in zip(parts, model.primitives(), strict=True):
        assert part.is_watertight and part.volume > 0
        expected = (frames[prim.segment] @ prim.rest_transform)[:3, 3]
        np.testing.assert_allclose(
            part.bounding_box.centroid if prim.kind == "box" else part.centroid, expected, atol=1e-6
        )


def test_cylinder_volume_matches_dimensions(model):
    parts = model.mesh_parts({})
    for part, prim in zip(parts, model.primitives(), strict=True):
        if prim.kind == "cylinder":
            r, h = prim.dimensions
            assert part.volume == pytest.approx(np.pi * r * r * h, rel=0.03)
        else:
            assert part.volume == pytest.approx(np.prod(prim.dimensions), rel=1e-9)


@pytest.mark.parametrize("fmt", ["glb", "obj", "ply"])
def test_export_loads_back(model, tmp_path, fmt):
    mesh = model.mesh({"pip_I": 60, "x": 10})
    path = save_mesh(mesh, tmp_path / f"hand.{fmt}")
    loaded = trimesh.load(path, force="mesh")
    assert len(loaded.faces) == len(mesh.faces)
    np.testing.assert_allclose(loaded.bounds, mesh.bounds, atol=1e-3)


def test_unknown_format_is_named(model):
    with pytest.raises(ValueError, match="'stl'"):
        export_mesh(model.mesh(), "stl")
