"""Train the per-pixel classifier that ships with handviz (handviz/depth/data/pixel_forest.npz).

    python scripts/train_pixel_forest.py              # the shipped forest (seeded: the same again)
    python scripts/train_pixel_forest.py --scenes 300 --out /tmp/forest.npz   # a quick one
    python scripts/train_pixel_forest.py --stage context   # the second stage (after the first)
    python scripts/train_pixel_forest.py --stage fine      # the fine stage (after both)

It renders random scenes (handviz.depth.scenes, seeded), samples labelled pixels of each class
from each, computes every candidate depth-comparison feature (handviz.depth.classifier), fits a
scikit-learn random forest, and writes its trees in the flat form the compiled inference reads,
with a card saying how it was made and how it scored on scenes it did not see. The second stage
(``--stage context``, handviz/depth/data/pixel_forest_context.npz) is trained on the pixels
segmentation asks it about, the limb pixels the first stage calls somewhat hand, with the
first stage's class shares as segmentation computes them (so train the first stage first). The
fine stage (``--stage fine``, handviz/depth/data/pixel_forest_fine.npz) is trained on the
full-resolution pixels in and around the hand that segmentation finds with the other two
(handviz.depth.fine): this hand or not. Needs
scikit-learn (pip install scikit-learn); the installed package does not.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from handviz.depth.camera import KINECT_V1  # noqa: E402
from handviz.depth.classifier import (  # noqa: E402
    CONTEXT_FOREST_FILE,
    FOREST_FILE,
    PixelForest,
    coarse_grid,
    context_features,
    features,
)
from handviz.depth.fine import FINE_CHANNELS, FINE_FOREST_FILE, fine_shares, fine_window  # noqa: E402
from handviz.depth.labels import ARM, BACKGROUND, BODY, HAND, OBJECT  # noqa: E402
from handviz.depth.labels import LABEL_CLASSES as LABEL_NAMES  # noqa: E402
from handviz.depth.scenes import SCENE_KINDS, random_scene  # noqa: E402
from handviz.depth.segmentation import (  # noqa: E402
    SegmentationError,
    SegmentationParams,
    _Coarse,
    segment_hand,
)
from handviz.depth.synthetic import KinectNoise, SceneRenderer  # noqa: E402
from handviz.model import HandModel  # noqa: E402
from handviz.model.parameters import LOWER, UPPER  # noqa: E402

TRAIN_SEED, TEST_SEED = 7001, 7002
#: pixels sampled from each scene, per class (hand, arm, body, object, background)
PER_CLASS = (400, 250, 250, 300, 200)


def offsets(n: int, rng: np.random.Generator) -> np.ndarray:
    """Candidate probe pairs (n, 4) in mm: lengths log-uniform 4 to 200 mm, any direction;
    40 % compare with the centre pixel itself."""
    length = np.exp(rng.uniform(np.log(4.0), np.log(200.0), (n, 2)))
    angle = rng.uniform(0.0, 2 * np.pi, (n, 2))
    out = np.stack(
        [
            length[:, 0] * np.cos(angle[:, 0]),
            length[:, 0] * np.sin(angle[:, 0]),
            length[:, 1] * np.cos(angle[:, 1]),
            length[:, 1] * np.sin(angle[:, 1]),
        ],
        axis=1,
    )
    out[rng.random(n) < 0.4, 2:] = 0.0
    return out.astype(np.float32)


#: and, the hard cases, pixels where hand and object or hand and arm meet (within this many
#: coarse pixels of each other): a held bottle's pixels, the fingers around it, the wrist
HARD_PX, HARD_PER_CLASS = 4, 300


def sample(scene, rng: np.random.Generator, offs: np.ndarray):
    """Labelled pixels of one scene's coarse grid (as segmentation sees it): features (N, F)
    and classes (N,)."""
    depth, labels, intr = coarse_grid(scene.depth, scene.intrinsics, scene.labels)
    valid = depth > 0
    near = {
        k: ndimage.binary_dilation(labels == k, iterations=HARD_PX) for k in (HAND, ARM, OBJECT)
    }
    hard = {
        HAND: near[OBJECT] | near[ARM],
        ARM: near[HAND],
        OBJECT: near[HAND],
    }
    rows, cols, ys = [], [], []
    quotas = [(label, count, valid) for label, count in enumerate(PER_CLASS)]
    quotas += [(label, HARD_PER_CLASS, valid & where) for label, where in hard.items()]
    for label, count, where in quotas:
        r, c = np.nonzero(where & (labels == label))
        if len(r) == 0:
            continue
        pick = rng.choice(len(r), min(count, len(r)), replace=False)
        rows.append(r[pick])
        cols.append(c[pick])
        ys.append(np.full(len(pick), label))
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    return features(depth, rows, cols, intr.fx, intr.fy, offs), np.concatenate(ys)


#: the second stage's features: this many depth comparisons, and first-stage shares at offsets
#: (lengths log-uniform 4 to 250 mm, any direction, any class; and each class at the pixel)
CONTEXT_DEPTH, CONTEXT_SHARES = 200, 300
#: pixels sampled from each scene's second-stage pixels, per class
CONTEXT_PER_CLASS = (150, 400, 250, 150, 400)


def channel_probes(
    rng: np.random.Generator,
    n_depth: int,
    n_probes: int,
    n_channels: int,
    longest_mm: float,
    shortest_mm: float = 4.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A later stage's probes (F, 4) in mm and their channels (F,): n_depth depth comparisons
    (channel -1), then each channel at the pixel, then n_probes channels at offsets a (lengths
    log-uniform shortest_mm to longest_mm, any direction, any channel)."""
    length = np.exp(rng.uniform(np.log(shortest_mm), np.log(longest_mm), n_probes))
    angle = rng.uniform(0.0, 2 * np.pi, n_probes)
    probe = np.zeros((n_probes + n_channels, 4), dtype=np.float32)
    probe[n_channels:, 0] = length * np.cos(angle)
    probe[n_channels:, 1] = length * np.sin(angle)
    channels = np.r_[np.full(n_depth, -1), np.arange(n_channels),
                     rng.integers(0, n_channels, n_probes)]  # fmt: skip
    return np.concatenate([offsets(n_depth, rng), probe]), channels.astype(np.int32)


def context_offsets(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The second stage's probes and channels: c the first stage's share of class c."""
    return channel_probes(rng, CONTEXT_DEPTH, CONTEXT_SHARES, len(LABEL_NAMES), 250.0)


def sample_context(scene, rng: np.random.Generator, offs: np.ndarray, channels: np.ndarray):
    """Labelled pixels of the second stage in one scene: the pixels segmentation would ask it
    about, with the first stage's shares as segmentation computes them."""
    coarse = _Coarse(scene.depth, scene.intrinsics, SegmentationParams(context=False))
    labels = scene.labels[:: coarse.s, :: coarse.s]
    rows, cols, ys = [], [], []
    for label, count in enumerate(CONTEXT_PER_CLASS):
        r, c = np.nonzero(coarse.context_mask & (labels == label))
        pick = rng.choice(len(r), min(count, len(r)), replace=False)
        rows.append(r[pick])
        cols.append(c[pick])
        ys.append(np.full(len(pick), label))
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    intr = scene.intrinsics
    fx, fy = intr.fx / coarse.s, intr.fy / coarse.s
    x = context_features(coarse.d, coarse.first_shares, rows, cols, fx, fy, offs, channels)
    return x, np.concatenate(ys)


#: the fine stage's features: this many depth comparisons, and probes of its channels (the coarse
#: hand's mask and the coarse shares, handviz.depth.fine.FINE_CHANNELS) at offsets (lengths
#: log-uniform 3 to 200 mm, any direction; and each channel at the pixel)
FINE_DEPTH, FINE_SHARES = 150, 300
#: pixels sampled from each scene's fine window: of the hand; of what is not: a held object,
#: an arm, the rest
FINE_PER_GROUP = (400, 300, 200, 200)


def fine_offsets(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The fine stage's probes and channels: c channel c of handviz.depth.fine.FINE_CHANNELS."""
    return channel_probes(rng, FINE_DEPTH, FINE_SHARES, len(FINE_CHANNELS), 200.0, 3.0)


def sample_fine(scene, rng: np.random.Generator, offs: np.ndarray, channels: np.ndarray):
    """Labelled pixels of the fine stage in one scene: the pixels around the hand segmentation
    finds without it (1 this hand, 0 anything else), with its channels as segmentation computes
    them. A scene whose hand found is not its hand (an object, the other hand) gives none."""
    none = np.empty((0, len(offs)), dtype=np.float32), np.empty(0, dtype=int)
    p = SegmentationParams(fine=False)
    try:
        hand = segment_hand(scene.frame(), p)
    except SegmentationError:
        return none
    target = scene.target & (scene.depth > 0)
    if (hand.mask & target).sum() < 0.3 * target.sum():
        return none
    intr = scene.intrinsics
    coarse = _Coarse(scene.depth, intr, p)
    u0, v0 = hand.bbox[:2]
    win, depth, mask, region = fine_window(scene.depth, hand.crop_depth > 0, (v0, u0), intr.fx,
                                           p.fine_ring_mm, p.fine_gate_mm)  # fmt: skip
    shares = fine_shares(coarse, win, mask)
    target, labels = target[win], scene.labels[win]
    groups = (
        region & target,
        region & ~target & (labels == OBJECT),
        region & ~target & (labels == ARM),
        region & ~target & (labels != OBJECT) & (labels != ARM),
    )
    rows, cols, ys = [], [], []
    for g, (where, count) in enumerate(zip(groups, FINE_PER_GROUP, strict=True)):
        r, c = np.nonzero(where)
        pick = rng.choice(len(r), min(count, len(r)), replace=False)
        rows.append(r[pick])
        cols.append(c[pick])
        ys.append(np.full(len(pick), int(g == 0)))
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    x = context_features(depth, shares, rows, cols, intr.fx, intr.fy, offs, channels)
    return x, np.concatenate(ys)


#: the kinds of view trained on, weighted towards the hard ones (a hand holding something)
TRAIN_KINDS = {**SCENE_KINDS, "held_object": 0.3, "egocentric": 0.25, "side": 0.2}
#: the second stage also sees this share of frames of the synthetic Kinect renderer (``handviz
#: synth``): the model's own hand (a box of a palm, which a stage that has seen held boxes
#: would otherwise take for one) in random poses inside the ranges, its forearm, a torso or not
MODEL_FRAME_SHARE = 0.25
#: the synthetic renderer's labels as the scenes' classes
_RENDERER_CLASSES = np.array([BACKGROUND, HAND, ARM, BODY, BACKGROUND], dtype=np.uint8)


def model_frame(seed: int, k: int) -> SimpleNamespace:
    """Frame k of the synthetic renderer's random poses: depth, labels and intrinsics."""
    rng = np.random.default_rng([seed, k, 2])
    lo = np.where(np.isfinite(LOWER), LOWER, 0.0)
    hi = np.where(np.isfinite(UPPER), UPPER, 0.0)
    theta = rng.uniform(lo, hi)
    theta[:3] = rng.uniform([-150, -150, -1000], [150, 50, -450])
    renderer = SceneRenderer(HandModel(), KINECT_V1, KinectNoise(torso=bool(rng.random() < 0.5)))
    torso = renderer.torso_centre(theta, rng)
    depth, labels = renderer.render(theta, torso, rng, labels=True)
    return SimpleNamespace(depth=depth, labels=_RENDERER_CLASSES[labels], intrinsics=KINECT_V1)


def dataset(n: int, seed: int, rng: np.random.Generator, pick_pixels, model_share: float = 0.0):
    """Features and classes of the pixels ``pick_pixels(scene, rng)`` picks in n scenes (of
    which ``model_share`` are the synthetic renderer's frames)."""
    xs, ys = [], []
    kinds = list(TRAIN_KINDS)
    weights = np.array([TRAIN_KINDS[k] for k in kinds])
    for k in range(n):
        if model_share and np.random.default_rng([seed, k, 3]).random() < model_share:
            scene = model_frame(seed, k)
        else:
            pick = np.random.default_rng([seed, k, 1]).choice(len(kinds), p=weights / weights.sum())
            scene = random_scene(np.random.default_rng([seed, k]), kind=kinds[pick])
        x, y = pick_pixels(scene, rng)
        xs.append(x)
        ys.append(y)
    return np.concatenate(xs), np.concatenate(ys)


def flatten(estimators, n_classes: int) -> dict[str, np.ndarray]:
    """scikit-learn's trees as one set of flat arrays (node indices offset per tree)."""
    parts = {k: [] for k in ("feature", "threshold", "left", "right", "value")}
    roots, start = [], 0
    for est in estimators:
        t = est.tree_
        leaf = t.children_left < 0
        parts["feature"].append(np.where(leaf, -1, t.feature).astype(np.int32))
        parts["threshold"].append(t.threshold.astype(np.float32))
        parts["left"].append(np.where(leaf, -1, t.children_left + start).astype(np.int32))
        parts["right"].append(np.where(leaf, -1, t.children_right + start).astype(np.int32))
        value = t.value[:, 0, :n_classes]
        parts["value"].append((value / value.sum(axis=1, keepdims=True)).astype(np.float32))
        roots.append(start)
        start += t.node_count
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["roots"] = np.array(roots, dtype=np.int32)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # defaults per stage: (first, context, fine), what the shipped forests were made with
    p.add_argument("--scenes", type=int, help="training scenes (1600; context, fine 1500)")
    p.add_argument("--test-scenes", type=int, help="held-out scenes (200; context, fine 150)")
    p.add_argument("--features", type=int, default=400, help="candidate features (400)")
    p.add_argument("--trees", type=int, help="trees (4; context 2; fine 4)")
    p.add_argument("--depth", type=int, default=18, help="the trees' largest depth (18)")
    p.add_argument("--min-leaf", type=int, default=10)
    p.add_argument(
        "--max-features",
        type=float,
        help="share of features tried a split (0.05; context 0.1; fine 0.05)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the features and the forest")
    p.add_argument("--out", type=Path, default=None, help="where to write it (the package's)")
    p.add_argument("--stage", choices=("first", "context", "fine"), default="first")
    args = p.parse_args()
    first = args.stage == "first"
    stage = ("first", "context", "fine").index(args.stage)
    for name, defaults in (("scenes", (1600, 1500, 1500)), ("test_scenes", (200, 150, 150)),
                           ("max_features", (0.05, 0.1, 0.05)), ("trees", (4, 2, 4))):  # fmt: skip
        if getattr(args, name) is None:
            setattr(args, name, defaults[stage])
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.metrics import confusion_matrix

    rng = np.random.default_rng(args.seed)
    channels, model_share, classes = None, 0.0, LABEL_NAMES
    if first:
        offs = offsets(args.features, rng)
        out_file = args.out or FOREST_FILE

        def pick_pixels(scene, rng):
            return sample(scene, rng, offs)

    elif args.stage == "fine":
        offs, channels = fine_offsets(rng)
        out_file = args.out or FINE_FOREST_FILE
        classes = ("other", "hand")

        def pick_pixels(scene, rng):
            return sample_fine(scene, rng, offs, channels)

    else:
        offs, channels = context_offsets(rng)
        out_file = args.out or CONTEXT_FOREST_FILE
        model_share = MODEL_FRAME_SHARE

        def pick_pixels(scene, rng):
            return sample_context(scene, rng, offs, channels)

    t0 = time.perf_counter()
    x, y = dataset(args.scenes, TRAIN_SEED, rng, pick_pixels, model_share)
    print(f"{len(y):,} pixels of {args.scenes} scenes in {time.perf_counter() - t0:.0f} s")
    t0 = time.perf_counter()
    forest = RandomForestClassifier(
        n_estimators=args.trees,
        max_depth=args.depth,
        min_samples_leaf=args.min_leaf,
        max_features=args.max_features,
        n_jobs=-1,
        random_state=args.seed,
    )
    forest.fit(x, y)
    print(f"fitted in {time.perf_counter() - t0:.0f} s")
    del x
    xt, yt = dataset(args.test_scenes, TEST_SEED, rng, pick_pixels, model_share)
    cm = confusion_matrix(yt, forest.predict(xt), labels=range(len(classes)))
    recall = np.diag(cm) / np.maximum(cm.sum(axis=1), 1)
    nodes = sum(e.tree_.node_count for e in forest.estimators_)
    card = (
        {"context": "second stage (auto-context): ", "fine": "fine stage (this hand or not): "}.get(
            args.stage, ""
        )
        + f"random forest, {args.trees} trees of depth <= {args.depth} ({nodes} nodes), "
        f"{len(offs)} candidate features, min leaf {args.min_leaf}, seed {args.seed}; "
        f"trained on {len(y):,} pixels of {args.scenes} random scenes (seed {TRAIN_SEED}"
        + (f"; {model_share:g} of them the synthetic renderer's" if model_share else "")
        + "); "
        "per-class recall on the pixels of "
        f"{args.test_scenes} unseen scenes (seed {TEST_SEED}): "
        + ", ".join(f"{n} {r:.3f}" for n, r in zip(classes, recall, strict=True))
    )
    print(card)
    print(cm)
    trees = flatten(forest.estimators_, len(classes))
    out = PixelForest(offsets=offs, classes=classes, card=card, channels=channels, **trees)
    path = out.save(out_file)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
