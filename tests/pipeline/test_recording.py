"""Whole recordings: the task function, the fit file, and `handviz fit`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handviz.cli import main
from handviz.depth.recordings import save_recording
from handviz.depth.synthetic import synthesize
from handviz.fitting import FitSettings
from handviz.model.geometry import JOINT_NAMES
from handviz.model.parameters import LOWER, PARAMETER_NAMES, UPPER
from handviz.pipeline import fit_recording, write_fit_file


@pytest.fixture(scope="module")
def recording(tmp_path_factory, model):
    """Four seeded frames of `handviz synth` data (Kinect noise on), and one without a hand."""
    rec = synthesize("open_to_fist", n_frames=4, seed=3, noise=True, model=model)
    depth = np.concatenate([rec["depth"], np.zeros_like(rec["depth"][:1])])
    theta = np.concatenate([rec["theta"], rec["theta"][-1:]])
    path = tmp_path_factory.mktemp("rec") / "fist.npz"
    save_recording(path, depth, rec["intrinsics"], np.arange(5) / 30.0, theta)
    return path


def test_fit_recording_writes_the_file_format(recording, model):
    calls = []
    content = fit_recording(recording, progress=lambda done, total: calls.append((done, total)))
    assert calls[-1] == (5, 5)
    frames = content["frames"]
    assert [f["index"] for f in frames] == [0, 1, 2, 3, 4]
    for f in frames[:4]:
        assert list(f["theta"]) == list(PARAMETER_NAMES)
        theta = np.array(list(f["theta"].values()))
        assert np.all(theta >= LOWER - 1e-3) and np.all(theta <= UPPER + 1e-3)
        assert list(f["joints"]) == list(JOINT_NAMES)
        assert set(f["residual_mm"]) == {"mean", "median"} and f["time_ms"] > 0
        assert f["joint_error_mm"]["mean"] < 15.0  # ground truth is in the recording
    # the frame without a hand is recorded as such, not a crash
    assert "error" in frames[4] and frames[4]["converged"] is False
    summary = content["summary"]
    assert summary["frames"] == 5 and summary["fitted"] == 4 and summary["failed"] == 1
    assert summary["mode"] == "track" and "joint_error_mm" in summary
    json.dumps(content)  # the content is plain JSON
    # every setting of the fit, one object a part
    assert FitSettings.from_dict(json.loads(json.dumps(summary["settings"]))) == FitSettings()


def test_write_fit_file_is_atomic(tmp_path):
    out = tmp_path / "fits.json"
    write_fit_file(out, {"frames": [], "summary": {"a": 1}})
    assert json.loads(out.read_text())["summary"] == {"a": 1}
    with pytest.raises(TypeError):
        write_fit_file(out, {"frames": [object()]})  # cannot be written
    assert json.loads(out.read_text())["summary"] == {"a": 1}  # the old file is intact
    assert [p.name for p in tmp_path.iterdir()] == ["fits.json"]  # no temporary file left


def test_cli_fits_a_recording_and_reports_the_joint_error(recording, tmp_path, capsys):
    out = tmp_path / "out.json"
    code = main(["fit", str(recording), "--out", str(out), "--max-frames", "2", "--quiet"])
    assert code == 0
    content = json.loads(out.read_text())
    assert len(content["frames"]) == 2
    printed = capsys.readouterr().out
    assert "mean joint error" in printed and "fingertips" in printed and str(out) in printed


def test_cli_fits_several_recordings_in_parallel(recording, tmp_path):
    other = tmp_path / "second.npz"
    other.write_bytes(recording.read_bytes())
    outdir = tmp_path / "fits"
    argv = ["fit", str(recording), str(other), "--out", str(outdir), "--no-track"]
    code = main(argv + ["--max-frames", "1", "--jobs", "2", "--quiet"])
    assert code == 0
    files = sorted(p.name for p in outdir.iterdir())
    assert files == ["fist.fits.json", "second.fits.json"]
    for name in files:
        content = json.loads((outdir / name).read_text())
        assert content["summary"]["mode"] == "per-frame" and len(content["frames"]) == 1


def test_cli_bad_input_is_one_clear_line(tmp_path, capsys):
    assert main(["fit", str(tmp_path / "missing.npz")]) == 2
    assert "missing.npz does not exist" in capsys.readouterr().err
    (tmp_path / "a.npz").write_bytes(b"not a recording")
    assert main(["fit", str(tmp_path / "a.npz"), "--out", str(tmp_path / "x.json"), "--quiet"])
    err = capsys.readouterr().err
    assert "a.npz" in err and "Traceback" not in err
    assert not (tmp_path / "x.json").exists()


def test_cli_fits_real_sr305_frames(sr305_dir, tmp_path):
    out = tmp_path / "real.json"
    seq = sr305_dir / "20210326-231615"
    argv = ["fit", str(seq), "--sensor", "sr305", "--calibrate", "--max-frames", "2", "--quiet"]
    assert main(argv + ["--out", str(out)]) == 0
    content = json.loads(out.read_text())
    assert content["summary"]["fitted"] == 2
    assert 0.7 < content["summary"]["scale"] < 1.3
    # the hand is explained to a few millimetres (the benchmark measures all 19 frames)
    assert all(f["residual_mm"]["median"] < 6.0 for f in content["frames"])
