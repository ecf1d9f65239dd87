"""The primitives' signed distances (compiled, PrimitiveSet.nearest) against independent
references: trimesh's exact point-triangle distances to meshes of the primitives, closed-form
cases, and finite differences for the normals."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from handviz.model.mesh import posed_parts
from handviz.model.sdf import PrimitiveSet, signed_distance
from tests.conftest import random_poses

SECTIONS = 256  # the polygon is within r (1 - cos(pi/n)) of the circle: 0.0007 mm for r = 11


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


def faceting(radius: float) -> float:
    """How far the mesh of a cylinder of this radius lies inside the true surface."""
    return radius * (1 - np.cos(np.pi / SECTIONS)) + 1e-9


def _query_points(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> np.ndarray:
    # near the surface (both sides), deep inside and far away
    surface = mesh.sample(n) + rng.normal(scale=2.0, size=(n, 3))
    centre = mesh.bounds.mean(axis=0)
    spread = rng.normal(scale=mesh.extents.max(), size=(n, 3)) + centre
    return np.concatenate([surface, spread, centre[None]])


def single(kind: str, dims, pose: np.ndarray | None = None) -> tuple[PrimitiveSet, np.ndarray]:
    """One primitive as a PrimitiveSet, and its transforms (1, 1, 4, 4) in ``pose``."""
    prims = PrimitiveSet(
        names=(kind,),
        segment=np.array([0]),
        rest=np.eye(4)[None],
        box=np.array([kind == "box"]),
        dims=np.array([list(dims) + [0.0] * (3 - len(dims))], dtype=float),
    )
    return prims, (np.eye(4) if pose is None else pose)[None, None]


def distance(prims: PrimitiveSet, transforms: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return prims.nearest(pts, transforms)[0][0]


def numeric_gradient(f, pts: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    return np.stack([(f(pts + eps * e) - f(pts - eps * e)) / (2 * eps) for e in np.eye(3)], -1)


def test_box_matches_trimesh():
    rng = np.random.default_rng(1)
    extents = np.array([63.0, 84.0, 24.0])
    mesh = trimesh.creation.box(extents=extents)
    pts = _query_points(mesh, 300, rng)
    prims, tf = single("box", extents)
    d, nearest, grad = prims.nearest(pts, tf, normals=True)
    np.testing.assert_allclose(d[0], trimesh_signed_distance(mesh, pts), atol=1e-9)
    assert (nearest == 0).all()
    np.testing.assert_allclose(np.linalg.norm(grad[0], axis=-1), 1.0, atol=1e-9)


def test_cylinder_matches_trimesh():
    rng = np.random.default_rng(2)
    radius, height = 9.0, 30.0
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=SECTIONS)
    pts = _query_points(mesh, 300, rng)
    prims, tf = single("cylinder", (radius, height))
    d, _, grad = prims.nearest(pts, tf, normals=True)
    np.testing.assert_allclose(d[0], trimesh_signed_distance(mesh, pts), atol=faceting(radius))
    np.testing.assert_allclose(np.linalg.norm(grad[0], axis=-1), 1.0, atol=1e-9)


# (point, distance, normal) in the primitive's frame
CYLINDER_CASES = [  # radius 8, height 25
    ((0.0, 0.0, 0.0), -8.0, None),  # on the axis, at the centre: the side is nearest
    ((0.0, 0.0, 10.0), -2.5, (0.0, 0.0, 1.0)),  # on the axis near a cap
    ((0.0, 0.0, 20.0), 7.5, (0.0, 0.0, 1.0)),  # on the axis beyond a cap
    ((0.0, 0.0, -20.0), 7.5, (0.0, 0.0, -1.0)),
    ((0.0, 10.0, 3.0), 2.0, (0.0, 1.0, 0.0)),  # beside the side
    ((11.0, 0.0, 16.5), 5.0, (0.6, 0.0, 0.8)),  # beyond the rim: 3 out, 4 up
    ((0.0, -5.0, 0.0), -3.0, (0.0, -1.0, 0.0)),  # inside, nearer the side
]
BOX_CASES = [  # extents 30, 20, 10
    ((0.0, 0.0, 0.0), -5.0, (0.0, 0.0, 1.0)),  # the centre: the nearest faces are z's
    ((12.0, 1.0, 0.0), -3.0, (1.0, 0.0, 0.0)),  # inside, nearest the +x face
    ((0.0, 0.0, -9.0), 4.0, (0.0, 0.0, -1.0)),  # beyond a face
    ((18.0, 13.0, 8.0), 3.0 * np.sqrt(3.0), tuple(np.ones(3) / np.sqrt(3.0))),  # off a corner
    ((-17.0, 0.0, 6.0), np.sqrt(5.0), (-2 / np.sqrt(5.0), 0.0, 1 / np.sqrt(5.0))),  # an edge
]


@pytest.mark.parametrize(
    "kind, dims, cases",
    [("cylinder", (8.0, 25.0), CYLINDER_CASES), ("box", (30.0, 20.0, 10.0), BOX_CASES)],
)
def test_closed_form_cases(kind, dims, cases):
    """Exact distances and normals, in the primitive's frame and moved rigidly with it."""
    local = np.array([c[0] for c in cases])
    expected = np.array([c[1] for c in cases])
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("xyz", [30.0, -50.0, 110.0], degrees=True).as_matrix()
    pose[:3, 3] = [40.0, -25.0, -600.0]
    for tf in (np.eye(4), pose):
        prims, transforms = single(kind, dims, tf)
        world = local @ tf[:3, :3].T + tf[:3, 3]
        d, _, normal = prims.nearest(world, transforms, normals=True)
        np.testing.assert_allclose(d[0], expected, atol=1e-9)
        for (_, _, n), got in zip(cases, normal[0], strict=True):
            if n is not None:  # the centre of a cylinder: any radial direction is right
                np.testing.assert_allclose(got, tf[:3, :3] @ np.array(n), atol=1e-9)


@pytest.mark.parametrize("kind", ["box", "cylinder"])
def test_gradient_is_the_derivative(kind):
    rng = np.random.default_rng(3)
    pts = rng.normal(scale=20.0, size=(400, 3))
    prims, tf = single(kind, (30.0, 20.0, 10.0) if kind == "box" else (8.0, 25.0))
    _, _, grad = prims.nearest(pts, tf, normals=True)
    numeric = numeric_gradient(lambda p: distance(prims, tf, p), pts)
    # away from the creases (where two faces are equally near) the two agree
    np.testing.assert_allclose(grad[0], numeric, atol=1e-5)


def test_posed_model_matches_its_mesh(model):
    """Every posed primitive against the posed trimesh part, and the union against them all."""
    rng = np.random.default_rng(4)
    theta = random_poses(1, seed=5)[0]
    pose = model.forward(theta)
    prims = model.primitives()
    parts = posed_parts(prims, pose.frame_array, sections=SECTIONS)
    for part, prim in zip(parts, prims, strict=True):
        one = PrimitiveSet.from_primitives([prim])
        transforms = one.world_transforms(pose.frame_array[None])
        pts = _query_points(part, 60, rng)
        d, _, g = one.nearest(pts, transforms, normals=True)
        tol = 1e-9 if prim.kind == "box" else faceting(prim.dimensions[0])
        np.testing.assert_allclose(d[0], trimesh_signed_distance(part, pts), atol=tol)
        numeric = numeric_gradient(lambda p, one=one, tf=transforms: distance(one, tf, p), pts)
        # the world-frame gradient; the last point, the centre, is on a crease
        np.testing.assert_allclose(g[0, :-1], numeric[:-1], atol=1e-5)
    # the union: the smallest of the parts' distances
    pts = rng.uniform(-250, 250, size=(200, 3)) + theta[:3]
    union = np.min([trimesh_signed_distance(p, pts) for p in parts], axis=0)
    np.testing.assert_allclose(signed_distance(pts, prims, pose.frame_array), union, atol=0.01)


def test_nearest_surface_of_many_poses(model):
    """PrimitiveSet.nearest for several poses at once against the posed meshes: the distance to
    the nearest primitive, which one, and its world normal (the derivative of the distance)."""
    thetas = random_poses(6, seed=8)
    stack = PrimitiveSet.from_primitives(model.primitives())
    frames = np.stack([model.forward(t).frame_array for t in thetas])
    transforms = stack.world_transforms(frames)
    rng = np.random.default_rng(2)
    joints = np.stack([model.forward(t).joint_array for t in thetas[:2]]).reshape(-1, 3)
    # inside the primitives (at the joints), near their surfaces and far away
    pts = np.concatenate([joints, joints + rng.normal(scale=8.0, size=joints.shape), joints * 1.5])
    d, nearest, normal = stack.nearest(pts, transforms, normals=True)
    assert (d < 0).any() and (d > 0).any()
    by_name = {p.name: p for p in model.primitives()}
    for m, frame in enumerate(frames):
        parts = posed_parts([by_name[n] for n in stack.names], frame, sections=SECTIONS)
        ref = np.stack([trimesh_signed_distance(p, pts) for p in parts], axis=1)  # (P, K)
        np.testing.assert_allclose(d[m], ref.min(axis=1), atol=0.01)
        # which primitive: wherever the nearest is clearly nearer than the next
        two = np.sort(ref, axis=1)[:, :2]
        clear = two[:, 1] - two[:, 0] > 0.05
        np.testing.assert_array_equal(nearest[m, clear], ref.argmin(axis=1)[clear])
    numeric = numeric_gradient(lambda p: stack.nearest(p, transforms)[0], pts)
    # the joints lie on creases (a cap's rim, an axis), where either normal is right
    off_crease = slice(len(joints), None)
    np.testing.assert_allclose(normal[:, off_crease], numeric[:, off_crease], atol=1e-5)
    d_only, nearest_only, none = stack.nearest(pts, transforms)
    assert none is None
    np.testing.assert_array_equal(d_only, d)
    np.testing.assert_array_equal(nearest_only, nearest)
