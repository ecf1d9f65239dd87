"""Test frames of the posed model alone, from handviz.depth's exact ray caster.

The camera is the pinhole at the world origin looking along -z (camera = (x, -y, -z) of the
world), the same "projected-point" camera the fitting assumes; pixel centres are integers.
"""

from __future__ import annotations

import numpy as np

from handviz.depth.camera import KINECT_V1, backproject
from handviz.depth.synthetic import render_depth

KINECT = KINECT_V1


def frame(model, theta, noise_mm=0.0, seed=0, intrinsics=KINECT):
    """(world points, depth image, hand mask) of one pose; ``noise_mm`` Gaussian depth noise."""
    depth = render_depth(model, np.asarray(theta, dtype=float), intrinsics).astype(float)
    mask = depth > 0
    if noise_mm:
        rng = np.random.default_rng(seed)
        depth = np.where(mask, depth + rng.normal(scale=noise_mm, size=depth.shape), 0.0)
    return backproject(depth, intrinsics), depth, mask
