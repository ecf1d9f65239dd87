import numpy as np
import pytest

from handviz.depth.camera import (
    KINECT_V1,
    SR305,
    Intrinsics,
    backproject,
    camera_to_world,
    downsample,
    pixels_to_world,
    project,
    world_to_camera,
)
from handviz.depth.frames import DepthFrame


def test_constants_match_the_spec():
    assert KINECT_V1.as_array().tolist() == [588.03, 587.07, 320.0, 240.0]
    assert KINECT_V1.shape == (480, 640)
    assert SR305.fx == SR305.fy == 476.0068
    assert (SR305.cx, SR305.cy) == (313.6830139, 242.7547302)


def test_intrinsics_round_trip_and_validation():
    intr = Intrinsics(500, 501.5, 319.5, 239.5, 640, 480)
    assert Intrinsics.from_dict(intr.to_dict()) == intr
    assert Intrinsics.from_dict({**intr.to_dict(), "extra": 1}) == intr
    with pytest.raises(ValueError, match="lack fy"):
        Intrinsics.from_dict({"fx": 1, "cx": 0, "cy": 0, "width": 2, "height": 2})
    with pytest.raises(ValueError, match="positive"):
        Intrinsics(0, 1, 0, 0, 10, 10)
    with pytest.raises(ValueError, match="width"):
        Intrinsics(1, 1, 0, 0, 10.5, 10)
    with pytest.raises(ValueError, match="finite"):
        Intrinsics(float("nan"), 1, 0, 0, 10, 10)
    with pytest.raises(ValueError, match="number"):
        Intrinsics("500", 1, 0, 0, 10, 10)
    assert hash(intr) == hash(Intrinsics(500, 501.5, 319.5, 239.5, 640, 480))


def test_backproject_follows_the_pinhole_and_world_flip():
    intr = Intrinsics(500.0, 400.0, 2.0, 1.0, 5, 3)
    depth = np.zeros((3, 5), np.float32)
    depth[0, 4] = 1000.0  # u=4, v=0
    depth[2, 0] = 500.0  # u=0, v=2
    pts = backproject(depth, intr)
    # row-major order; X = (u - cx) Z / fx, Y = (v - cy) Z / fy, world = (X, -Y, -Z)
    np.testing.assert_allclose(pts[0], [(4 - 2) * 1000 / 500, -(0 - 1) * 1000 / 400, -1000])
    np.testing.assert_allclose(pts[1], [(0 - 2) * 500 / 500, -(2 - 1) * 500 / 400, -500])
    assert len(pts) == 2  # zero depth = no reading = no point


def test_point_in_front_of_camera_has_negative_world_z_and_up_is_plus_y():
    depth = np.zeros(KINECT_V1.shape, np.float32)
    depth[10, 320] = 800.0  # near the top row of the image
    p = backproject(depth, KINECT_V1)[0]
    assert p[2] == -800.0 and p[1] > 0 and abs(p[0]) < 1e-9


def test_project_inverts_backproject():
    rng = np.random.default_rng(3)
    depth = rng.uniform(400, 2000, KINECT_V1.shape).astype(np.float32)
    depth[rng.random(KINECT_V1.shape) < 0.3] = 0
    mask = rng.random(KINECT_V1.shape) < 0.5
    pts = backproject(depth, KINECT_V1, mask)
    v, u = np.nonzero((depth > 0) & mask)
    pu, pv, pz = project(pts, KINECT_V1)
    np.testing.assert_allclose(pu, u, atol=1e-6)
    np.testing.assert_allclose(pv, v, atol=1e-6)
    np.testing.assert_allclose(pz, depth[v, u], rtol=1e-6)


def test_project_behind_camera_is_nan():
    u, v, z = project(np.array([[0.0, 0.0, 100.0], [10.0, 0.0, -100.0]]), KINECT_V1)
    assert np.isnan(u[0]) and np.isnan(v[0]) and z[0] == -100.0
    assert u[1] == pytest.approx(320 + 588.03 * 10 / 100)


def test_camera_world_flip_is_a_proper_rotation():
    p = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(camera_to_world(p), [[1, -2, -3]])
    np.testing.assert_allclose(world_to_camera(camera_to_world(p)), p)
    assert np.linalg.det(np.diag([1.0, -1.0, -1.0])) == 1.0  # not a reflection


def test_pixels_to_world_matches_backproject():
    depth = np.zeros(SR305.shape, np.float32)
    depth[100:110, 200:205] = 650.0
    v, u = np.nonzero(depth)
    np.testing.assert_allclose(pixels_to_world(u, v, depth[v, u], SR305), backproject(depth, SR305))


def test_backproject_checks_shapes():
    with pytest.raises(ValueError, match="shape"):
        backproject(np.zeros((10, 10)), KINECT_V1)
    with pytest.raises(ValueError, match="mask"):
        backproject(np.zeros(KINECT_V1.shape), KINECT_V1, np.zeros((2, 2), bool))


def test_downsample_is_a_seeded_subset_in_order():
    pts = np.arange(3000, dtype=float).reshape(1000, 3)
    sub = downsample(pts, 100, seed=1)
    assert sub.shape == (100, 3)
    assert (np.diff(sub[:, 0]) > 0).all()  # order kept, no repeats
    assert set(sub[:, 0]).issubset(set(pts[:, 0]))
    np.testing.assert_array_equal(sub, downsample(pts, 100, seed=1))
    assert not np.array_equal(sub, downsample(pts, 100, seed=2))
    assert downsample(pts, None) is pts and len(downsample(pts, 5000)) == 1000


def test_subsampled_intrinsics_describe_the_strided_image():
    depth = np.zeros(KINECT_V1.shape, np.float32)
    depth[200, 300] = 900.0
    coarse = KINECT_V1.subsampled(4)
    assert coarse.shape == (120, 160)
    full = backproject(depth, KINECT_V1)
    small = backproject(depth[::4, ::4], coarse)
    np.testing.assert_allclose(small, full)


def test_depth_frame_checks_and_points():
    intr = Intrinsics(100, 100, 1, 1, 3, 2)
    frame = DepthFrame(np.array([[0, 500, 0], [600, 0, 700]], np.uint16), intr, 1.5, 7)
    assert frame.depth.dtype == np.float32 and frame.index == 7 and frame.timestamp == 1.5
    assert frame.points().shape == (3, 3)
    assert frame.points(mask=np.array([[1, 1, 1], [0, 0, 0]], bool)).shape == (1, 3)
    assert frame.points(max_points=2).shape == (2, 3)
    with pytest.raises(ValueError, match="intrinsics"):
        DepthFrame(np.zeros((3, 3)), intr)
    with pytest.raises(ValueError, match="21"):
        DepthFrame(np.zeros((2, 3)), intr, theta=np.zeros(20))


@pytest.mark.parametrize("valid_share", [0.2, 0.9, 1.0])
def test_backproject_sparse_and_dense_frames_agree_with_the_formula(valid_share):
    rng = np.random.default_rng(5)
    depth = rng.uniform(300, 3000, SR305.shape).astype(np.float32)
    depth[rng.random(SR305.shape) > valid_share] = 0
    v, u = np.nonzero(depth)
    z = depth[v, u].astype(float)
    expected = np.stack([(u - SR305.cx) * z / SR305.fx, -(v - SR305.cy) * z / SR305.fy, -z], axis=1)
    np.testing.assert_allclose(backproject(depth, SR305), expected, rtol=1e-12, atol=1e-9)
