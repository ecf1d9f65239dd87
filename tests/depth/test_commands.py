import sys

import numpy as np
import pytest

from handviz.cli import main
from handviz.depth.camera import SR305
from handviz.depth.recordings import open_recording
from handviz.depth.synthetic import synthesize
from tests.depth import fake_drivers


def test_synth_writes_a_recording_with_ground_truth(tmp_path, capsys):
    out = tmp_path / "fist.npz"
    assert main(["synth", "--motion", "open_to_fist", "--frames", "4", "--seed", "3",
                 "--out", str(out)]) == 0  # fmt: skip
    assert "wrote" in capsys.readouterr().out
    rec = open_recording(out)
    assert len(rec) == 4 and rec.theta.shape == (4, 21) and rec.fps == pytest.approx(30)
    assert rec.meta["motion"] == "open_to_fist" and "--seed 3" in rec.meta["command"]
    expected = synthesize("open_to_fist", 4, 3)
    np.testing.assert_array_equal(rec.depth_array(), expected["depth"])


def test_synth_without_wall_or_noise(tmp_path):
    out = tmp_path / "bare.npz"
    assert main(["synth", "--frames", "2", "--no-wall", "--no-noise", "--out", str(out)]) == 0
    rec = open_recording(out)
    assert rec.meta["wall_mm"] is None and rec.meta["noise"] is False
    depth = rec[1].depth
    assert (depth == 0).mean() > 0.3  # nothing behind the torso and the arm
    assert "--no-wall" in rec.meta["command"] and "--no-noise" in rec.meta["command"]


def test_synth_options_are_checked(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["synth", "--motion", "wave", "--out", str(tmp_path / "x.npz")])
    with pytest.raises(SystemExit):
        main(["synth", "--frames", "0", "--out", str(tmp_path / "x.npz")])
    assert main(["synth", "--frames", "1", "--out", str(tmp_path / "x.txt")]) == 2
    assert ".npz" in capsys.readouterr().err


def test_record_a_recording_and_a_synthetic_source(tmp_path):
    src = tmp_path / "src.npz"
    main(["synth", "--motion", "pinch", "--frames", "6", "--no-noise", "--out", str(src)])
    out = tmp_path / "copy.npz"
    assert main(["record", str(src), "--out", str(out), "--frames", "4"]) == 0
    copy, orig = open_recording(out), open_recording(src)
    np.testing.assert_array_equal(copy.depth_array(), orig.depth_array()[:4])
    np.testing.assert_allclose(copy.theta, orig.theta[:4])
    out2 = tmp_path / "synth.npz"
    assert main(["record", "synthetic:pointing", "--seconds", "0.1", "--out", str(out2)]) == 0
    rec = open_recording(out2)
    assert len(rec) == 3 and rec.theta is not None  # frames at 0, 1/30, 2/30 s


def test_record_the_sr305_folder(tmp_path, sr305_dir):
    out = tmp_path / "sr305.npz"
    folder = sr305_dir / "20210326-231615"
    assert main(["record", str(folder), "--sensor", "sr305", "--out", str(out)]) == 0
    rec = open_recording(out)
    assert len(rec) == 11 and rec.intrinsics == SR305 and rec.theta is None
    np.testing.assert_allclose(rec.timestamps[1], 20 / 30)
    source = open_recording(folder, sensor="sr305")
    np.testing.assert_allclose(rec[3].depth, source[3].depth, atol=0.5)


def test_record_a_sensor_that_is_unplugged_keeps_what_it_got(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "freenect", fake_drivers.freenect(n_frames=5))
    out = tmp_path / "kinect.npz"
    assert main(["record", "kinect", "--out", str(out)]) == 1
    assert "ended early" in capsys.readouterr().err
    assert len(open_recording(out)) == 5


def test_record_errors(tmp_path, monkeypatch, capsys):
    assert main(["record", "webcam", "--out", str(tmp_path / "w.npz")]) == 2
    assert "unknown source 'webcam'" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    assert main(["record", "realsense", "--out", str(tmp_path / "r.npz")]) == 2
    assert "handviz[realsense]" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["record", "kinect", "--intrinsics", "1,2,3", "--out", str(tmp_path / "k.npz")])
    assert not list(tmp_path.iterdir())


def test_synth_random_scenes_writes_labels_and_what_each_frame_shows(tmp_path, capsys):
    out = tmp_path / "scenes.npz"
    argv = ["synth", "--scene", "random", "--frames", "3", "--seed", "2", "--sensor", "sr305"]
    assert main([*argv, "--out", str(out)]) == 0
    assert "random scenes" in capsys.readouterr().out
    rec = open_recording(out)
    assert rec.intrinsics == SR305 and rec.labels.shape == (3, 480, 640)
    assert rec.theta.shape == (3, 21)
    kinds = [f["kind"] for f in rec.meta["frames"]]
    assert len(kinds) == 3 and all(f["side"] in ("right", "left") for f in rec.meta["frames"])
    assert (rec.labels == 1).any(axis=(1, 2)).all()  # a hand in every frame
    assert main(["synth", "--scene", "random", "--sensor", "webcam", "--out", str(out)]) == 2
    assert "unknown --sensor 'webcam'" in capsys.readouterr().err
