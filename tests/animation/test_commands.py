"""`handviz synth --animation`, `handviz mesh --animation` (and --pose, still the model's) and
`handviz animation`."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from handviz.animation import Animation, load_animation, save_animation
from handviz.animation.gltf import animation_glb
from handviz.cli import main
from handviz.depth.recordings import open_recording
from handviz.depth.synthetic import render_depth
from handviz.model import HandModel


@pytest.fixture
def anim_file(tmp_path):
    def make(side: str = "right"):
        anim = Animation(
            [0.0, 0.3, 0.5],
            [
                {"x": -120, "y": -90, "z": -650, "mcp_z_T": -30},
                {"x": -100, "y": -80, "z": -640, "pitch": 20, "mcp_x_I": 80, "pip_I": 100},
                {"x": -90, "y": -90, "z": -620, "roll": 30, "mcp_x_M": 60},
            ],
            fps=10,
            side=side,
        )
        return anim, save_animation(anim, tmp_path / f"{side}.json")

    return make


@pytest.mark.parametrize("side", ["right", "left"])
def test_synth_renders_the_animation_with_its_poses_as_ground_truth(
    tmp_path, anim_file, side, capsys
):
    anim, path = anim_file(side)
    out = tmp_path / "rec.npz"
    argv = ["synth", "--animation", str(path), "--no-noise", "--no-wall", "--out", str(out)]
    assert main(argv) == 0
    assert "6 frames" in capsys.readouterr().out
    rec = open_recording(out)
    np.testing.assert_array_equal(rec.theta, anim.frames())  # the ground truth
    np.testing.assert_allclose(rec.timestamps, np.arange(6) / 10)
    assert rec.meta["side"] == side and rec.meta["motion"] == path.name
    assert "--animation" in rec.meta["command"] and "--frames" not in rec.meta["command"]
    model, other = HandModel(side=side), HandModel(side="right" if side == "left" else "left")
    for k in (0, 3, 5):
        hand = render_depth(model, rec.theta[k])
        on_hand = hand > 0
        assert on_hand.sum() > 500
        near = np.abs(rec[k].depth[on_hand].astype(float) - np.rint(hand[on_hand])) <= 1
        assert near.mean() > 0.95  # the frame shows this hand in this pose
        mirrored = render_depth(other, rec.theta[k]) > 0
        assert (mirrored != on_hand).sum() > 100  # not the other hand


def test_synth_with_sensor_noise_moves_with_the_animation(tmp_path, anim_file):
    anim, path = anim_file()
    out = tmp_path / "noisy.npz"
    assert main(["synth", "--animation", str(path), "--seed", "2", "--out", str(out)]) == 0
    rec = open_recording(out)
    assert len(rec) == 6 and rec.meta["noise"] is True
    hand = [render_depth(HandModel(), rec.theta[k]) > 0 for k in (0, 5)]
    assert (hand[0] != hand[1]).sum() > 200  # the hand moved
    for k, on_hand in zip((0, 5), hand, strict=True):
        assert np.count_nonzero(rec[k].depth[on_hand]) > 0.8 * on_hand.sum()  # readings there


def test_synth_animation_options_are_checked(tmp_path, anim_file, capsys):
    _, path = anim_file()
    out = str(tmp_path / "x.npz")
    with pytest.raises(SystemExit):  # one or the other
        main(["synth", "--animation", str(path), "--motion", "pinch", "--out", out])
    assert "not allowed with argument" in capsys.readouterr().err
    assert main(["synth", "--animation", str(path), "--frames", "4", "--out", out]) == 2
    assert "--frames and --fps come from the animation" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"version": 1, "keys": [{"t": 0, "theta": {"pip_M": 200}}]}))
    assert main(["synth", "--animation", str(bad), "--out", out]) == 2
    err = capsys.readouterr().err
    assert "key 0 (t = 0 s)" in err and "'pip_M' = 200 deg is out of its range" in err
    assert not (tmp_path / "x.npz").exists()


@pytest.mark.parametrize("side", ["right", "left"])
def test_mesh_writes_an_animation_as_an_animated_glb(tmp_path, anim_file, side, capsys):
    anim, path = anim_file(side)
    out = tmp_path / "anim.glb"
    assert main(["mesh", "--animation", str(path), "--out", str(out)]) == 0
    assert "16 animated nodes" in capsys.readouterr().out
    assert out.read_bytes() == animation_glb(load_animation(path), HandModel(side=side))


def test_mesh_animation_errors(tmp_path, anim_file, capsys):
    _, path = anim_file()
    assert main(["mesh", "--animation", str(path), "--out", str(tmp_path / "a.obj")]) == 2
    assert "an animation is written as an animated glTF binary (.glb)" in capsys.readouterr().err
    pose = tmp_path / "pose.json"
    pose.write_text('{"theta": {"pip_I": 30}}')
    argv = ["mesh", "--animation", str(path), "--pose", str(pose), "--out", str(tmp_path / "a.glb")]
    assert main(argv) == 2
    assert "--animation takes neither" in capsys.readouterr().err
    assert not list(tmp_path.glob("a.*"))


def test_mesh_of_a_pose_is_still_the_models(tmp_path):
    pose = tmp_path / "pose.json"
    pose.write_text('{"theta": {"pip_I": 30, "pitch": 40}}')
    out = tmp_path / "pose.ply"
    assert main(["mesh", "--pose", str(pose), "--out", str(out)]) == 0
    loaded = trimesh.load(out, force="mesh")
    expected = HandModel().mesh({"pip_I": 30, "pitch": 40})
    np.testing.assert_allclose(loaded.bounds, expected.bounds, atol=1e-4)


def test_the_animation_command_checks_a_file_and_writes_its_poses(tmp_path, anim_file, capsys):
    anim, path = anim_file()
    out = tmp_path / "poses.npz"
    assert main(["animation", str(path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "3 keys over 0.5 s, 10 fps (6 frames), right hand" in text
    with np.load(out) as data:
        np.testing.assert_array_equal(data["theta"], anim.frames())
    assert main(["animation", str(path), "--out", str(tmp_path / "poses.glb")]) == 2
    assert "not '.glb'" in capsys.readouterr().err
