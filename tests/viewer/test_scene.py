"""Camera framing: what is framed lands inside the part of the view the panel leaves free; a
change's messages are sent together, once."""

import contextlib
import threading

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handviz.viewer.scene import framing, sent_together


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


class _Target:
    """A stand-in for a viser server: counts its atomic blocks and flushes."""

    def __init__(self):
        self.open_blocks, self.flushes, self.flushed_inside = 0, 0, 0

    @contextlib.contextmanager
    def atomic(self):
        self.open_blocks += 1
        try:
            yield
        finally:
            self.open_blocks -= 1

    def flush(self):
        self.flushes += 1
        self.flushed_inside += self.open_blocks > 0


def test_nested_groups_are_sent_once_when_the_outermost_ends():
    target = _Target()
    with sent_together(target):
        with sent_together(target):  # e.g. the hand drawn inside the timeline's update
            with sent_together(target):
                pass
        assert target.flushes == 0 and target.open_blocks == 1
    assert target.flushes == 1 and target.flushed_inside == 0 and target.open_blocks == 0
    # the outermost says whether to flush: a playing animation's frames are not hurried
    with sent_together(target, flush=False):
        with sent_together(target):
            pass
    assert target.flushes == 1
    # a failure inside still closes the group, and the next group is outermost again
    with pytest.raises(RuntimeError), sent_together(target):
        raise RuntimeError("drawing failed")
    assert target.open_blocks == 0 and target.flushes == 2
    with sent_together(target):
        pass
    assert target.flushes == 3


def test_groups_of_two_servers_or_two_threads_do_not_nest():
    a, b = _Target(), _Target()
    with sent_together(a):
        with sent_together(b):
            pass
        assert b.flushes == 1 and a.flushes == 0
        done = []

        def in_another_thread():
            with sent_together(a):
                pass
            done.append(a.flushes)

        other = threading.Thread(target=in_another_thread)
        other.start()
        other.join()
        assert done == [1]  # that thread's group was its own outermost
    assert a.flushes == 2
