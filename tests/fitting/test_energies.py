"""Each energy term: its linearisation against finite differences, and what it penalises."""

from __future__ import annotations

import numpy as np
import pytest

from handviz.fitting.energies import (
    Collision,
    CollisionSettings,
    DataToModel,
    DataToModelSettings,
    Energy,
    JointTargets,
    JointTargetSettings,
    ModelToData,
    ModelToDataSettings,
    Temporal,
    TemporalSettings,
)
from handviz.fitting.energies.robust import huber
from handviz.fitting.observation import ImageEvidence
from handviz.fitting.results import FitError
from handviz.model.jacobians import PoseBatch, model_data
from tests.fitting.synthetic import KINECT, frame

BASE = np.zeros(21)
BASE[:3] = [10.0, -80.0, -600.0]
BASE[[3, 5, 9, 11, 14]] = [15.0, 20.0, 25.0, 40.0, 30.0]


@pytest.fixture(scope="module")
def scene(model):
    pts, depth, mask = frame(model, BASE)
    return pts, ImageEvidence.from_image(depth, mask, KINECT)


def _check_jacobian(energy: Energy, theta: np.ndarray, share: float = 0.0):
    """The analytic Jacobian against central differences, and J^T J, J^T r from linearize."""
    thetas = np.stack([theta, theta + 3.0])
    r, jac = energy.jacobian(thetas)
    eps = 1e-6
    numeric = np.empty_like(jac)
    for j in range(21):
        step = np.zeros(21)
        step[j] = eps
        numeric[..., j] = (energy.residuals(thetas + step) - energy.residuals(thetas - step)) / (
            2 * eps
        )
    bad = ~np.isclose(jac, numeric, atol=1e-4, rtol=1e-3).all(axis=-1)
    # a residual whose nearest primitive or pixel changes inside the step is not differentiable
    assert bad.mean() <= share, f"{bad.sum()} of {bad.size} rows differ"
    _, hess, grad = energy.linearize(thetas)
    np.testing.assert_allclose(hess, np.swapaxes(jac, 1, 2) @ jac, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(grad, (np.swapaxes(jac, 1, 2) @ r[..., None])[..., 0], atol=1e-9)


def test_data_to_model_jacobian(model, scene):
    pts, _ = scene
    data = model_data(model)
    sub = pts[:: max(len(pts) // 300, 1)] + np.random.default_rng(0).normal(size=(1, 3)) * 3
    energy = Energy(data, [DataToModel(sub, DataToModelSettings(huber_mm=4.0, wrist_cut_mm=None))])
    _check_jacobian(energy, BASE + 2.0, share=0.01)


def test_model_to_data_jacobian(model, scene):
    _, image = scene
    data = model_data(model)
    energy = Energy(data, [ModelToData(data, image)])
    start = BASE.copy()
    start[:3] += [12.0, 8.0, 15.0]  # samples off the silhouette and in front of the surface
    start[11] = 0.0
    r = energy.residuals(start[None])
    assert np.count_nonzero(r) > 20
    _check_jacobian(energy, start, share=0.02)


def test_collision_jacobian(model):
    data = model_data(model)
    theta = BASE.copy()
    theta[[9, 10, 11, 12, 13, 14]] = [10.0, 0.0, 10.0, 10.0, -5.0, 10.0]  # middle towards index
    energy = Energy(data, [Collision(data, CollisionSettings(weight=1.0, margin_mm=0.0))])
    assert energy.cost(theta[None])[0] > 0
    _check_jacobian(energy, theta)


def test_temporal_jacobian(model):
    data = model_data(model)
    energy = Energy(data, [Temporal(BASE, BASE - 1.0, TemporalSettings(0.1, 0.05))])
    _check_jacobian(energy, BASE + 1.5)


def test_data_to_model_is_zero_on_the_surface_and_robust(model, scene):
    pts, _ = scene
    data = model_data(model)
    term = DataToModel(pts[:500], DataToModelSettings(huber_mm=4.0, wrist_cut_mm=None))
    # (the renderer keeps depth in float32: a micrometre)
    assert np.abs(term.evaluate(PoseBatch.compute(data, BASE[None]), False).r).max() < 1e-4
    shifted = BASE.copy()
    shifted[0] += 30.0
    assert np.abs(term.evaluate(PoseBatch.compute(data, shifted[None]), False).r).max() > 0.1
    r, slope = huber(np.array([1.0, 10.0, -10.0]), 4.0)
    # quadratic inside, linear outside: rho(10) = 4 * 10 - 8 = 32 = r^2 / 2
    np.testing.assert_allclose(r**2 / 2, [0.5, 32.0, 32.0])
    np.testing.assert_allclose(slope[1:], 4.0 / np.sqrt(64.0))


def test_model_to_data_penalises_what_the_camera_did_not_see(model, scene):
    _, image = scene
    data = model_data(model)
    energy = Energy(data, [ModelToData(data, image, ModelToDataSettings(free_space_margin_mm=4.0))])
    # the true pose stands where the data are (but for samples on the silhouette's pixel edge)
    assert energy.cost(BASE[None])[0] < 0.05
    aside = BASE.copy()
    aside[0] += 40.0  # off the silhouette
    closer = BASE.copy()
    closer[2] += 40.0  # in front of the observed surface: in free space
    behind = BASE.copy()
    behind[2] -= 40.0  # hidden behind the observed surface: allowed
    cost = energy.cost(np.stack([aside, closer, behind]))
    assert cost[0] > 1.0 and cost[1] > 1.0
    assert cost[2] < 0.5 * min(cost[0], cost[1])


def test_collision_is_zero_for_the_rest_pose(model):
    data = model_data(model)
    energy = Energy(data, [Collision(data)])
    assert energy.cost(BASE[None])[0] == 0.0


def test_model_to_data_spares_what_the_segmentation_left_out(model):
    # a palm cut short at the wrist by the segmentation: where the whole frame shows a surface
    # at the model's depth, its samples are not pulled into the silhouette; where the sensor
    # saw the wall far behind, they are
    _, depth, mask = frame(model, BASE)
    rows = np.nonzero(mask)[0]
    cut = mask & (np.arange(mask.shape[0])[:, None] < np.percentile(rows, 85))
    hand_only = np.where(cut, depth, 0.0)
    wall = np.where(mask, depth, 1500.0)
    data = model_data(model)

    def cost(image, theta):
        return Energy(data, [ModelToData(data, image)]).cost(theta[None])[0]

    without = ImageEvidence.from_image(hand_only, cut, KINECT)
    with_scene = ImageEvidence.from_image(hand_only, cut, KINECT, scene=wall)
    whole = ImageEvidence.from_image(depth, mask, KINECT)
    assert cost(without, BASE) > 10 * cost(whole, BASE)
    assert cost(with_scene, BASE) < 2 * cost(whole, BASE) + 0.01
    aside = BASE.copy()
    aside[0] += 40.0  # over the wall: free space, with or without the scene
    assert cost(with_scene, aside) > 1.0
    with pytest.raises(FitError, match="scene depth"):
        ImageEvidence.from_image(hand_only, cut, KINECT, scene=wall[:-1])


def test_joint_targets_residuals_and_jacobian(model):
    data = model_data(model)
    joints = model.forward(BASE).joints
    targets = {"I_tip": joints["I_tip"] + [3.0, -4.0, 12.0], "wrist": joints["wrist"]}
    term = JointTargets(targets, JointTargetSettings(weight=0.5))
    r = Energy(data, [term]).residuals(BASE[None])[0]
    # weight x (joint - target) per coordinate, the joints in the order given
    np.testing.assert_allclose(r, 0.5 * np.array([-3.0, 4.0, -12.0, 0.0, 0.0, 0.0]), atol=1e-9)
    _check_jacobian(Energy(data, [term]), BASE + 2.0)


def test_joint_targets_name_a_bad_joint_or_coordinate():
    with pytest.raises(FitError, match="unknown joint 'I_nail'"):
        JointTargets({"I_nail": (0, 0, 0)})
    with pytest.raises(FitError, match="'I_tip' must be 3 numbers"):
        JointTargets({"I_tip": (0, 0)})
    with pytest.raises(FitError, match="'I_tip' has z = nan"):
        JointTargets({"I_tip": (0, 0, float("nan"))})
