"""Annotations as ground truth in `handviz fit` (and the library's fits), and `handviz annotate`:
from a fit file, set, propagate, list, export, and its errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handviz.cli import COMMANDS, main
from handviz.cluster.task import fit_chunk
from handviz.depth.recordings import open_recording
from handviz.model.parameters import FINGER_ANGLES, INDEX, PARAMETER_NAMES, POSITION
from handviz.model.presets import preset_theta
from handviz.pipeline import fit_recording
from handviz.pipeline.annotations import Annotations
from tests.pipeline.conftest import N_FRAMES


def annotate_truth_differently(path) -> Annotations:
    """Frame 1: the true pose moved 20 mm along x; frame 2: the true pose of a left hand."""
    rec = open_recording(path)
    store = Annotations.beside(path, len(rec))
    moved = rec.theta[1].copy()
    moved[INDEX["x"]] += 20.0
    store.set(1, moved)
    store.set(2, rec.theta[2], side="left")
    return store


def test_handviz_fit_measures_against_the_annotations(fist_npz, tmp_path, capsys):
    annotate_truth_differently(fist_npz)
    out = tmp_path / "fits.json"
    assert main(["fit", str(fist_npz), "--out", str(out), "--quiet"]) == 0
    content = json.loads(out.read_text())
    errors = [f["joint_error_mm"] for f in content["frames"]]
    assert [e["truth"] for e in errors] == ["recording", "annotation", "annotation"] + [
        "recording"
    ] * (N_FRAMES - 3)
    right = [e["mean"] for k, e in enumerate(errors) if k not in (1, 2)]
    assert max(right) < 5.0  # the fits are good ...
    assert 15.0 < errors[1]["mean"] < 25.0  # ... so frame 1 is off by the 20 mm it was moved
    assert errors[2]["mean"] > 3 * max(right)  # and frame 2 is measured against a left hand
    truth = content["summary"]["truth"]
    assert truth == {
        "annotation": 2,
        "recording": N_FRAMES - 2,
        "annotations_file": "fist.poses.json",
    }
    assert "against 2 annotated poses and 6 of the recording's poses" in capsys.readouterr().out


def test_the_library_and_the_cluster_task_measure_against_the_annotations(fist_npz):
    annotate_truth_differently(fist_npz)
    content = fit_recording(fist_npz, max_frames=3)
    assert [f["joint_error_mm"]["truth"] for f in content["frames"]] == [
        "recording", "annotation", "annotation",
    ]  # fmt: skip
    assert content["summary"]["truth"]["annotation"] == 2
    chunk = fit_chunk(fist_npz, 1, 3)  # the engines' task, on a chunk of the recording
    assert [f.truth for f in chunk.frames] == ["annotation", "annotation"]
    assert 15.0 < chunk.frames[0].joint_error_mm.mean() < 25.0


@pytest.fixture
def fit_file(fist_npz, tmp_path):
    out = tmp_path / "fist.fits.json"
    assert main(["fit", str(fist_npz), "--out", str(out), "--quiet"]) == 0
    return out


def edit(path, change) -> None:
    content = json.loads(path.read_text())
    change(content)
    path.write_text(json.dumps(content))


def test_annotate_from_a_fit_file(fist_npz, fit_file, capsys):
    assert main(["annotate", str(fist_npz), "--from", str(fit_file)]) == 0
    assert f"annotated {N_FRAMES} frames from {fit_file}" in capsys.readouterr().out
    store = Annotations.beside(fist_npz, N_FRAMES)
    frames = json.loads(fit_file.read_text())["frames"]
    for f in frames:
        mark = store.annotation(f["index"])
        assert np.array_equal(mark.theta, [f["theta"][n] for n in PARAMETER_NAMES])
        assert (mark.side, mark.source, mark.detail) == (f["side"], "fit file", str(fit_file))


def test_annotate_from_a_fit_file_takes_only_ok_verdicts_when_asked(fist_npz, fit_file, capsys):
    def change(content):
        content["frames"][2]["quality"]["verdict"] = "doubtful"
        content["frames"][5] = {"index": 5, "error": "no hand", "converged": False}

    edit(fit_file, change)
    assert main(["annotate", str(fist_npz), "--from", str(fit_file), "--ok-only", "--list"]) == 0
    printed = capsys.readouterr().out
    assert "left out, verdict not ok: 2" in printed and "without a fit: 5" in printed
    store = Annotations.beside(fist_npz, N_FRAMES)
    assert sorted(store.annotations()) == [0, 1, 3, 4, 6, 7]
    assert "frames           2  empty" in printed and "(6 annotated" in printed


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda c: c["summary"].update(recording="/elsewhere/other.npz"),
            "a fit file of the recording /elsewhere/other.npz, not of",
        ),
        (
            lambda c: c["frames"][3].update(index=99),
            f"frame 99 is out of range: fist.npz has {N_FRAMES} frames",
        ),
        (
            lambda c: c["frames"][1]["theta"].update(pip_I=500),
            "frame 1: parameter 'pip_I' = 500 deg is out of its range",
        ),
        (lambda c: c.pop("summary"), "not a fit file"),
    ],
)
def test_annotate_from_a_bad_fit_file_names_the_problem(
    fist_npz, fit_file, capsys, change, message
):
    edit(fit_file, change)
    assert main(["annotate", str(fist_npz), "--from", str(fit_file)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not Annotations.beside(fist_npz, N_FRAMES).path.exists()  # nothing written


def test_annotate_sets_propagates_lists_and_exports(fist_npz, tmp_path, capsys):
    rec = open_recording(fist_npz)
    pose_file = tmp_path / "pose.json"
    pose_file.write_text(
        json.dumps({"theta": dict(zip(PARAMETER_NAMES, rec.theta[0], strict=True))})
    )
    out = tmp_path / "annotated.npz"
    argv = ["annotate", str(fist_npz), "--set", "0", str(pose_file), "--propagate", "0"]
    assert main([*argv, "--quiet", "--export", str(out), "--fill", "fitted", "--list"]) == 0
    printed = capsys.readouterr().out
    assert "from frame 0 forwards" in printed and "reached the last frame" in printed
    assert "frames         1-7  fitted" in printed and f"wrote {out}" in printed
    exported = open_recording(out)
    store = Annotations.beside(fist_npz, N_FRAMES)
    assert np.array_equal(exported.theta[0], rec.theta[0])
    assert np.array_equal(exported.theta[4], store.fitted()[4].theta)
    # a preset bends the fingers of the frame's own pose (here the fitted one)
    assert main(["annotate", str(fist_npz), "--set", "4", "fist", "--side", "left"]) == 0
    mark = store.annotation(4)
    assert np.array_equal(mark.theta[POSITION], store.fitted()[4].theta[POSITION])
    assert np.array_equal(mark.theta[FINGER_ANGLES], preset_theta("fist")[FINGER_ANGLES])
    assert mark.side == "left" and mark.source == "user"
    assert main(["annotate", str(fist_npz), "--remove", "4", "--accept", "5-6"]) == 0
    assert store.states()[4:7] == ["fitted", "annotated", "annotated"]
    assert store.annotation(5).source == "fitted"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "0", "fits"], "neither a pose file"),
        (["--set", "0", "fist", "--set", "8", "fist"], "frame 8 is out of range"),
        (["--propagate", "3"], "frame 3 has no annotation to propagate from"),
        (["--set", "0", "fist", "--propagate", "first"], "takes a frame number or 'all'"),
        (["--set", "0", "fist", "--propagate", "8"], "--propagate: frame 8 is out of range"),
        (["--set", "0", "fist", "--accept", "1-9"], "frame 9 is out of range"),
        (["--set", "0", "fist", "--export", "TMP/out.txt"], "native recording (.npz)"),
        (["--remove", "2-x"], "expected numbers and ranges"),
        (["--export", "TMP/out.npz"], "frames have no annotation"),
    ],
)
def test_annotate_errors_name_the_problem(fist_npz, tmp_path, capsys, args, message):
    args = [a.replace("TMP", str(tmp_path)) for a in args]
    assert main(["annotate", str(fist_npz), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not Annotations.beside(fist_npz, N_FRAMES).path.exists()  # nothing was written
    assert not (tmp_path / "out.npz").exists()


def test_annotate_is_a_command():
    assert COMMANDS["annotate"][0] == "handviz.pipeline.commands"


def test_a_bundled_demos_annotations_are_kept_in_the_users_folder_by_every_command(
    fist_npz, tmp_path, monkeypatch, capsys
):
    # fist_npz stands for a bundled demo: its folder is the demo data's; the user's folder apart
    user = tmp_path / "user"
    monkeypatch.setenv("HANDVIZ_DEMO_DATA", str(fist_npz.parent))
    monkeypatch.setenv("HANDVIZ_ANNOTATIONS_DIR", str(user))
    assert main(["annotate", str(fist_npz), "--set", "1", "fist", "--quiet"]) == 0
    assert (user / "demo" / "fist.poses.json").is_file()
    assert not (fist_npz.parent / "fist.poses.json").exists()  # the demo data stays as shipped
    # handviz fit finds them there: frame 1 is measured against the annotation
    out = tmp_path / "fits.json"
    assert main(["fit", str(fist_npz), "--out", str(out), "--quiet", "--max-frames", "2"]) == 0
    truth = [f["joint_error_mm"]["truth"] for f in json.loads(out.read_text())["frames"]]
    assert truth == ["recording", "annotation"]
