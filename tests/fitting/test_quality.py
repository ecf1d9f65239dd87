"""How far to trust a fit: the quality measures, and verdicts that say so."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from handviz import HandModel
from handviz.fitting import FitSettings, fit_frame
from handviz.fitting.observation import observe
from handviz.fitting.quality import QualitySettings, judge, measure_quality
from handviz.fitting.results import residual_stats
from handviz.model.jacobians import model_data
from handviz.model.parameters import INDEX
from tests.fitting.synthetic import KINECT, frame

MODEL = HandModel()


def _pose() -> np.ndarray:
    theta = np.zeros(21)
    theta[:3] = (20.0, -60.0, -550.0)
    theta[INDEX["mcp_z_T"]], theta[INDEX["pip_M"]] = -40.0, 30.0
    return theta


def _quality(points, depth, mask, theta, quality: QualitySettings | None = None):
    settings = FitSettings()
    obs = observe(points, SimpleNamespace(depth=depth, mask=mask, intrinsics=KINECT), settings)
    data = model_data(MODEL)
    dist = residual_stats(data, theta, obs.points, settings.data_to_model).hand
    return measure_quality(data, theta, obs.image, dist, quality or settings.quality)


def test_the_right_pose_is_ok_and_the_measures_say_why():
    theta = _pose()
    points, depth, mask = frame(MODEL, theta, noise_mm=1.0)
    q = _quality(points, depth, mask, theta)
    assert q.verdict == "ok" and q.reason == "the model and the frame agree"
    assert q.model_on_data > 0.95 and q.data_on_model > 0.95 and q.explained > 0.95
    assert q.free_space < 0.05 and q.past_tips < 0.2


def test_a_pose_beside_the_hand_is_not_ok():
    theta = _pose()
    points, depth, mask = frame(MODEL, theta, noise_mm=1.0)
    moved = theta.copy()
    moved[0] += 45.0  # half a hand's width to the side
    q = _quality(points, depth, mask, moved)
    assert q.verdict != "ok"
    assert q.model_on_data < 0.75 and "lies off the hand" in q.reason


def test_a_hand_fitted_to_the_end_of_an_arm_is_doubtful():
    # the data: the hand and its forearm, both segmented (as a wrong segmentation gives them);
    # the pose: the hand turned around, on the forearm's end, fingers along the arm
    from handviz.depth.synthetic import KinectNoise, SceneRenderer

    theta = _pose()
    theta[:3] = (0.0, 120.0, -900.0)  # far enough to see the hand and much of its forearm
    theta[INDEX["pip_M"]] = 0.0  # the fingers outstretched
    noise = KinectNoise(torso=False, wall_mm=None).sensor_free()
    depth = SceneRenderer(MODEL, KINECT, noise).render(theta)
    mask = depth > 0
    from handviz.depth.camera import backproject

    points = backproject(depth, KINECT, mask)
    wrong = theta.copy()
    wrong[1] -= 330.0  # a third of a metre down the forearm, fingers up along it
    wrong[INDEX["roll"]] = 0.0
    q = _quality(points, depth, mask, wrong)
    assert q.verdict != "ok" and q.past_tips >= 0.4
    # the reason names the sign when it is past its threshold
    q = _quality(points, depth, mask, wrong, QualitySettings(max_past_tips=0.3))
    assert "past the fingertips" in q.reason and "wrong end of the arm" in q.reason


def test_a_fit_carries_its_quality_into_the_fit_file():
    theta = _pose()
    points, depth, mask = frame(MODEL, theta, noise_mm=1.0)
    fit = fit_frame(points, MODEL, depth=SimpleNamespace(depth=depth, mask=mask,
                    intrinsics=KINECT), init=theta)  # fmt: skip
    entry = fit.to_json(0)
    assert entry["quality"]["verdict"] == "ok" == fit.verdict
    assert set(entry["quality"]) >= {"model_on_data", "data_on_model", "free_space",
                                     "past_tips", "explained", "reason"}  # fmt: skip


def test_quality_settings_name_a_bad_value():
    with pytest.raises(ValueError, match="QualitySettings.min_explained"):
        QualitySettings(min_explained=-0.1)


def _cut_palm(theta, scene_there):
    """A frame of ``theta`` whose hand mask lacks the lower third (the palm's base) and whose
    whole-frame depth shows ``scene_there(depth)`` there: what the segmentation left out."""
    from handviz.depth.camera import backproject

    _, depth, mask = frame(MODEL, theta, noise_mm=1.0)
    rows = np.flatnonzero(mask.any(axis=1))
    cut = np.zeros_like(mask)
    cut[rows[0] + 2 * (rows[-1] - rows[0]) // 3 :] = True
    cut &= mask
    kept = mask & ~cut
    scene = np.where(cut, scene_there(depth), depth)
    points = backproject(np.where(kept, depth, 0.0), KINECT)
    return points, SimpleNamespace(depth=depth, mask=kept, intrinsics=KINECT, scene=scene)


def _quality_of(points, segmented, theta):
    settings = FitSettings()
    obs = observe(points, segmented, settings)
    data = model_data(MODEL)
    dist = residual_stats(data, theta, obs.points, settings.data_to_model).hand
    return measure_quality(data, theta, obs.image, dist, settings.quality)


def test_the_model_behind_a_nearer_surface_is_not_held_against_it():
    theta = _pose()
    # something 150 mm nearer hides the palm's base (a held object): no evidence either way
    hidden = _quality_of(*_cut_palm(theta, lambda d: d - 150.0), theta)
    assert hidden.verdict == "ok" and hidden.hidden > 0.1 and hidden.model_on_data > 0.9
    # the same part of the model over the wall behind it: the model lies off the hand
    beside = _quality_of(*_cut_palm(theta, lambda d: np.where(d > 0, 2500.0, 0.0)), theta)
    assert beside.hidden < 0.01 and beside.model_on_data < 0.8
    assert beside.verdict != "ok" and "lies off the hand" in beside.reason


def test_a_palm_the_segmentation_cut_short_lies_on_the_data():
    theta = _pose()
    # the palm's base at its own depth, left out of the mask (a wrist cut too early): on the data
    q = _quality_of(*_cut_palm(theta, lambda d: d), theta)
    assert q.verdict == "ok" and q.hidden < 0.01 and q.model_on_data > 0.9


def test_a_side_ratio_from_the_side_margin_on_is_doubtful():
    from dataclasses import replace

    theta = _pose()
    points, depth, mask = frame(MODEL, theta, noise_mm=1.0)
    q = _quality(points, depth, mask, theta)
    settings = QualitySettings()
    assert judge(q, settings)[0] == "ok"  # one side fitted: side_ratio NaN, no doubt
    assert judge(replace(q, side_ratio=0.4), settings)[0] == "ok"
    verdict, reason = judge(replace(q, side_ratio=settings.side_margin + 0.05), settings)
    assert verdict == "doubtful" and "side is in doubt" in reason
    assert q.as_dict()["side_ratio"] is None  # JSON has no NaN
