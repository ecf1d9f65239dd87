"""03: fit a recording frame after frame, and read how far to trust each fit.

python examples/03_fit_a_recording.py [RECORDING] [FRAMES]
"""

import sys

from handviz.pipeline import fit_recording
from handviz.resources import resource_dir

path = sys.argv[1] if len(sys.argv) > 1 else resource_dir("demo_data") / "open_to_fist.npz"
frames = int(sys.argv[2]) if len(sys.argv) > 2 else 10
content = fit_recording(path, max_frames=frames, side="right")  # tracking, as `handviz fit`
for frame in content["frames"]:
    if "error" in frame:
        print(frame["index"], "no hand:", frame["error"])
        continue
    q = frame["quality"]
    print(
        f"frame {frame['index']:3d}: residual {frame['residual_mm']['median']:.2f} mm, "
        f"{q['verdict']} ({q['reason']})"
    )
summary = content["summary"]
print("verdicts:", summary["verdicts"], "mean joint error", summary.get("joint_error_mm"))
