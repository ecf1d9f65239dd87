"""07: a keyframe animation: sample it, and export an animated GLB any glTF viewer plays.

python examples/07_animation.py [OUT.glb]
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

from handviz.animation import Animation
from handviz.animation.gltf import save_glb

anim = Animation(times=[0.0, 1.0, 2.0], thetas=["open hand", {"pitch": 90}, "fist"], fps=30)
print("keys:", len(anim), "duration", anim.duration, "s")
poses = anim.sample(np.linspace(0.0, 2.0, 5))
print("pitch over time:", poses[:, 4].round(1))
out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp()) / "hand.glb"
save_glb(anim, out)
print(f"wrote {out} ({out.stat().st_size / 1e3:.0f} kB)")
