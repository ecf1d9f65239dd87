"""The primitives' signed distances against trimesh's exact point-triangle distances."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from handviz.model.mesh import posed_parts
from handviz.model.sdf import (
    PrimitiveSet,
    box_distance,
    box_sdf,
    cylinder_distance,
    cylinder_sdf,
    signed_distance,
)
from tests.conftest import random_poses


def trimesh_signed_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Our sign convention (negative inside) from trimesh's closest points on every triangle.

    The parts are convex, so a point is inside when it is behind every face plane.
    """
    tris = mesh.triangles
    n_p, n_t = len(points), len(tris)
    closest = trimesh.triangles.closest_point(
        np.repeat(tris[None], n_p, axis=0).reshape(-1, 3, 3), np.repeat(points, n_t, axis=0)
    ).reshape(n_p, n_t, 3)
    dist = np.linalg.norm(closest - points[:, None], axis=-1).min(axis=1)
    plane = np.einsum("tj,ptj->pt", mesh.face_normals, points[:, None] - tris[None, :, 0])
    inside = (plane < 0).all(axis=1)
    return np.where(inside, -dist, dist)


def _query_points(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> np.ndarray:
    # near the surface (both sides), deep inside and far away
    surface = mesh.sample(n) + rng.normal(scale=2.0, size=(n, 3))
    centre = mesh.bounds.mean(axis=0)
    spread = rng.normal(scale=mesh.extents.max(), size=(n, 3)) + centre
    return np.concatenate([surface, spread, centre[None]])


def test_box_matches_trimesh():
    rng = np.random.default_rng(1)
    extents = np.array([63.0, 84.0, 24.0])
    mesh = trimesh.creation.box(extents=extents)
    pts = _query_points(mesh, 300, rng)
    d, grad = box_sdf(pts, extents)
    np.testing.assert_allclose(d, trimesh_signed_distance(mesh, pts), atol=1e-9)
    np.testing.assert_allclose(box_distance(pts, extents), d, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(grad, axis=-1), 1.0, atol=1e-9)


def test_cylinder_matches_trimesh():
    rng = np.random.default_rng(2)
    radius, height = 9.0, 30.0
    sections = 256  # the polygon is within r (1 - cos(pi/n)) = 0.0007 mm of the circle
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    pts = _query_points(mesh, 300, rng)
    d, grad = cylinder_sdf(pts, radius, height)
    tol = radius * (1 - np.cos(np.pi / sections)) + 1e-9
    np.testing.assert_allclose(d, trimesh_signed_distance(mesh, pts), atol=tol)
    np.testing.assert_allclose(cylinder_distance(pts, radius, height), d, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(grad, axis=-1), 1.0, atol=1e-9)


@pytest.mark.parametrize("shape", ["box", "cylinder"])
def test_gradient_is_the_derivative(shape):
    rng = np.random.default_rng(3)
    pts = rng.normal(scale=20.0, size=(400, 3))

    def f(p):
        return box_sdf(p, [30.0, 20.0, 10.0]) if shape == "box" else cylinder_sdf(p, 8.0, 25.0)

    d, grad = f(pts)
    eps = 1e-6
    numeric = np.stack(
        [(f(pts + eps * e)[0] - f(pts - eps * e)[0]) / (2 * eps) for e in np.eye(3)], axis=-1
    )
    # away from the creases (where two faces are equally near) the two agree
    np.testing.assert_allclose(grad, numeric, atol=1e-5)


def test_posed_model_matches_its_mesh(model):
    """Every posed primitive, through PrimitiveSet, against the posed trimesh part."""
    rng = np.random.default_rng(4)
    theta = random_poses(1, seed=5)[0]
    pose = model.forward(theta)
    prims = model.primitives()
    parts = posed_parts(prims, pose.frame_array, sections=256)
    stack = PrimitiveSet.from_primitives(prims)
    transforms = stack.world_transforms(pose.frame_array)
    for part, prim in zip(parts, prims, strict=True):
        pts = _query_points(part, 60, rng)
        d, g = stack.signed_distances(pts, transforms, gradient=True)
        k = stack.names.index(prim.name)
        radius = prim.dimensions[0]
        tol = 1e-9 if prim.kind == "box" else radius * (1 - np.cos(np.pi / 256)) + 1e-9
        np.testing.assert_allclose(d[:, k], trimesh_signed_distance(part, pts), atol=tol)
        numeric = np.stack(
            [
                (
                    stack.signed_distances(pts + 1e-6 * e, transforms)[0][:, k]
                    - stack.signed_distances(pts - 1e-6 * e, transforms)[0][:, k]
                )
                / 2e-6
                for e in np.eye(3)
            ],
            axis=-1,
        )
        # the world-frame gradient; the last point, the centre, is on a crease
        np.testing.assert_allclose(g[:-1, k], numeric[:-1], atol=1e-5)
    # the union: the smallest of the parts' distances
    pts = rng.uniform(-250, 250, size=(200, 3)) + theta[:3]
    union = np.min([trimesh_signed_distance(p, pts) for p in parts], axis=0)
    np.testing.assert_allclose(signed_distance(pts, prims, pose.frame_array), union, atol=0.01)


def test_compiled_nearest_surface_matches_the_numpy_formulas(model):
    """PrimitiveSet.nearest (compiled) against signed_distances (NumPy), for many poses: the
    distance to the nearest primitive, which one, and its world normal."""
    thetas = random_poses(30, seed=8)
    stack = PrimitiveSet.from_primitives(model.primitives())
    frames = np.stack([model.forward(t).frame_array for t in thetas])
    transforms = stack.world_transforms(frames)
    rng = np.random.default_rng(2)
    joints = np.stack([model.forward(t).joint_array for t in thetas[:4]]).reshape(-1, 3)
    # inside the primitives (at the joints), near their surfaces and far away
    pts = np.concatenate([joints, joints + rng.normal(scale=8.0, size=joints.shape), joints * 1.5])
    d, nearest, normal = stack.nearest(pts, transforms, normals=True)
    ref, grad = stack.signed_distances(pts[None], transforms, gradient=True)  # (M, P, K)
    np.testing.assert_allclose(d, ref.min(axis=-1), atol=1e-9)
    np.testing.assert_array_equal(nearest, ref.argmin(axis=-1))
    picked = np.take_along_axis(grad, nearest[..., None, None], axis=2)[:, :, 0]
    # the joints lie on creases (a cap's rim, an axis), where either normal is right
    off_crease = slice(len(joints), None)
    np.testing.assert_allclose(normal[:, off_crease], picked[:, off_crease], atol=1e-9)
    assert (d < 0).any() and (d > 0).any()
    d_only, nearest_only, none = stack.nearest(pts, transforms)
    assert none is None
    np.testing.assert_array_equal(d_only, d)
    np.testing.assert_array_equal(nearest_only, nearest)
