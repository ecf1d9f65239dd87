import numpy as np
import trimesh

from handviz.model.distance import signed_distances, surface_distance
from handviz.model.mesh import posed_parts
from tests.conftest import random_poses


def _posed(model, theta):
    frames = model.forward(theta).frame_array
    parts = posed_parts(model.primitives(), frames, sections=128)
    return frames, parts


def test_distance_of_each_primitive_matches_trimesh(model):
    theta = random_poses(1, 3, position_range=50)[0]
    frames, parts = _posed(model, theta)
    rng = np.random.default_rng(1)
    lo, hi = np.min([p.bounds[0] for p in parts], 0), np.max([p.bounds[1] for p in parts], 0)
    points = rng.uniform(lo - 30, hi + 30, size=(200, 3))
    sd = signed_distances(points, model.primitives(), frames)
    for k, part in enumerate(parts):
        # the parts are convex: inside means behind every face plane
        planes = np.einsum("fj,nfj->nf", part.face_normals, points[:, None] - part.triangles[:, 0])
        inside = (planes < 0).all(axis=1)
        # naive search: rtree (for trimesh.proximity.closest_point) is not a dependency
        _, dist, _ = trimesh.proximity.closest_point_naive(part, points)
        np.testing.assert_array_equal(sd[k] < 0, inside)
        # a 128-gon is within 0.01 mm of the circle for these radii
        np.testing.assert_allclose(np.abs(sd[k]), dist, atol=0.02)


def test_union_distance_is_zero_on_the_surface_and_positive_outside(model):
    theta = {"pip_I": 60, "mcp_x_M": 30, "x": 20, "z": -400}
    frames, parts = _posed(model, theta)
    mesh = trimesh.util.concatenate(parts)
    on_surface, _ = trimesh.sample.sample_surface(mesh, 500, seed=2)
    d = surface_distance(on_surface, model.primitives(), frames)
    # samples on one part's surface may lie inside another part: never further out than 0.02
    assert d.max() < 0.02
    assert np.median(np.abs(d)) < 0.02
    far = on_surface + np.array([0.0, 0.0, 500.0])
    assert (surface_distance(far, model.primitives(), frames) > 100).all()


def test_empty_points(model):
    frames = model.forward({}).frame_array
    assert surface_distance(np.zeros((0, 3)), model.primitives(), frames).shape == (0,)


def test_float32_points_give_the_same_distances(model):
    theta = {"pip_I": 30, "z": -700}
    frames = model.forward(theta).frame_array
    rng = np.random.default_rng(4)
    points = rng.uniform([-60, 0, -740], [80, 200, -660], (500, 3))
    d64 = surface_distance(points, model.primitives(), frames)
    d32 = surface_distance(points.astype(np.float32), model.primitives(), frames)
    assert d32.dtype == np.float32
    np.testing.assert_allclose(d32, d64, atol=1e-3)
