from pathlib import Path

import numpy as np
import pytest

from handviz.depth.camera import KINECT_V1, Intrinsics, backproject, pixels_to_world
from handviz.depth.frames import DepthFrame
from handviz.depth.labels import ARM, OBJECT
from handviz.depth.recordings import open_recording
from handviz.depth.segmentation import SegmentationError, SegmentationParams, segment_hand
from handviz.depth.synthetic import (
    FOREARM,
    HAND,
    TORSO,
    KinectNoise,
    SceneRenderer,
    motion_thetas,
)

HAND_LENGTH = SegmentationParams().hand_length_mm

# Looked up by eye on the frames with a pixel grid (u, v): a point in the palm, a point on the
# forearm beyond the wrist (None: no forearm in view), a point on the torso.
ANNOT = {
    "20210326-230536/30.png": ((300, 300), (380, 285), (480, 350)),
    "20210326-230536/50.png": ((300, 270), (400, 270), (480, 300)),
    "20210326-230536/70.png": ((300, 250), (395, 325), (470, 350)),
    "20210326-230536/90.png": ((305, 250), None, (470, 350)),
    "20210326-230536/110.png": ((245, 240), (165, 222), (340, 420)),
    "20210326-230536/130.png": ((235, 215), (140, 115), (160, 380)),
    "20210326-230536/150.png": ((280, 210), (240, 100), (100, 300)),
    "20210326-230536/170.png": ((290, 225), (335, 100), (70, 300)),
    "20210326-231615/0.png": ((265, 290), (260, 400), (420, 400)),
    "20210326-231615/20.png": ((320, 280), (310, 400), (470, 380)),
    "20210326-231615/40.png": ((315, 310), (315, 400), (450, 420)),
    "20210326-231615/60.png": ((315, 310), (310, 400), (450, 420)),
    "20210326-231615/80.png": ((310, 310), (325, 410), (460, 420)),
    "20210326-231615/100.png": ((315, 310), (325, 410), (470, 420)),
    "20210326-231615/140.png": ((310, 305), (320, 410), (460, 420)),
    "20210326-231615/160.png": ((310, 300), (315, 410), (470, 420)),
    "20210326-231615/180.png": ((330, 300), (335, 410), (470, 420)),
    "20210326-231615/200.png": ((330, 295), (330, 410), (470, 420)),
    "20210326-231615/220.png": ((335, 300), (320, 410), (450, 420)),
}


def _world(frame, uv):
    u, v = uv
    return pixels_to_world(
        np.array([u]), np.array([v]), frame.depth[v, u : u + 1], frame.intrinsics
    )[0]


def _window(mask, uv, r=3):
    u, v = uv
    return mask[v - r : v + r + 1, u - r : u + r + 1]


@pytest.mark.parametrize("key", sorted(ANNOT))
def test_real_sr305_frames(sr305_dir, key):
    frame = open_recording(sr305_dir / key, sensor="sr305")[0]
    seg = segment_hand(frame)
    palm, forearm, torso = ANNOT[key]
    valid = frame.depth > 0
    # the hand is picked: the palm is in, the torso and the forearm beyond the wrist are out
    assert _window(seg.mask, palm).sum() >= 0.9 * _window(valid, palm).sum() > 0
    assert not _window(seg.mask, torso).any()
    if forearm is not None:
        assert not _window(seg.mask, forearm).any()
    # a hand's worth of points, no more than a hand's reach from the tip
    assert 3000 <= seg.n_points <= 20000
    tip, axis = seg.info["tip"], seg.info["axis"]
    reach = np.linalg.norm(seg.points - tip, axis=1).max()
    assert 120 <= reach <= 1.4 * HAND_LENGTH
    u0, v0, u1, v1 = seg.bbox
    assert u0 <= palm[0] < u1 and v0 <= palm[1] < v1
    assert (u1 - u0) * (v1 - v0) < 0.15 * valid.size
    # the wrist cut: a plane across the arm with the palm on one side, the forearm on the other
    wrist = seg.info["wrist"]
    if forearm is not None:
        assert wrist is not None and seg.info["cut"].startswith("narrowing")
        assert (_world(frame, palm) - wrist) @ axis > 0
        assert (_world(frame, forearm) - wrist) @ axis < 0
        assert ((seg.points - wrist) @ axis >= -1e-6).all()
        assert 0.5 * HAND_LENGTH < (tip - wrist) @ axis < 1.3 * HAND_LENGTH
    # the outputs agree with each other
    np.testing.assert_allclose(seg.points, backproject(frame.depth, frame.intrinsics, seg.mask))
    assert seg.depth.dtype == np.float32
    np.testing.assert_array_equal(seg.depth > 0, seg.mask)
    np.testing.assert_array_equal(seg.depth[seg.mask], frame.depth[seg.mask])


def test_a_finer_coarse_grid_finds_the_same_hand(sr305_dir):
    key = "20210326-231615/100.png"
    frame = open_recording(sr305_dir / key, sensor="sr305")[0]
    fine = segment_hand(frame, SegmentationParams(coarse_stride=2))
    coarse = segment_hand(frame)
    overlap = (fine.mask & coarse.mask).sum() / (fine.mask | coarse.mask).sum()
    assert overlap > 0.9
    assert _window(fine.mask, ANNOT[key][0]).all()


def _synthetic(model, motion, k, noise=None, seed=1):
    renderer = SceneRenderer(model, noise=noise)
    thetas = motion_thetas(motion, 60, seed)
    depth, labels = renderer.render(
        thetas[k], renderer.torso_centre(thetas), np.random.default_rng(k), labels=True
    )
    return DepthFrame(depth, KINECT_V1, k / 30, k, thetas[k]), labels


@pytest.mark.parametrize(
    "motion", ["open_to_fist", "pointing", "pinch", "wrist_rotation", "random_walk"]
)
@pytest.mark.parametrize("k", [0, 25])
def test_synthetic_frames_with_forearm_to_the_border(model, motion, k):
    frame, labels = _synthetic(model, motion, k)
    assert (labels[-1] == FOREARM).any()  # the hard case: the forearm leaves the image
    seg = segment_hand(frame)
    hand = (labels == HAND) & (frame.depth > 0)
    hit = (hand & seg.mask).sum()
    assert hit / seg.mask.sum() >= 0.85  # precision
    assert hit / hand.sum() >= 0.9  # recall
    # the cut is at the wrist: along the hand's own y axis (wrist to fingers), nothing of the
    # segment lies more than 25 mm below the wrist joint
    palm = model.forward(frame.theta).frames["palm"]
    below = (seg.points - palm[:3, 3]) @ palm[:3, 1]
    assert below.min() > -25.0
    assert abs((palm[:3, 3] - seg.info["wrist"]) @ seg.info["axis"]) < 30.0


@pytest.mark.parametrize("nearer_mm", [0.0, 80.0])
def test_torso_as_near_as_the_hand_or_nearer(model, nearer_mm):
    noise = KinectNoise(torso_offset_mm=(250.0, -220.0, nearer_mm))
    frame, labels = _synthetic(model, "wrist_rotation", 30, noise)
    hand = (labels == HAND) & (frame.depth > 0)
    torso_front = np.percentile(frame.depth[(labels == TORSO) & (frame.depth > 0)], 2)
    assert torso_front < np.median(frame.depth[hand]) + 30 - nearer_mm
    seg = segment_hand(frame)
    assert (hand & seg.mask).sum() / seg.mask.sum() >= 0.85
    assert (hand & seg.mask).sum() / hand.sum() >= 0.9


def test_no_hand_is_a_clear_error():
    empty = DepthFrame(np.zeros(KINECT_V1.shape, np.float32), KINECT_V1, index=5)
    with pytest.raises(SegmentationError, match="no hand found in frame 5") as info:
        segment_hand(empty)
    assert isinstance(info.value, ValueError)
    wall = DepthFrame(np.full(KINECT_V1.shape, 1200.0, np.float32), KINECT_V1)
    with pytest.raises(SegmentationError, match="0 limb"):
        segment_hand(wall)


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="coarse_stride"):
        SegmentationParams(coarse_stride=0)
    with pytest.raises(ValueError, match="min_depth_mm < max_depth_mm"):
        SegmentationParams(min_depth_mm=900, max_depth_mm=800)
    with pytest.raises(ValueError, match="jump_mm"):
        SegmentationParams(jump_mm=0)
    with pytest.raises(ValueError, match="fine_held_share must be between 0 and 1, got 1.5"):
        SegmentationParams(fine_held_share=1.5)


def test_other_resolutions_use_a_matching_coarse_grid(model):
    kinect_v2 = Intrinsics(365.0, 365.0, 256.0, 212.0, 512, 424)
    renderer = SceneRenderer(model, kinect_v2)
    thetas = motion_thetas("pointing", 30, 2)
    depth, labels = renderer.render(
        thetas[10], renderer.torso_centre(thetas), np.random.default_rng(0), labels=True
    )
    seg = segment_hand(DepthFrame(depth, kinect_v2))
    hand = (labels == HAND) & (depth > 0)
    assert seg.info["stride"] == 3
    assert (hand & seg.mask).sum() / seg.mask.sum() >= 0.85
    assert (hand & seg.mask).sum() / hand.sum() >= 0.9


def test_many_synthetic_frames(model):
    """A sweep over motions, seeds and scenes: nearly all cut within 25 mm of the wrist."""
    good = total = 0
    for m, motion in enumerate(
        ["open_to_fist", "pointing", "pinch", "wrist_rotation", "random_walk"]
    ):
        for seed in (6, 7):
            noise = KinectNoise(wall_mm=None if (m + seed) % 2 else 1800.0)
            renderer = SceneRenderer(model, noise=noise)
            thetas = motion_thetas(motion, 80, seed)
            torso = renderer.torso_centre(thetas, np.random.default_rng(seed))
            for k in (5, 25, 45, 65):
                depth, labels = renderer.render(
                    thetas[k], torso, np.random.default_rng(k), labels=True
                )
                seg = segment_hand(DepthFrame(depth, KINECT_V1))
                hand = (labels == HAND) & (depth > 0)
                hit = (hand & seg.mask).sum()
                palm = model.forward(thetas[k]).frames["palm"]
                below = ((seg.points - palm[:3, 3]) @ palm[:3, 1]).min()
                precision, recall = hit / seg.mask.sum(), hit / hand.sum()
                assert precision > 0.6 and recall > 0.8 and below > -60, (motion, seed, k)
                good += precision >= 0.85 and recall >= 0.9 and below > -25
                total += 1
    assert good >= 0.9 * total


@pytest.mark.parametrize("curl", [0.5, 0.9])
def test_a_palm_seen_edge_on_is_cut_at_the_wrist(model, curl):
    # palm facing sideways, fingers curled: thinner than the forearm, which runs off the image;
    # the wrist is where the arm gets thinner, not (as from the front) wider
    theta = np.zeros(21)
    theta[:3] = (0.0, -60.0, -600.0)
    theta[4] = 90.0  # pitch
    theta[[9, 12, 15, 18]] = 90.0 * curl  # mcp_x of I, M, R, L
    theta[[11, 14, 17, 20]] = 100.0 * curl  # pip
    theta[7] = -20.0  # mcp_z_T
    renderer = SceneRenderer(model, noise=KinectNoise(torso=False))
    depth, labels = renderer.render(theta, None, np.random.default_rng(0), labels=True)
    assert (labels[-1] == FOREARM).any()
    seg = segment_hand(DepthFrame(depth, KINECT_V1))
    hand = (labels == HAND) & (depth > 0)
    hit = (hand & seg.mask).sum()
    assert hit / hand.sum() >= 0.85
    assert hit / seg.mask.sum() >= 0.85
    assert seg.info["cut"].startswith("narrowing")


def test_a_hand_split_from_its_arm_by_a_depth_jump_leaves_the_forearm_out(model):
    # fingers curled towards the camera split the hand by a depth jump: the arm's own hand
    # part is too small to be a hand, but joined with the free part beside it it is one; the
    # forearm behind that arm's wrist stays out
    theta = [52.0, -59.3, -580.9, 20.8, 69.1, 179.4, 88.3, -28.3, 58.5, 62.0, -18.3, 16.2]
    theta += [68.5, 0.3, 37.2, 46.2, 22.2, 112.1, 34.0, 17.1, 38.6]
    renderer = SceneRenderer(model, noise=KinectNoise(torso=False))
    depth, labels = renderer.render(theta, None, np.random.default_rng(0), labels=True)
    seg = segment_hand(DepthFrame(depth, KINECT_V1))
    assert seg.info.get("joined") is True and seg.info["attached"] is True
    hand = (labels == HAND) & (depth > 0)
    assert (hand & seg.mask).sum() / hand.sum() >= 0.9
    assert (seg.mask & (labels == FOREARM)).sum() < 0.05 * seg.mask.sum()


def _render(model, theta, seed=0):
    renderer = SceneRenderer(model, noise=KinectNoise(torso=False))
    depth, labels = renderer.render(
        np.asarray(theta), None, np.random.default_rng(seed), labels=True
    )
    return depth, labels, (labels == HAND) & (depth > 0)


def test_an_arm_whose_hand_is_split_off_by_depth_jumps_is_joined_with_it(model):
    # seen edge-on with the fingers curled away from the camera, the hand breaks into pieces
    # at depth jumps, behind the arm's own hand part: that alone is too small to be a hand, but
    # with the pieces beside it it is one (before, a patch of wall 2 m away was taken instead)
    theta = [1.8, -50.4, -701.3, -87.0, 146.4, 160.4, 54.6, -24.3, 48.9, 84.2, -5.5, 0.3]
    theta += [81.5, -4.7, 87.6, 16.7, 21.6, 65.0, 28.5, 12.7, 3.4]
    depth, labels, hand = _render(model, theta)
    seg = segment_hand(DepthFrame(depth, KINECT_V1))
    assert seg.info.get("joined") is True
    assert (hand & seg.mask).sum() / hand.sum() >= 0.8
    assert (seg.mask & hand).sum() / seg.mask.sum() >= 0.9


def test_an_elbow_nearer_to_the_camera_than_the_hand(model):
    # the forearm points away from the camera and is cut off by depth jumps, so the limb
    # touches neither the image edge nor a body: its far end is the hand here
    theta = [7.5, -68.2, -628.8, 79.6, 144.4, -17.5, 11.2, -34.5, 24.4, 34.7, -24.8, 91.5]
    theta += [81.2, -3.7, 62.0, 37.5, 19.8, 55.8, 69.4, 17.0, 117.4]
    depth, labels, hand = _render(model, theta)
    seg = segment_hand(DepthFrame(depth, KINECT_V1))
    assert seg.info["attached"] is False and seg.info["reversed"] is True
    assert (hand & seg.mask).sum() / hand.sum() >= 0.5
    assert (seg.mask & hand).sum() / seg.mask.sum() >= 0.9


@pytest.mark.parametrize("k", [84, 90, 91])
def test_the_torso_behind_the_hand_is_not_taken_for_a_curled_finger(model, k):
    # in these frames of the demo recording the torso blob lies within a few cm behind the
    # hand: only pieces of a finger's size may join the hand from behind it
    from handviz.fitting.energies.data_to_model import nearest_distance
    from handviz.model.jacobians import PoseBatch, model_data

    rec = open_recording(Path(__file__).parents[2] / "demo_data" / "wrist_rotation.npz")
    seg = segment_hand(rec[k])
    batch = PoseBatch.compute(model_data(model), rec.theta[k][None])
    far = np.abs(nearest_distance(batch, seg.points)[0]) > 20.0
    assert far.mean() < 0.02


def _two_arms_scene():
    from handviz.depth.scenes import random_scene

    for seed in range(40):
        scene = random_scene(np.random.default_rng([seed, 21]), kind="two_arms")
        other = (scene.labels == HAND) & ~scene.target & (scene.depth > 0)
        if other.sum() > 400 and (scene.target & (scene.depth > 0)).sum() > 400:
            return scene, other
    raise AssertionError("no two-arms scene with both hands in view")


def test_segment_hands_finds_every_hand_best_first():
    from handviz.depth.segmentation import segment_hands

    scene, other = _two_arms_scene()
    hands = segment_hands(scene.frame())
    assert len(hands) >= 2
    target = scene.target & (scene.depth > 0)
    covers = [((h.mask & target).sum(), (h.mask & other).sum()) for h in hands]
    # the posed hand (the nearer) first, the other hand among the rest
    assert covers[0][0] > 0.8 * target.sum() and covers[0][1] == 0
    assert any(o > 0.8 * other.sum() for _, o in covers[1:])
    np.testing.assert_array_equal(segment_hand(scene.frame()).mask, hands[0].mask)


def test_pointing_at_a_hand_takes_that_hand():
    scene, other = _two_arms_scene()
    rows, cols = np.nonzero(other)
    k = np.argmin((rows - rows.mean()) ** 2 + (cols - cols.mean()) ** 2)  # a pixel on it
    seg = segment_hand(scene.frame(), near=(cols[k], rows[k]))
    assert (seg.mask & other).sum() > 0.8 * other.sum()
    assert (seg.mask & scene.target).sum() == 0


def test_a_point_on_no_surface_or_outside_the_image_is_a_clear_message():
    scene, _ = _two_arms_scene()
    frame = scene.frame()
    rows, cols = np.nonzero(frame.depth == 0)
    assert len(rows)
    hole = None
    for r, c in zip(rows, cols, strict=True):  # a pixel whose neighbourhood has no reading
        if not frame.depth[max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3].any():
            hole = (c, r)
            break
    assert hole is not None
    with pytest.raises(SegmentationError, match=r"is on no surface: the sensor has no reading"):
        segment_hand(frame, near=hole)
    with pytest.raises(SegmentationError, match="outside the 640x480 image"):
        segment_hand(frame, near=(700, 10))


def test_no_hand_says_what_was_seen():
    wall = DepthFrame(np.full(KINECT_V1.shape, 1200.0, np.float32), KINECT_V1, index=3)
    with pytest.raises(SegmentationError, match="bodies, walls and tables .* 100 %"):
        segment_hand(wall, SegmentationParams(remove_planes=False))
    with pytest.raises(SegmentationError, match=r"large planes \(tables, floors, walls\) 100 %"):
        segment_hand(wall)


def test_demo_frame_51_is_cut_at_its_wrist_like_its_neighbours(model):
    # The width profile of open_to_fist's frame 51 rises by a quarter 40 mm below the wrist
    # (a slice of forearm seen wider, 50 against 40 mm), which the profile alone took for the
    # wrist: the segment kept the forearm (11,822 points reaching 125 mm lower than frames 50
    # and 52, which have ~6,700). The forest sees the arm turn to hand at the wrist and
    # overrules a profile that disagrees with it by more than labels_overrule_mm.
    from handviz.resources import resource_dir

    rec = open_recording(resource_dir("demo_data") / "open_to_fist.npz")
    counts = {}
    for k in (50, 51, 52):
        seg = segment_hand(rec[k])
        palm = model.forward(rec.theta[k]).frames["palm"]
        below = (seg.points - palm[:3, 3]) @ palm[:3, 1]
        assert below.min() > -25.0, (k, below.min())
        counts[k] = seg.n_points
    assert abs(counts[51] - counts[50]) < 0.15 * counts[50]
    assert abs(counts[51] - counts[52]) < 0.15 * counts[52]


def test_a_wrist_where_the_arm_only_gets_thinner_gives_way_to_the_forests_turn():
    # Scene 6 of the development seed 11: an arm seen from the side in a sleeve. Its width
    # profile falls at the sleeve's cuff (53 mm of sleeve, then 33 mm of bare forearm), which
    # the profile alone took for the wrist: 20 % of the segment was forearm. The forest's
    # pixels turn from arm to hand gradually, over 30 mm, at the real wrist: the cut goes there.
    from handviz.depth.scenes import random_scene

    scene = random_scene(np.random.default_rng([11, 6]))
    assert scene.kind == "side"
    seg = segment_hand(scene.frame())
    assert seg.info["cut"].startswith("labels")
    hand = scene.target & (scene.depth > 0)
    hit = (seg.mask & hand).sum()
    assert hit >= 0.9 * hand.sum()
    assert hit >= 0.95 * seg.mask.sum()


def _scene_scores(seed: int, k: int, kind: str):
    from handviz.depth.scenes import random_scene

    scene = random_scene(np.random.default_rng([seed, k]))
    assert scene.kind == kind
    seg = segment_hand(scene.frame())
    hand = scene.target & (scene.depth > 0)
    hit = (seg.mask & hand).sum()
    return scene, seg, hit / hand.sum(), hit / seg.mask.sum()


def test_a_held_ball_is_left_out_of_the_hand():
    # Scene 3 of the development seed 13: a hand holding a ball in front of it. The first
    # stage of the forest calls much of the ball hand (a third of the segment was ball, 7,455
    # pixels); the second stage, which also reads the first one's classes around each pixel,
    # calls it an object, and the fingers beyond it join the hand through it.
    scene, seg, recall, precision = _scene_scores(13, 3, "held_object")
    held = (scene.labels == OBJECT) & (scene.depth > 0)
    assert held.sum() > 0.5 * scene.target.sum()
    assert (seg.mask & held).sum() < 0.1 * held.sum()
    assert recall >= 0.9 and precision >= 0.9


def test_an_arm_reaching_towards_the_camera_keeps_its_forearm_out():
    # Scene 52 of the development seed 13: fingers towards the camera, the forearm behind the
    # hand, foreshortened. The segment kept 25 % of forearm; now none of it.
    scene, seg, recall, precision = _scene_scores(13, 52, "reach")
    assert (seg.mask & (scene.labels == ARM)).sum() < 0.02 * seg.mask.sum()
    assert recall >= 0.9 and precision >= 0.9


def test_a_palm_seen_edge_on_is_cut_where_the_forest_sees_the_arm_begin():
    # Scene 16 of the development seed 13: a hand seen from the side, its palm edge-on, no
    # wider than the forearm for its first 40 mm: the width profile put the wrist there (30 %
    # of the hand left out). The forest's arm-to-hand turn lies 40 mm nearer the elbow, where
    # the hand begins; a turn on the elbow side overrules from labels_overrule_elbow_mm.
    scene, seg, recall, precision = _scene_scores(13, 16, "side")
    assert seg.info["cut"].startswith("labels")
    assert seg.info["label_turn_mm"] < seg.info["profile_cut_mm"]
    assert recall >= 0.9 and precision >= 0.9


def test_a_palm_seen_edge_on_is_not_cut_where_the_forest_takes_it_for_arm():
    # Scene 163 of the development seed 13: a hand from the side, its palm edge-on (a slice
    # thinner than the forearm where the width profile puts the wrist). The forest calls the
    # palm's lower half arm, and its turn, 50 mm towards the tip, cut a quarter of the hand
    # off. On the tip side of a wrist the profile saw, the turn no longer overrules.
    scene, seg, recall, precision = _scene_scores(13, 163, "side")
    assert seg.info["palm_width_mm"] < SegmentationParams().min_palm_width_mm
    assert seg.info["label_turn_mm"] > seg.info["profile_cut_mm"] + 40
    assert recall >= 0.9 and precision >= 0.9


def test_on_real_frames_the_fine_stage_takes_nothing_from_the_hand_beyond_its_wrist(sr305_dir):
    # Frame 110 of the first SR305 recording: its thumb lies beside a surface far behind it,
    # which the forests call body. That opened the fine stage's gate, and the fine forest,
    # unsure of the real thumb, took its outer half away (800 pixels). Something touching the
    # hand in the image only lets the fine stage trim the wrist; nothing on these 19 frames
    # touches a hand in depth, so every pixel of the coarse hand farther than fine_wrist_mm
    # from its wrist stays.
    p = SegmentationParams()
    for key in sorted(ANNOT):
        frame = open_recording(sr305_dir / key, sensor="sr305")[0]
        coarse = segment_hand(frame, SegmentationParams(fine=False))
        seg = segment_hand(frame, p)
        wrist, axis = coarse.info["wrist"], coarse.info["axis"]
        far = coarse.mask.copy()
        if wrist is not None:
            v, u = np.nonzero(coarse.mask)
            far[v, u] = (coarse.points - wrist) @ axis >= p.fine_wrist_mm
        assert (seg.mask & far).sum() == far.sum(), key
