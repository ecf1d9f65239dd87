import numpy as np
import pytest

from handviz.depth.camera import KINECT_V1, Intrinsics, project, ray_directions
from handviz.depth.recordings import open_recording, save_recording
from handviz.depth.synthetic import (
    FOREARM,
    HAND,
    MOTIONS,
    TORSO,
    WALL,
    KinectNoise,
    SceneRenderer,
    motion_thetas,
    render_depth,
    synthesize,
)
from handviz.model.parameters import LOWER, UPPER, ParameterError

POSE = {"z": -600.0, "y": -80.0, "pitch": 20.0, "roll": 15.0, "yaw": -10.0, "pip_I": 50.0,
        "mcp_x_M": 40.0, "mcp_z_T": -40.0, "mcp_z_L": 20.0}  # fmt: skip


def _mesh_depth(mesh, intr: Intrinsics) -> np.ndarray:
    """Depth by brute-force Moller-Trumbore ray casting of a triangle mesh (camera rays)."""
    rays = ray_directions(intr).reshape(-1, 3) * [1.0, -1.0, -1.0]  # into the world frame
    tri = mesh.triangles
    best = np.full(len(rays), np.inf)
    for start in range(0, len(tri), 256):
        a, b, c = (tri[start : start + 256, k][None] for k in range(3))
        e1, e2 = b - a, c - a
        pvec = np.cross(rays[:, None], e2)
        det = np.einsum("rtk,rtk->rt", e1.repeat(len(rays), 0), pvec)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tvec = -a  # ray origin is the camera, at the world origin
            u = np.einsum("rtk,rtk->rt", np.broadcast_to(tvec, pvec.shape), pvec) * inv
            qvec = np.cross(np.broadcast_to(tvec, pvec.shape), e1)
            v = np.einsum("rk,rtk->rt", rays, qvec) * inv
            t = np.einsum("tk,rtk->rt", e2[0], qvec) * inv
        ok = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        best = np.minimum(best, np.where(ok, t, np.inf).min(axis=1))
    best[np.isinf(best)] = 0.0
    return best.reshape(intr.shape)  # rays have camera z = 1, so t is the depth


def test_analytic_render_matches_ray_cast_mesh(model):
    intr = KINECT_V1.subsampled(8)
    ours = render_depth(model, POSE, intr)
    mesh = _mesh_depth(model.mesh(POSE), intr)
    both = (ours > 0) & (mesh > 0)
    assert both.sum() > 150
    # silhouettes agree except at a few boundary pixels (24-sided cylinders vs exact ones)
    assert ((ours > 0) != (mesh > 0)).sum() <= 0.05 * both.sum()
    diff = np.abs(ours[both] - mesh[both])
    assert np.median(diff) < 0.2 and np.percentile(diff, 95) < 1.5


def test_palm_face_depth_is_exact(model):
    # rest pose: palm faces the camera; the I-M-R box is 24 mm thick, so its face is 12 mm nearer
    depth = render_depth(model, {"z": -500.0, "y": -40.0}, KINECT_V1)
    u, v, _ = project(np.array([[9.0, 2.0, -500.0]]), KINECT_V1)  # inside the palm box
    assert depth[int(round(v[0])), int(round(u[0]))] == pytest.approx(488.0, abs=1e-3)
    assert depth.dtype == np.float32 and depth.shape == KINECT_V1.shape
    assert depth[0, 0] == 0.0


def test_render_checks_the_pose(model):
    with pytest.raises(ParameterError, match="pip_I"):
        render_depth(model, {"pip_I": 200.0}, KINECT_V1)


def test_axial_noise_and_quantisation_on_a_wall():
    noise = KinectNoise(shadow=False, edge_hole_probability=0, speckle_probability=0)
    assert noise.axial_sigma_mm(600.0) == pytest.approx(1.276, abs=1e-3)
    assert noise.axial_sigma_mm(1600.0) == pytest.approx(3.936, abs=1e-3)
    flat = np.full(KINECT_V1.shape, 1000.0, np.float32)
    rng = np.random.default_rng(0)
    only_noise = KinectNoise(quantise=False, shadow=False, edge_hole_probability=0,
                             speckle_probability=0)  # fmt: skip
    noisy = only_noise.apply(flat, KINECT_V1, rng)
    assert noisy.std() == pytest.approx(noise.axial_sigma_mm(1000.0), rel=0.05)
    quantised = noise.apply(flat, KINECT_V1, rng)
    disparity = KINECT_V1.fx * noise.baseline_mm / quantised
    steps = disparity / noise.disparity_step_px
    np.testing.assert_allclose(steps, np.rint(steps), atol=1e-2)  # on the disparity grid
    assert len(np.unique(quantised)) < len(np.unique(noisy)) / 50


def test_shadow_width_and_edge_holes():
    noise = KinectNoise(axial_noise=False, quantise=False, speckle_probability=0)
    depth = np.full(KINECT_V1.shape, 1500.0, np.float32)
    depth[200:280, 300:360] = 600.0  # a box in front of a wall
    shadow = noise.shadow_mask(depth, KINECT_V1)
    expected = KINECT_V1.fx * noise.baseline_mm * (1 / 600.0 - 1 / 1500.0)
    row = shadow[240]
    assert not row[300:].any()  # the projector is to the right: the shadow falls left
    assert abs(row[:300].sum() - expected) <= 1.5 and row[299] and not row[250]
    out = noise.apply(depth, KINECT_V1, np.random.default_rng(1))
    edge_band = np.zeros_like(shadow)
    edge_band[199:202, 300:360] = edge_band[278:281, 300:360] = True
    assert (out[edge_band] == 0).mean() > 0.2  # holes at silhouette edges
    assert (out[220:260, 310:350] == 0).mean() < 0.01  # but not inside the surface


def test_scene_has_forearm_to_the_border_torso_and_wall(model):
    renderer = SceneRenderer(model)
    thetas = motion_thetas("open_to_fist", 30, seed=0)
    torso = renderer.torso_centre(thetas)
    depth, labels = renderer.render(thetas[0], torso, labels=True)
    assert {HAND, FOREARM, TORSO, WALL} <= set(np.unique(labels))
    assert (labels[-1] == FOREARM).any()  # the forearm runs off the bottom of the image
    hand_z = np.median(depth[labels == HAND])
    assert abs(np.percentile(depth[labels == TORSO], 5) - hand_z) < 150  # about as near
    assert (depth[labels == WALL] > 1500).all()


@pytest.mark.parametrize("name", sorted(MOTIONS))
def test_motions_stay_in_range_in_view_and_smooth(model, name):
    thetas = MOTIONS[name](90, 3)
    assert thetas.shape == (90, 21)
    assert (thetas >= LOWER).all() and (thetas <= UPPER).all()
    np.testing.assert_array_equal(thetas, MOTIONS[name](90, 3))
    assert not np.array_equal(thetas, MOTIONS[name](90, 4))
    assert (thetas[:, 2] < -500).all() and (thetas[:, 2] > -900).all()
    assert np.abs(np.diff(thetas[:, 3:], axis=0)).max() < 10.0  # degrees per frame at 30 fps
    joints = model.forward_batch(thetas).reshape(-1, 3)
    u, v, _ = project(joints, KINECT_V1)
    assert (u > 0).all() and (u < 640).all() and (v > 0).all() and (v < 480).all()
    # the palm faces the camera (world +z) at the start, fingers point up
    palm = model.forward(thetas[0]).frames["palm"]
    assert palm[2, 2] > 0.5 and palm[1, 1] > 0.5


def test_motion_names_are_checked():
    with pytest.raises(ValueError, match="unknown motion 'wave'.*open_to_fist"):
        motion_thetas("wave", 10)


def test_synthesize_gives_a_native_recording(tmp_path, model):
    out = synthesize("pinch", n_frames=6, seed=2)
    assert out["depth"].dtype == np.uint16 and out["depth"].shape == (6, 480, 640)
    np.testing.assert_allclose(out["theta"], motion_thetas("pinch", 6, 2))
    rec = open_recording(save_recording(tmp_path / "p.npz", **out))
    assert len(rec) == 6 and rec.theta.shape == (6, 21) and rec.intrinsics == KINECT_V1
    # without sensor effects and scene, the frames are the exact render, rounded to mm
    bare = KinectNoise(forearm=False, torso=False, wall_mm=None).sensor_free()
    clean = synthesize("pinch", n_frames=2, seed=2, noise=bare)
    exact = render_depth(model, clean["theta"][1], KINECT_V1)
    np.testing.assert_array_equal(clean["depth"][1], np.rint(exact))
    # noise=False keeps the scene (forearm, torso, wall) but adds no sensor effect
    scene = synthesize("pinch", n_frames=2, seed=2, noise=False)["depth"][1]
    assert (scene > 0).all() and not np.array_equal(scene, out["depth"][1])
    hand = (exact > 0) & (np.abs(scene - exact) < 1)
    assert hand.sum() > 0.9 * (exact > 0).sum()  # the forearm covers a little of the palm
