"""`handviz mesh --pose`: a pose file, or a preset's name; anything else is one clear error."""

from __future__ import annotations

import json

import pytest

from handviz.cli import main
from handviz.model.mesh import export_mesh
from handviz.model.presets import PRESETS, preset_theta


def test_mesh_of_a_preset_is_the_presets_mesh(model, tmp_path, capsys):
    out = tmp_path / "hand.glb"
    assert main(["mesh", "--pose", "fist", "--out", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    assert out.read_bytes() == export_mesh(model.mesh(preset_theta("fist")), "glb")
    assert out.read_bytes() != export_mesh(model.mesh({}), "glb")


def test_a_presets_name_may_be_spelled_freely(model, tmp_path):
    out = tmp_path / "hand.ply"
    assert main(["mesh", "--pose", "Open_Hand", "--out", str(out)]) == 0
    assert out.read_bytes() == export_mesh(model.mesh(preset_theta("open hand")), "ply")


def test_a_file_that_exists_is_read_as_a_pose_file(model, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "fist").write_text(json.dumps({"theta": {"pip_I": 30}}))  # named like a preset
    assert main(["mesh", "--pose", "fist", "--out", "hand.ply"]) == 0
    assert (tmp_path / "hand.ply").read_bytes() == export_mesh(model.mesh({"pip_I": 30}), "ply")


def test_neither_file_nor_preset_is_one_error_naming_both(tmp_path, capsys):
    out = tmp_path / "hand.glb"
    assert main(["mesh", "--pose", "fsit", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'fsit'" in err
    assert "pose file" in err and "no such file" in err and "preset" in err
    for name in PRESETS:
        assert name in err
    assert not out.exists()


@pytest.mark.parametrize("content", ["{", '"fist"'])
def test_a_bad_pose_file_is_named(tmp_path, capsys, content):
    pose = tmp_path / "pose.json"
    pose.write_text(content)
    assert main(["mesh", "--pose", str(pose), "--out", str(tmp_path / "h.glb")]) == 2
    assert str(pose) in capsys.readouterr().err
