"""The analytic Jacobian tables against finite differences of forward kinematics."""

from __future__ import annotations

import numpy as np

from handviz.model.jacobians import ModelData, PoseBatch, jacobian_rows
from handviz.model.parameters import LOWER, UPPER
from tests.conftest import random_poses


def _interior(thetas: np.ndarray, margin: float = 1.0) -> np.ndarray:
    return np.clip(thetas, LOWER + margin, UPPER - margin)


def test_point_velocities_match_finite_differences(model):
    data = ModelData(model)
    rng = np.random.default_rng(0)
    thetas = _interior(random_poses(4, seed=7))
    batch = PoseBatch.compute(data, thetas)
    # points fixed to every segment: rest coordinates near the segment
    n_seg = batch.frames.shape[1]
    segments = np.repeat(np.arange(n_seg), 6)
    rest_pts = (
        rng.normal(scale=30.0, size=(len(segments), 3))
        + data.k.rest_joints[rng.integers(0, 20, len(segments))]
    )

    def world(frames):
        f = frames[:, segments]
        return (f[..., :3, :3] @ rest_pts[..., None])[..., 0] + f[..., :3, 3]

    points = world(batch.frames)
    directions = rng.normal(size=points.shape)
    analytic = jacobian_rows(batch.tables, segments, points, directions)  # (M, R, 21)
    eps = 1e-5
    for j in range(21):
        step = np.zeros(21)
        step[j] = eps
        plus = world(PoseBatch.compute(data, thetas + step).frames)
        minus = world(PoseBatch.compute(data, thetas - step).frames)
        numeric = ((plus - minus) / (2 * eps) * directions).sum(-1)
        np.testing.assert_allclose(analytic[..., j], numeric, atol=1e-6, err_msg=f"column {j}")


def test_joint_positions_match_the_model(model):
    thetas = random_poses(3, seed=1)
    batch = PoseBatch.compute(ModelData(model), thetas)
    np.testing.assert_allclose(batch.joints(), model.forward_batch(thetas), atol=1e-9)


def test_per_pose_segments_give_the_same_rows(model):
    data = ModelData(model)
    batch = PoseBatch.compute(data, random_poses(2, seed=3))
    rng = np.random.default_rng(1)
    seg = rng.integers(0, 15, 10)
    pts, dirs = rng.normal(size=(2, 10, 3)), rng.normal(size=(2, 10, 3))
    shared = jacobian_rows(batch.tables, seg, pts, dirs)
    per_pose = jacobian_rows(batch.tables, np.stack([seg, seg]), pts, dirs)
    np.testing.assert_allclose(shared, per_pose)


def test_joint_jacobians_match_finite_differences(model):
    data = ModelData(model)
    thetas = _interior(random_poses(3, seed=5))
    analytic = PoseBatch.compute(data, thetas).joint_jacobians()  # (M, 20, 3, 21)
    assert analytic.shape == (3, 20, 3, 21)
    eps = 1e-5
    for j in range(21):
        step = np.zeros(21)
        step[j] = eps
        plus = model.forward_batch(thetas + step)
        minus = model.forward_batch(thetas - step)
        numeric = (plus - minus) / (2 * eps)
        np.testing.assert_allclose(analytic[..., j], numeric, atol=1e-6, err_msg=f"column {j}")


def test_second_derivatives_of_joints_match_finite_differences(model):
    from handviz.model.jacobian_kernels import point_hessian_dot, pose_lines
    from handviz.model.jacobians import kernel_constants

    data = ModelData(model)
    (_, _, _, _, mcp, second, dip, _, _, fingers, pitch, *chains, joint_segment) = kernel_constants(
        data.k
    )
    theta = _interior(random_poses(1, seed=8))[0]
    batch = PoseBatch.compute(data, theta[None])
    lines = np.empty((22, 6))
    pose_lines(theta, batch.frames[0], fingers, pitch, mcp, second, dip, lines)
    joints = batch.joints()[0]
    eps = 1e-5
    numeric = np.empty((20, 3, 21, 21))  # d2 p / d theta_i d theta_j by central differences
    for j in range(21):
        step = np.zeros(21)
        step[j] = eps
        plus = PoseBatch.compute(data, (theta + step)[None]).joint_jacobians()[0]
        minus = PoseBatch.compute(data, (theta - step)[None]).joint_jacobians()[0]
        numeric[..., j] = (plus - minus) / (2 * eps)
    slot = np.arange(21)
    for n in range(20):
        for d in range(3):
            analytic = np.zeros((21, 21))
            point_hessian_dot(lines, *chains, joint_segment[n], joints[n], np.eye(3)[d], slot,
                              analytic)  # fmt: skip
            np.testing.assert_allclose(analytic, analytic.T, atol=1e-12)
            np.testing.assert_allclose(analytic, numeric[n, d], atol=1e-6, err_msg=f"{n} {d}")
