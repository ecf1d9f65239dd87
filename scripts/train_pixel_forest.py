"""Train the per-pixel classifier that ships with handviz (handviz/depth/data/pixel_forest.npz).

    python scripts/train_pixel_forest.py              # the shipped forest (seeded: the same again)
    python scripts/train_pixel_forest.py --scenes 300 --out /tmp/forest.npz   # a quick one

It renders random scenes (handviz.depth.scenes, seeded), samples labelled pixels of each class
from each, computes every candidate depth-comparison feature (handviz.depth.classifier), fits a
scikit-learn random forest, and writes its trees in the flat form the compiled inference reads,
with a card saying how it was made and how it scored on scenes it did not see. Needs
scikit-learn (pip install scikit-learn); the installed package does not.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from handviz.depth.classifier import FOREST_FILE, PixelForest, coarse_grid, features  # noqa: E402
from handviz.depth.labels import ARM, HAND, OBJECT  # noqa: E402
from handviz.depth.labels import LABEL_CLASSES as LABEL_NAMES  # noqa: E402
from handviz.depth.scenes import SCENE_KINDS, random_scene  # noqa: E402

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


#: the kinds of view trained on, weighted towards the hard ones (a hand holding something)
TRAIN_KINDS = {**SCENE_KINDS, "held_object": 0.3, "egocentric": 0.25, "side": 0.2}


def dataset(n: int, seed: int, rng: np.random.Generator, offs: np.ndarray):
    xs, ys = [], []
    kinds = list(TRAIN_KINDS)
    weights = np.array([TRAIN_KINDS[k] for k in kinds])
    for k in range(n):
        pick = np.random.default_rng([seed, k, 1]).choice(len(kinds), p=weights / weights.sum())
        scene = random_scene(np.random.default_rng([seed, k]), kind=kinds[pick])
        x, y = sample(scene, rng, offs)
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
    p.add_argument("--scenes", type=int, default=1600, help="training scenes (1600)")
    p.add_argument("--test-scenes", type=int, default=200, help="held-out scenes (200)")
    p.add_argument("--features", type=int, default=400, help="candidate features (400)")
    p.add_argument("--trees", type=int, default=4)
    p.add_argument("--depth", type=int, default=18, help="the trees' largest depth (18)")
    p.add_argument("--min-leaf", type=int, default=10)
    p.add_argument("--seed", type=int, default=0, help="seed of the features and the forest")
    p.add_argument("--out", type=Path, default=FOREST_FILE)
    args = p.parse_args()
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.metrics import confusion_matrix

    rng = np.random.default_rng(args.seed)
    offs = offsets(args.features, rng)
    t0 = time.perf_counter()
    x, y = dataset(args.scenes, TRAIN_SEED, rng, offs)
    print(f"{len(y):,} pixels of {args.scenes} scenes in {time.perf_counter() - t0:.0f} s")
    t0 = time.perf_counter()
    forest = RandomForestClassifier(
        n_estimators=args.trees,
        max_depth=args.depth,
        min_samples_leaf=args.min_leaf,
        max_features=0.05,
        n_jobs=-1,
        random_state=args.seed,
    )
    forest.fit(x, y)
    print(f"fitted in {time.perf_counter() - t0:.0f} s")
    del x
    xt, yt = dataset(args.test_scenes, TEST_SEED, rng, offs)
    cm = confusion_matrix(yt, forest.predict(xt), labels=range(len(LABEL_NAMES)))
    recall = np.diag(cm) / np.maximum(cm.sum(axis=1), 1)
    nodes = sum(e.tree_.node_count for e in forest.estimators_)
    card = (
        f"random forest, {args.trees} trees of depth <= {args.depth} ({nodes} nodes), "
        f"{args.features} candidate features, min leaf {args.min_leaf}, seed {args.seed}; "
        f"trained on {len(y):,} pixels of {args.scenes} random scenes (seed {TRAIN_SEED}); "
        "per-class recall on the pixels of "
        f"{args.test_scenes} unseen scenes (seed {TEST_SEED}): "
        + ", ".join(f"{n} {r:.3f}" for n, r in zip(LABEL_NAMES, recall, strict=True))
    )
    print(card)
    print(cm)
    trees = flatten(forest.estimators_, len(LABEL_NAMES))
    out = PixelForest(offsets=offs, classes=LABEL_NAMES, card=card, **trees)
    path = out.save(args.out)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
