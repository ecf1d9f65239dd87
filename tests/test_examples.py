"""The numbered examples run as a newcomer would run them, and print what they promise."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import REPO, free_port

EXAMPLES = sorted((REPO / "examples").glob("[0-9][0-9]_*.py"))
#: what each example must print (and its arguments)
EXPECT = {
    "01_forward_kinematics.py": ([], ["index tip", "1000 poses -> (1000, 20, 3)", "left index"]),
    "02_rest_client.py": ([], ["POST /fk: index tip", "3 poses", "out of range: 422"]),
    "03_fit_a_recording.py": ([], ["frame   0:", "verdicts:"]),
    "04_chain_factor_by_factor.py": ([], ["T(theta) = T8 T5 T6 T7", "the same point"]),
    "05_custom_viewer.py": (["--seconds", "2", "--port", "PORT"], ["viewer: http://127.0.0.1"]),
    "06_inverse_kinematics.py": ([], ["reach 0.00 mm", "out of reach"]),
    "07_animation.py": (["OUT"], ["keys: 3", "wrote"]),
    "08_find_the_hand.py": ([], ["hand(s) found", "from the truth"]),
}


def test_every_example_is_listed():
    assert sorted(e.name for e in EXAMPLES) == sorted(EXPECT)


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda p: p.name)
def test_an_example_runs(example, tmp_path):
    args, expected = EXPECT[example.name]
    args = [str(free_port()) if a == "PORT" else str(tmp_path / "x.glb") if a == "OUT" else a
            for a in args]  # fmt: skip
    out = subprocess.run(
        [sys.executable, str(example), *args],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=tmp_path,  # not the checkout: the examples find their files themselves
    )
    assert out.returncode == 0, out.stderr[-2000:]
    for text in expected:
        assert text in out.stdout, (text, out.stdout[-2000:])
