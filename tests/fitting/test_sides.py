"""Left hands are fitted as left hands (the right hand's mirror image), and "auto" picks the side
the frame agrees with."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from handviz import HandModel
from handviz.fitting import FitSettings, Tracker, fit_frame
from handviz.fitting.quality import FitQuality
from handviz.fitting.results import FitResult, most_trusted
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


def _fit(side: str, energy: float, verdict: str = "ok") -> FitResult:
    quality = FitQuality(0.9, 0.9, 0.0, 0.0, 0.99, verdict, "the model and the frame agree")
    return FitResult(
        np.zeros(21), np.zeros((20, 3)), 1.0, 1.0, 5, 1.0, True, energy=energy,
        quality=quality, side=side,
    )  # fmt: skip


def test_a_side_that_the_frame_barely_prefers_is_said_to_be_in_doubt():
    # clearly better: kept as it is
    kept = most_trusted([_fit("right", 10.0), _fit("left", 20.0)], side_margin=0.8)
    assert (kept.side, kept.verdict) == ("right", "ok")
    # about as good: the lower energy is kept, and it says the side is in doubt
    kept = most_trusted([_fit("right", 10.0), _fit("left", 9.0)], side_margin=0.8)
    assert (kept.side, kept.verdict) == ("left", "doubtful")
    assert "right" in kept.quality.reason and "left" in kept.quality.reason
    assert kept.energy == 9.0 and kept.quality.explained == 0.99
    # the verdict ranks before the energy; a doubtful rival far worse is no doubt about an ok
    # fit, one that explains the points about as well (or better) is: the side is unsettled
    kept = most_trusted([_fit("right", 10.0), _fit("left", 20.0, "doubtful")], side_margin=0.8)
    assert (kept.side, kept.verdict) == ("right", "ok") and kept.quality.side_ratio == 0.5
    kept = most_trusted([_fit("right", 10.0), _fit("left", 9.5, "doubtful")], side_margin=0.8)
    assert (kept.side, kept.verdict) == ("right", "doubtful")
    reason = kept.quality.reason
    assert "side is in doubt" in reason and "left fit is doubtful" in reason
    # one side only: nothing to doubt
    assert most_trusted([_fit("left", 3.0)], side_margin=0.8).verdict == "ok"
