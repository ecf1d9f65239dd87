"""Random scenes: what they draw is what they say (pose, side, labels), in every kind of view."""

from __future__ import annotations

import numpy as np
import pytest

from handviz.depth.camera import backproject
from handviz.depth.labels import ARM, HAND, LABEL_CLASSES
from handviz.depth.recordings import open_recording, save_recording
from handviz.depth.scenes import SCENE_KINDS, SceneOptions, random_scene, scene_recording
from handviz.model.parameters import LOWER, UPPER
from handviz.model.sdf import signed_distance


@pytest.mark.parametrize("kind", sorted(SCENE_KINDS))
def test_each_kind_draws_the_posed_hand_it_names(kind):
    with_arm = 0
    for seed in range(3):
        scene = random_scene(np.random.default_rng([seed, 5]), kind=kind)
        assert scene.kind == kind and scene.side in ("right", "left")
        assert (scene.theta >= LOWER).all() and (scene.theta <= UPPER).all()
        assert scene.labels.dtype == np.uint8 and scene.labels.max() < len(LABEL_CLASSES)
        assert (scene.labels[scene.target] == HAND).all()
        seen = scene.target & (scene.depth > 0)
        assert seen.sum() >= 250
        # the hand's pixels lie on the model of its pose, side and size (the drawn hand is a
        # little rounder and thicker than the model: a few mm)
        model = scene.model()
        points = backproject(scene.depth, scene.intrinsics, seen)
        frames = model.forward(scene.theta).frame_array
        d = np.abs(signed_distance(points, model.primitives(), frames))
        assert np.median(d) < 6.0, (kind, seed, scene.side, np.median(d))
        with_arm += bool((scene.labels == ARM).any())
    # an arm holds the hand (it may hide behind the hand, pointing at the camera)
    assert with_arm >= 2


def test_scenes_repeat_from_their_seed_and_keep_to_the_options():
    a = random_scene(np.random.default_rng(7))
    b = random_scene(np.random.default_rng(7))
    np.testing.assert_array_equal(a.depth, b.depth)
    options = SceneOptions(sides=("left",), sensors=("sr305",), distance_mm=(350.0, 500.0))
    for seed in range(4):
        scene = random_scene(np.random.default_rng(seed), options)
        assert scene.side == "left" and scene.sensor.name == "sr305"
        z = -scene.model().forward(scene.theta).joints["wrist"][2]
        assert 250.0 < z < 650.0
    with pytest.raises(ValueError, match="unknown scene kind 'kitchen'"):
        SceneOptions(kinds=("kitchen",))
    with pytest.raises(ValueError, match="unknown sensor"):
        SceneOptions(sensors=("webcam",))


def test_a_recording_of_random_scenes_keeps_its_labels(tmp_path):
    out = scene_recording(3, seed=4, sensor="kinect_v1")
    scenes = out.pop("scenes")
    path = save_recording(tmp_path / "scenes.npz", **out, meta={"frames": scenes})
    rec = open_recording(path)
    np.testing.assert_array_equal(rec.labels, out["labels"])
    np.testing.assert_array_equal(rec.theta, out["theta"])
    assert [f["kind"] for f in rec.meta["frames"]] == [s["kind"] for s in scenes]
    with pytest.raises(ValueError, match="'labels' must be uint8"):
        save_recording(tmp_path / "bad.npz", **{**out, "labels": out["labels"][:, :2]})
