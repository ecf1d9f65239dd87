"""Camera framing: what is framed lands inside the part of the view the panel leaves free."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handviz.viewer.scene import framing


def _ndc(points, position, look_at, fov, aspect):
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, (0.0, 1.0, 0.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    q = points - position
    depth = q @ forward
    ty = np.tan(fov / 2)
    return np.stack([(q @ right) / (depth * ty * aspect), (q @ up) / (depth * ty)], 1)


@pytest.mark.parametrize("aspect,covered", [(1.5, 0.33), (900 / 640, 0.44), (1.0, 0.0)])
def test_framed_points_fill_the_free_part_of_the_view(aspect, covered):
    rng = np.random.default_rng(1)
    fov = np.deg2rad(75.0)
    for _ in range(5):
        rot = Rotation.random(random_state=rng).as_matrix()
        points = rng.normal(size=(200, 3)) * rng.uniform(20, 120, 3) @ rot + rng.normal(0, 300, 3)
        position, look_at = framing(points, fov, aspect, covered, fill=0.8)
        xy = _ndc(points, position, look_at, fov, aspect)
        # inside the free part (x from -1 to 1 - 2 covered), with the margin left by fill
        assert xy[:, 0].min() >= -1 and xy[:, 0].max() <= 1 - 2 * covered + 1e-9
        assert np.abs(xy[:, 1]).max() <= 0.8 + 1e-9
        # and large: one side reaches the limit fill sets
        free_half = 1 - covered
        mid = -covered
        reach = max(np.abs(xy[:, 0] - mid).max() / (0.8 * free_half), np.abs(xy[:, 1]).max() / 0.8)
        assert reach > 0.9
