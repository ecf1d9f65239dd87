"""08: find the hand in a depth frame (a random scene), then fit it and read the verdict.

python examples/08_find_the_hand.py [SEED]
"""

import sys

import numpy as np

from handviz import HandModel
from handviz.depth.scenes import random_scene
from handviz.depth.segmentation import segment_hands
from handviz.fitting import fit_frame
from handviz.pipeline import segmented_depth

seed = int(sys.argv[1]) if len(sys.argv) > 1 else 3
scene = random_scene(np.random.default_rng(seed), kind="frontal")
frame = scene.frame()
hands = segment_hands(frame)
print(f"{scene.kind} scene, a {scene.side} hand: {len(hands)} hand(s) found")
best = hands[0]
print("the best:", best.n_points, "points, cut:", best.info["cut"])
fit = fit_frame(
    best.points, HandModel(), depth=segmented_depth(best, frame.intrinsics), sides=("right", "left")
)
truth = scene.model().forward(scene.theta).joint_array
error = np.linalg.norm(fit.joints - truth, axis=1).mean()
print(
    f"fitted as a {fit.side} hand, {error:.1f} mm from the truth: {fit.quality.verdict}"
    f" ({fit.quality.reason})"
)
