"""Left hands are fitted as left hands (the right hand's mirror image), and "auto" picks the side
the frame agrees with."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from handviz import HandModel
from handviz.fitting import FitSettings, Tracker, fit_frame
from handviz.model.parameters import INDEX
from tests.fitting.synthetic import KINECT, frame

LEFT, RIGHT = HandModel(side="left"), HandModel()


def _pose(x: float = 40.0) -> np.ndarray:
    theta = np.zeros(21)
    theta[:3] = (x, -60.0, -520.0)
    theta[INDEX["pitch"]] = 20.0
    theta[INDEX["mcp_x_I"]], theta[INDEX["pip_I"]] = 50.0, 70.0  # a bent index: no symmetry
    theta[INDEX["mcp_x_L"]], theta[INDEX["pip_L"]] = 70.0, 90.0
    theta[INDEX["mcp_z_T"]] = -45.0
    return theta


def _depth(depth, mask):
    return SimpleNamespace(depth=depth, mask=mask, intrinsics=KINECT)


def _joint_error(model, result, theta) -> float:
    return float(np.linalg.norm(result.joints - model.forward(theta).joint_array, axis=1).mean())


def test_a_rendered_left_hand_is_fitted_as_a_left_hand_with_the_right_hands_accuracy():
    errors = {"left": [], "right": []}
    rng = np.random.default_rng(6)
    for k, x in enumerate((-60.0, 0.0, 40.0, 90.0)):
        theta = _pose(x)
        theta[INDEX["roll"]] = 15.0 * k
        start = theta + rng.normal(0.0, [5.0] * 3 + [4.0] * 3 + [5.0] * 15)
        for model in (LEFT, RIGHT):
            points, depth, mask = frame(model, theta, noise_mm=1.0, seed=k)
            fit = fit_frame(
                points, model, depth=_depth(depth, mask), init=np.clip(start, -1e9, 1e9)
            )
            assert fit.side == model.side
            # a left pose is a left pose: its x is the wrist's own, not mirrored
            assert abs(fit.theta[0] - theta[0]) < 10.0
            errors[model.side].append(_joint_error(model, fit, theta))
    left, right = np.mean(errors["left"]), np.mean(errors["right"])
    assert left < 5.0 and left < 1.5 * right + 1.0, errors


def test_auto_keeps_the_side_the_frame_agrees_with():
    theta = _pose()
    settings = FitSettings().replace(swarm={"particles": 12, "generations": 3})
    for model, side in ((LEFT, "left"), (RIGHT, "right")):
        points, depth, mask = frame(model, theta, noise_mm=1.0, seed=4)
        found = fit_frame(
            points, RIGHT, depth=_depth(depth, mask), settings=settings, sides=("right", "left")
        )
        assert found.side == side
        assert _joint_error(model, found, theta) < 15.0


def test_a_tracker_of_either_side_tracks_a_left_hand():
    thetas = [_pose(x) for x in (30.0, 34.0, 38.0, 42.0)]
    settings = FitSettings().replace(swarm={"particles": 12, "generations": 3})
    tracker = Tracker(RIGHT, settings, sides=("right", "left"))
    errors = []
    for k, theta in enumerate(thetas):
        points, depth, mask = frame(LEFT, theta, noise_mm=1.0, seed=k)
        result = tracker.update(points, _depth(depth, mask))
        assert result.side == "left" and tracker.side == "left"
        errors.append(_joint_error(LEFT, result, theta))
    assert max(errors) < 15.0 and np.mean(errors[1:]) < 5.0
    np.testing.assert_allclose(tracker.previous, result.theta)
