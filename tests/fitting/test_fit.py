"""Fitting one frame, tracking, calibration: behaviour on synthetic frames of the model itself."""

from __future__ import annotations

import numpy as np
import pytest

from handviz.fitting import FitError, FitResult, FitSettings, Tracker, calibrate_scale, fit_frame
from handviz.model.geometry import JOINT_NAMES
from handviz.model.parameters import INDEX, LOWER, PARAMETER_NAMES, UPPER
from tests.fitting.synthetic import KINECT, frame

POSE = np.zeros(21)
POSE[:3] = [20.0, -70.0, -620.0]
POSE[3:6] = [15.0, 25.0, 20.0]
POSE[[6, 8, 9, 11, 12, 14, 15, 17, 18, 19, 20]] = [20, 30, 20, 35, 15, 30, 25, 40, 30, 10, 45]
INDEX_PIP_I = INDEX["pip_I"]


def joint_error(model, result: FitResult, theta: np.ndarray) -> np.ndarray:
    return np.linalg.norm(result.joints - model.forward_batch(theta[None])[0], axis=1)


def inside(theta: np.ndarray) -> bool:
    return bool(np.all(theta >= LOWER) and np.all(theta <= UPPER))


def test_noise_free_frame_from_a_nearby_start_recovers_the_pose(model):
    pts, depth, mask = frame(model, POSE)
    start = np.clip(POSE + np.random.default_rng(0).normal(scale=4.0, size=21), LOWER, UPPER)
    assert joint_error(model, fit_frame(pts, model, init=start), POSE).mean() > 0  # sanity
    result = fit_frame(pts, model, init=start)
    assert joint_error(model, result, POSE).max() < 1.0
    assert result.residual_median_mm < 0.1
    assert result.converged and inside(result.theta)
    # with the depth image for the model-to-data term the same
    image = type("Seg", (), {"depth": depth, "mask": mask, "intrinsics": KINECT})()
    init = dict(zip(PARAMETER_NAMES, start, strict=True))
    with_image = fit_frame(pts, model, depth=image, init=init)
    assert joint_error(model, with_image, POSE).max() < 1.0


def test_results_stay_inside_the_ranges(model):
    # a pose at the edges of the ranges, and a start outside them (clamped, not refused)
    edge = POSE.copy()
    edge[[9, 11, 16, 19]] = [UPPER[9], UPPER[11], UPPER[16], UPPER[19]]
    pts, _, _ = frame(model, edge, noise_mm=2.0)
    start = edge.copy()
    start[[9, 11, 13]] = [120.0, 150.0, -20.0]
    result = fit_frame(pts, model, init=start)
    assert inside(result.theta)
    assert joint_error(model, result, edge).mean() < 5.0


def test_global_search_from_no_initial_pose(model):
    """Three poses, none given: the search is no sure thing (the benchmark measures its rate),
    but most land within 15 mm, and every result lies inside the ranges."""
    poses = [POSE, POSE.copy(), POSE.copy()]
    poses[1][3:6] = [-30.0, 60.0, 100.0]
    poses[2][3:6] = [40.0, 150.0, -20.0]
    poses[2][[9, 11, 12, 14]] = [60.0, 80.0, 50.0, 70.0]
    good = 0
    for i, theta in enumerate(poses):
        pts, _, _ = frame(model, theta, noise_mm=1.5, seed=i)
        result = fit_frame(pts, model)
        assert inside(result.theta)
        good += joint_error(model, result, theta).mean() < 15.0
    assert good >= 2


@pytest.mark.parametrize(
    "points, message",
    [
        (np.zeros((0, 3)), "empty"),
        ([], "empty"),
        (np.zeros((5, 3)) - [0, 0, 500], "5 points"),
        (np.full((100, 3), np.nan), "empty"),
        (np.zeros((100, 2)), "shape"),
        ("abc", "(P, 3)"),
    ],
)
def test_empty_or_tiny_cloud_is_a_clear_error(model, points, message):
    with pytest.raises(FitError, match=message.replace("(", r"\(").replace(")", r"\)")):
        fit_frame(points, model)
    with pytest.raises(ValueError):  # FitError is a ValueError: the CLI reports it in one line
        Tracker(model).update(points)


def test_points_behind_the_camera_are_refused(model):
    pts = np.random.default_rng(0).normal(size=(200, 3)) * 30 + [0, 0, 400]
    with pytest.raises(FitError, match="in front of the camera"):
        fit_frame(pts, model)


def test_result_json_is_the_file_format(model):
    pts, _, _ = frame(model, POSE)
    result = fit_frame(pts, model, init=POSE)
    out = result.to_json(index=7)
    assert out["index"] == 7
    assert list(out["theta"]) == list(PARAMETER_NAMES)
    assert list(out["joints"]) == list(JOINT_NAMES) and len(out["joints"]["I_tip"]) == 3
    assert set(out["residual_mm"]) == {"mean", "median"}
    assert isinstance(out["converged"], bool) and out["time_ms"] > 0


def _sequence(model, n=8):
    t = np.linspace(0.0, 1.0, n)[:, None]
    other = POSE.copy()
    other[:6] += [15.0, 10.0, 20.0, 10.0, 15.0, 15.0]
    other[[9, 11, 12, 14]] += [20.0, 30.0, 20.0, 30.0]
    return np.clip(POSE + (other - POSE) * t, LOWER, UPPER)


def test_tracker_follows_a_sequence_and_recovers_from_a_jump(model):
    poses = _sequence(model)
    tracker = Tracker(model)
    for i, theta in enumerate(poses):
        pts, _, _ = frame(model, theta, noise_mm=1.0, seed=i)
        result = tracker.update(pts[::6])
        assert inside(result.theta)
        assert joint_error(model, result, theta).mean() < 4.0, f"frame {i}"
    assert not result.recovered
    # the hand jumps away and turns: tracking fails, the global search finds it again
    jump = POSE.copy()
    jump[:6] = [-60.0, -20.0, -700.0, -10.0, 120.0, 90.0]
    pts, _, _ = frame(model, jump, noise_mm=1.0)
    result = tracker.update(pts[::6])
    assert result.recovered and tracker.recoveries == 1
    assert joint_error(model, result, jump).mean() < 15.0


def test_tracker_lost_hand_raises_and_searches_anew(model):
    tracker = Tracker(model)
    pts, _, _ = frame(model, POSE, noise_mm=1.0)
    tracker.update(pts[::6])
    assert tracker.previous is not None
    with pytest.raises(FitError):
        tracker.update(np.zeros((3, 3)))
    assert tracker.previous is None  # the next frame is searched globally
    tracker.update(pts[::6])
    tracker.reset()
    assert tracker.previous is None


def test_scale_calibration_finds_the_hand_size(model):
    big = model.with_scale(1.12)
    pts, depth, mask = frame(big, POSE, noise_mm=1.0)
    scaled, result = calibrate_scale(pts[::4], model, init=POSE)
    assert abs(scaled.geometry.scale - 1.12) < 0.03
    assert result.scale == pytest.approx(scaled.geometry.scale)
    assert result.residual_median_mm < 1.5
    plain = fit_frame(pts[::4], model, init=POSE)
    assert result.residual_mean_mm < plain.residual_mean_mm


def test_settings_are_checked():
    with pytest.raises(ValueError, match="max_points"):
        FitSettings().replace(observation={"max_points": -1})
    with pytest.raises(ValueError, match="scale_range"):
        FitSettings().replace(calibration={"scale_range": (1.2, 0.9)})
    assert FitSettings().replace(swarm={"particles": 8}).swarm.particles == 8


def test_finger_restarts_mend_several_fingers_in_one_pass(model):
    from handviz.fitting.energies import build_energy
    from handviz.fitting.observation import observe
    from handviz.fitting.search import finger_restarts
    from handviz.model.jacobians import model_data

    pts, depth, mask = frame(model, POSE)
    settings = FitSettings()
    image = type("Seg", (), {"depth": depth, "mask": mask, "intrinsics": KINECT})()
    energy = build_energy(model_data(model), observe(pts, image, settings), settings)
    settings = settings.replace(search={"restart_passes": 1})
    wrong = POSE.copy()
    wrong[[9, 11]] = [85.0, 110.0]  # index curled, ring and little too
    wrong[[15, 17, 18, 20]] = [90.0, 110.0, 90.0, 110.0]
    theta, _ = finger_restarts(energy, wrong, settings, together=True)
    error = np.linalg.norm(
        model.forward_batch(theta[None])[0] - model.forward_batch(POSE[None])[0], axis=1
    )
    assert error.max() < 3.0


def test_arm_orientations_point_the_fingers_along_the_arm():
    from scipy.spatial.transform import Rotation

    from handviz.fitting.search import arm_orientations

    rng = np.random.default_rng(3)
    for _ in range(5):
        truth = rng.uniform(LOWER[3:6], UPPER[3:6])  # yaw, pitch, roll inside the ranges
        true_rot = Rotation.from_euler("zxy", truth[[2, 0, 1]], degrees=True)
        axis = true_rot.as_matrix()[:, 1]  # the fingers' direction
        angles = arm_orientations(axis)
        assert np.all((angles >= LOWER[3:6]) & (angles <= UPPER[3:6]))
        rot = Rotation.from_euler("zxy", angles[:, [2, 0, 1]], degrees=True)
        np.testing.assert_allclose(
            rot.as_matrix()[:, :, 1], np.tile(axis, (len(angles), 1)), atol=1e-9
        )
        # turned about the arm every 20 degrees: one lies near the truth (by 10 degrees, more
        # where the next one falls outside the ranges)
        assert np.degrees((rot * true_rot.inv()).magnitude()).min() <= 20.0


def _finger_hidden(model, theta, segments=("I_middle", "I_distal")):
    """The frame's points without those of ``segments`` (a finger the data says nothing of)."""
    from handviz.model.jacobians import model_data

    pts, _, _ = frame(model, theta)
    prims = model_data(model.with_side("right")).primitives
    right = pts if not model.is_left else pts * [-1, 1, 1] + [2 * theta[0], 0, 0]
    frames = model.with_side("right").forward(theta).frame_array
    _, nearest, _ = prims.nearest(right, prims.world_transforms(frames[None]))
    return pts[~np.isin(np.array(prims.names)[nearest[0]], segments)]


@pytest.mark.parametrize("side", ["right", "left"])
def test_a_joint_target_holds_a_finger_the_data_leaves_open(model, side):
    hand = model.with_side(side)
    truth = POSE.copy()
    truth[INDEX_PIP_I] = 80.0  # the index curled, its last two phalanges without points
    points = _finger_hidden(hand, truth)
    start = truth.copy()
    start[INDEX_PIP_I] = 0.0
    tip = hand.forward(truth).joints["I_tip"]
    free = fit_frame(points, hand, init=start)
    held = fit_frame(points, hand, init=start, targets={"I_tip": tip})
    i_tip = JOINT_NAMES.index("I_tip")
    # without the target the fit leaves the index anywhere; with it, where it was put
    assert np.linalg.norm(free.joints[i_tip] - tip) > 30.0
    assert np.linalg.norm(held.joints[i_tip] - tip) < 10.0
    assert held.side == side and inside(held.theta)


def test_a_wrong_target_on_a_finger_the_data_sees_gives_way_to_the_data(model):
    pts, _, _ = frame(model, POSE)
    tip = model.forward(POSE).joints["M_tip"]
    fit = fit_frame(pts, model, init=POSE, targets={"M_tip": tip + [0.0, 0.0, 20.0]})
    # it moves less than a quarter of the way to the target
    assert np.linalg.norm(fit.joints[JOINT_NAMES.index("M_tip")] - tip) < 5.0


def test_joint_targets_need_a_start_and_name_their_problem(model):
    pts, _, _ = frame(model, POSE)
    with pytest.raises(FitError, match="need an initial pose"):
        fit_frame(pts, model, targets={"I_tip": (0.0, 0.0, -500.0)})
    with pytest.raises(FitError, match="unknown joint 'I_nail'"):
        fit_frame(pts, model, init=POSE, targets={"I_nail": (0.0, 0.0, -500.0)})
