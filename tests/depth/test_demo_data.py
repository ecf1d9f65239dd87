import shlex
from pathlib import Path

import numpy as np
import pytest

from handviz.depth.recordings import open_recording
from handviz.depth.segmentation import segment_hand
from handviz.depth.synthetic import KinectNoise, SyntheticScene

DEMO = Path(__file__).resolve().parents[2] / "demo_data"
FILES = sorted(DEMO.glob("*.npz"))


def test_demo_folder_is_small_and_documented():
    assert len(FILES) >= 2
    assert sum(f.stat().st_size for f in DEMO.iterdir()) < 20e6
    readme = (DEMO / "README.md").read_text()
    for f in FILES:
        assert f.name in readme and open_recording(f).meta["command"].split(" --out ")[0] in readme


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_demo_recording_is_what_its_command_makes(path, model):
    rec = open_recording(path)
    assert rec.fps == pytest.approx(30.0) and rec.duration >= 3.0 and rec.theta is not None
    args = shlex.split(rec.meta["command"])
    opt = {args[i]: args[i + 1] for i in range(2, len(args) - 1) if args[i].startswith("--")}
    noise = KinectNoise(wall_mm=None) if "--no-wall" in args else KinectNoise()
    scene = SyntheticScene(opt["--motion"], int(opt["--frames"]), int(opt["--seed"]), noise=noise)
    assert len(scene) == len(rec)
    np.testing.assert_allclose(rec.theta, scene.thetas, atol=1e-9)
    for k in (0, len(rec) - 1):  # the same frames again (1 mm leeway for rounding)
        diff = np.abs(rec[k].depth - scene.depth(k))
        assert (diff <= 1).mean() > 0.999
    # and the segmentation cuts the hand at its true wrist
    frame = rec[len(rec) // 2]
    seg = segment_hand(frame)
    wrist = model.forward(frame.theta).joints["wrist"]
    assert abs((wrist - seg.info["wrist"]) @ seg.info["axis"]) < 30.0
