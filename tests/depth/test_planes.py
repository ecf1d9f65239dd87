"""Large supporting planes: a table is one, a hand-sized box on it is not; taking the table out
lets segmentation find an arm lying on it."""

from __future__ import annotations

import numpy as np
import pytest

from handviz.depth.camera import KINECT_V1
from handviz.depth.classifier import coarse_stride
from handviz.depth.planes import supporting_planes
from handviz.depth.scenes import random_scene
from handviz.depth.segmentation import SegmentationError, SegmentationParams, segment_hand

STRIDE = coarse_stride(KINECT_V1.width)


def _rays() -> np.ndarray:
    """The camera-frame ray (x/z, y/z, 1) of every coarse pixel, (h, w, 3)."""
    i = KINECT_V1
    v, u = np.mgrid[0 : i.height : STRIDE, 0 : i.width : STRIDE].astype(float)
    return np.stack([(u - i.cx) / i.fx, (v - i.cy) / i.fy, np.ones_like(u)], axis=-1)


def _on_plane(normal, offset: float) -> np.ndarray:
    """The depth of the plane n . x = offset along every ray (inf where it is behind)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    along = _rays() @ n
    with np.errstate(divide="ignore"):
        z = offset / along
    return np.where(z > 0, z, np.inf)


def _table_with_box(size=(180.0, 90.0, 25.0)):
    """A head-mounted view down at a table (its top 500 mm below the eyes, the head pitched
    40 degrees down), a box lying on it (by default flat and hand-sized: 180 x 90 mm, 25 mm
    tall), and nothing beyond 2 m: the coarse depth, the table's and the box's pixels."""
    length, width, height = size
    pitch = np.radians(40.0)
    up = np.array([0.0, -np.cos(pitch), -np.sin(pitch)])  # the table's normal, camera frame
    table = _on_plane(up, -500.0)
    top = _on_plane(up, -500.0 + height)  # the box's top
    # the box's top face, around the point of the table top 800 mm along the axis
    rays = _rays()
    pts = rays * top[..., None]
    centre = np.array([0.0, 0.0, 800.0])
    centre = centre + (-500.0 + height - centre @ up) * up
    across = np.array([1.0, 0.0, 0.0])
    ahead = np.cross(up, across)
    rel = pts - centre
    box = (np.abs(rel @ across) <= length / 2) & (np.abs(rel @ ahead) <= width / 2)
    depth = np.where(box, top, table)
    rng = np.random.default_rng(3)
    depth = depth + 2.0 * rng.standard_normal(depth.shape)  # a Kinect's noise at 1 m
    depth = np.where(depth < 2000.0, depth, 0.0).astype(np.float32)
    valid = depth > 200.0
    return depth, valid, valid & ~box, valid & box


def test_a_table_is_a_plane_and_a_hand_sized_box_on_it_is_not():
    depth, valid, table, box = _table_with_box()
    assert table.sum() > 5000 and box.sum() > 50
    found = supporting_planes(depth, valid, KINECT_V1, STRIDE)
    assert found[table].mean() > 0.95  # the table, through its noise
    assert not found[box].any()  # the box's top is flat too, but a hand's size
    # the same grid, the same pixels (seeded)
    assert (supporting_planes(depth, valid, KINECT_V1, STRIDE) == found).all()


def test_a_finger_resting_on_the_table_stays():
    # a finger-like bar, 15 mm thick, lying on the table: its top is no part of the table
    depth, valid, table, finger = _table_with_box((80.0, 18.0, 15.0))
    assert finger.sum() >= 5
    found = supporting_planes(depth, valid, KINECT_V1, STRIDE)
    assert found[table].mean() > 0.95 and not found[finger].any()


def test_a_hand_sized_flat_box_near_the_camera_is_no_plane():
    # a flat box of a palm's size (180 x 90 mm) 350 mm away, facing the camera: thousands of
    # coarse pixels, perfectly flat, but not a table's size
    z = _on_plane([0.1, -0.2, 1.0], 350.0)
    pts = _rays() * z[..., None]
    box = (np.abs(pts[..., 0]) <= 90.0) & (np.abs(pts[..., 1]) <= 45.0)
    depth = np.where(box, z, 0.0).astype(np.float32)
    assert box.sum() > 1000
    assert not supporting_planes(depth, box, KINECT_V1, STRIDE).any()
    # it is one, were planes allowed to be that small
    assert supporting_planes(depth, box, KINECT_V1, STRIDE, min_area_mm2=10_000, min_extent_mm=50)[
        box
    ].all()


def test_a_plane_needs_extent_in_both_directions():
    depth, valid, table, _ = _table_with_box()
    # a 100 mm wide strip of the table (a plank, a shelf's edge): large enough, but no surface
    # to stand on
    pts = _rays() * depth[..., None]
    strip = table & (np.abs(pts[..., 0]) < 50.0)
    narrow = np.where(strip, depth, 0.0).astype(np.float32)
    assert not supporting_planes(narrow, strip, KINECT_V1, STRIDE, min_area_mm2=20_000).any()
    assert supporting_planes(depth, valid, KINECT_V1, STRIDE, min_area_mm2=20_000)[table].any()


def _scores(scene, params: SegmentationParams) -> tuple[float, float]:
    try:
        mask = segment_hand(scene.frame(), params).mask
    except SegmentationError:
        return 0.0, 0.0
    hand = scene.target & (scene.depth > 0)
    hit = float((mask & hand).sum())
    return hit / hand.sum(), hit / max(mask.sum(), 1)


@pytest.mark.parametrize("seed", [(11, 20), (13, 76)])
def test_an_arm_lying_on_the_table_is_found_once_the_table_is_taken_out(seed):
    # head-mounted views whose forearm lies on the table: without the plane it merges with
    # the table into one thick "body"
    scene = random_scene(np.random.default_rng(list(seed)))
    assert scene.kind == "egocentric"
    recall, precision = _scores(scene, SegmentationParams())
    assert recall >= 0.9 and precision >= 0.9
    # the planes' own part, without the fine stage (whose ring can make up for some of it)
    recall, precision = _scores(scene, SegmentationParams(fine=False))
    assert recall >= 0.9 and precision >= 0.9
    recall_off, precision_off = _scores(scene, SegmentationParams(remove_planes=False, fine=False))
    assert recall_off < 0.9 or precision_off < 0.9
