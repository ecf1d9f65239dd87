"""Atomic file writes: whole or not at all, with the mode the umask gives."""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import pytest

from handviz.files import write_atomic
from handviz.pipeline import write_fit_file


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_files_get_the_mode_the_umask_gives(tmp_path):
    old = os.umask(0o022)
    try:
        write_fit_file(tmp_path / "a.fits.json", {"frames": []})
        write_atomic(tmp_path / "b.bin", b"x")
        os.umask(0o077)
        write_atomic(tmp_path / "private.bin", b"x")
    finally:
        os.umask(old)
    assert _mode(tmp_path / "a.fits.json") == 0o644  # not mkstemp's 0600
    assert _mode(tmp_path / "b.bin") == 0o644
    assert _mode(tmp_path / "private.bin") == 0o600


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "f.txt"
    write_atomic(target, "old")

    def broken(fh):
        fh.write(b"half of the new")
        raise RuntimeError("the writer failed")

    with pytest.raises(RuntimeError):
        write_atomic(target, broken)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]


def test_the_command_line_help_imports_nothing_heavy():
    # `handviz --help` lists the commands without importing numpy, the viewer or trimesh
    code = (
        "import sys, contextlib, io\n"
        "from handviz import cli\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try: cli.main(['--help'])\n"
        "    except SystemExit: pass\n"
        "print(sorted(m for m in ('numpy', 'viser', 'trimesh', 'scipy') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
