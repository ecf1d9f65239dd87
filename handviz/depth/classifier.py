"""A per-pixel classifier of depth images: hand, arm, body, object or background.

A random forest on depth-comparison features (Shotton et al. 2011; Keskin et al. 2012 for
hands): at pixel p of depth z, feature f compares the depth at two offsets ``a`` and ``b``,
given in mm and scaled by 1/z into pixels, so a feature means the same thing at any distance:
``d(p + a f/z) - d(p + b f/z)`` (b = 0 for many: the depth relative to p's own). A probe that
leaves the image or meets no reading reads as far behind. Each tree asks a few of them on the
way to a leaf that holds the share of each class among the training pixels that reached it.

It is trained on the renderer's own labelled scenes (:mod:`handviz.depth.scenes`) by
``scripts/train_pixel_forest.py``, which writes the file this module loads
(``handviz/depth/data/pixel_forest.npz``; a few MB). Inference is a compiled loop over the
pixels asked for (numba), so a segmentation can classify a coarse grid of a frame in a few
milliseconds. Training needs scikit-learn; using the forest does not.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import numba
import numpy as np

#: where the trained forest lives (in the package)
FOREST_FILE = Path(__file__).with_name("data") / "pixel_forest.npz"
#: the second stage (auto-context): a forest that reads the first one's class shares around a
#: pixel too
CONTEXT_FOREST_FILE = FOREST_FILE.with_name("pixel_forest_context.npz")
#: a probe outside the image or on a pixel without reading is this far behind the centre (mm)
FAR_MM = np.float32(1000.0)
#: features are clipped to +-this (mm): beyond it only the sign matters
CLIP_MM = np.float32(400.0)


@numba.njit(cache=True, inline="always")
def _probe(depth, row, col, z):
    if row < 0 or col < 0 or row >= depth.shape[0] or col >= depth.shape[1]:
        return z + FAR_MM
    v = depth[row, col]
    return z + FAR_MM if v <= 0 else v


@numba.njit(cache=True, inline="always")
def _feature(depth, row, col, z, sx, sy, off):
    a = _probe(depth, row + int(round(off[1] * sy)), col + int(round(off[0] * sx)), z)
    b = _probe(depth, row + int(round(off[3] * sy)), col + int(round(off[2] * sx)), z)
    return min(max(a - b, -CLIP_MM), CLIP_MM)


@numba.njit(cache=True, inline="always")
def _context_feature(depth, shares, row, col, z, sx, sy, off, channel):
    """A depth comparison (channel < 0), or the first stage's share of class ``channel`` at
    offset a (0 outside the image: nothing is there)."""
    if channel < 0:
        return _feature(depth, row, col, z, sx, sy, off)
    r = row + int(round(off[1] * sy))
    c = col + int(round(off[0] * sx))
    if r < 0 or c < 0 or r >= shares.shape[0] or c >= shares.shape[1]:
        return np.float32(0.0)
    return shares[r, c, channel]


@numba.njit(cache=True, nogil=True)
def feature_loop(depth, shares, rows, cols, fx, fy, offsets, channels, out):
    """Every feature (F) of every pixel asked (N), depth comparisons and (a second stage's)
    first-stage shares: out (N, F). For training."""
    for i in range(rows.shape[0]):
        r, c = rows[i], cols[i]
        z = depth[r, c]
        sx, sy = fx / z, fy / z
        for f in range(offsets.shape[0]):
            out[i, f] = _context_feature(depth, shares, r, c, z, sx, sy, offsets[f], channels[f])


#: what a node of :attr:`PixelForest.packed` is (its column 0): a leaf, a depth comparison, one
#: whose second probe is the pixel itself (b = 0: its depth, read without looking), or (>= 0)
#: a second stage's share of that class
LEAF, DEPTH, CENTRED = -3, -2, -1


@numba.njit(cache=True, nogil=True)
def forest_loop(depth, shares, rows, cols, fx, fy, nodes, links, roots, out):
    """Class shares (N, C) of the pixels asked, averaged over the trees; one loop for both
    stages (a first stage's ``shares`` are never read). The forest is laid out as
    :attr:`PixelForest.packed` (``nodes`` its float32 view, ``links`` its int32 view): a
    node's kind, probes and threshold, or a leaf's shares, in one row; a split's left child
    the next row, so the processor's guess of the branch knows the next row's address and its
    loads run ahead (a left child read from the row made the walk 1.7x slower)."""
    n_trees = roots.shape[0]
    n_classes = out.shape[1]
    h, w = depth.shape
    for i in range(rows.shape[0]):
        r, c = rows[i], cols[i]
        z = depth[r, c]
        far = z + FAR_MM  # what a probe outside the image or without a reading reads
        centre = far if z <= 0 else z
        sx, sy = fx / z, fy / z
        for k in range(n_classes):
            out[i, k] = 0.0
        for t in range(n_trees):
            node = roots[t]
            while True:
                kind = links[node, 0]
                if kind == LEAF:
                    break
                ra = r + int(np.rint(nodes[node, 3] * sy))
                ca = c + int(np.rint(nodes[node, 2] * sx))
                inside = ra >= 0 and ca >= 0 and ra < h and ca < w
                if kind >= 0:  # the first stage's share of class ``kind`` (0 outside)
                    v = shares[ra, ca, kind] if inside else np.float32(0.0)
                else:
                    a = depth[ra, ca] if inside else far
                    if a <= 0:
                        a = far
                    b = centre
                    if kind == DEPTH:
                        rb = r + int(np.rint(nodes[node, 5] * sy))
                        cb = c + int(np.rint(nodes[node, 4] * sx))
                        b = depth[rb, cb] if rb >= 0 and cb >= 0 and rb < h and cb < w else far
                        if b <= 0:
                            b = far
                    v = min(max(a - b, -CLIP_MM), CLIP_MM)
                node = node + 1 if v <= nodes[node, 6] else links[node, 1]
            for k in range(n_classes):
                out[i, k] += nodes[node, 1 + k]
        for k in range(n_classes):
            out[i, k] /= n_trees


#: what a first stage's loop is given for the shares it never reads
_NO_SHARES = np.zeros((1, 1, 1), dtype=np.float32)


@lru_cache(maxsize=4)
def _depth_only(n_features: int) -> np.ndarray:
    """A first stage's channels: every feature a depth comparison."""
    return np.full(n_features, -1, dtype=np.int32)


@dataclass(frozen=True)
class PixelForest:
    """A trained forest: feature offsets and the trees, flattened (children as node indices,
    ``feature`` -1 at a leaf), and the class names of ``value``'s columns."""

    offsets: np.ndarray  # (F, 4) float32: a (x, y) and b (x, y) in mm
    feature: np.ndarray  # (nodes,) int32
    threshold: np.ndarray  # (nodes,) float32
    left: np.ndarray  # (nodes,) int32
    right: np.ndarray  # (nodes,) int32
    value: np.ndarray  # (nodes, C) float32: class shares at the leaves
    roots: np.ndarray  # (trees,) int32
    classes: tuple[str, ...]
    card: str = ""  # how it was made (the training script's summary)
    #: a second stage's features: -1 a depth comparison, c >= 0 the first stage's share of
    #: class c at offset a (None: a first stage, depth comparisons only)
    channels: np.ndarray | None = None  # (F,) int32

    def predict(
        self,
        depth: np.ndarray,
        rows: np.ndarray,
        cols: np.ndarray,
        fx: float,
        fy: float,
        shares: np.ndarray | None = None,
    ) -> np.ndarray:
        """Class shares (N, C) at pixels (rows, cols) of a depth image (mm, 0 = no reading)
        whose focal lengths are fx, fy (pixels of this image). Every pixel asked must have a
        reading. A second stage also reads ``shares`` (H, W, K), the first stage's class
        shares of every pixel of the image (0 where it was not asked), or whatever K channels
        its ``channels`` index (the fine stage's, :mod:`handviz.depth.fine`)."""
        depth = np.ascontiguousarray(depth, dtype=np.float32)
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        cols = np.ascontiguousarray(cols, dtype=np.int64)
        out = np.empty((len(rows), len(self.classes)), dtype=np.float32)
        if self.channels is None:
            shares = _NO_SHARES
        elif (
            shares is None
            or shares.shape[:2] != depth.shape
            or shares.ndim != 3
            or shares.shape[2] <= self.channels.max()
        ):
            raise ValueError(
                f"a second-stage forest needs the first stage's shares (the channels it reads), "
                f"shape {depth.shape + (int(self.channels.max()) + 1,)}, got "
                f"{None if shares is None else shares.shape}"
            )
        else:
            shares = np.ascontiguousarray(shares, dtype=np.float32)
        nodes = self.packed
        forest_loop(depth, shares, rows, cols, float(fx), float(fy), nodes,
                    nodes.view(np.int32), self.roots, out)  # fmt: skip
        return out

    @cached_property
    def packed(self) -> np.ndarray:
        """The nodes as :func:`forest_loop` reads them, one float32 row each, in the trees'
        depth-first order (a split's left child is the next row): column 0 the node's kind
        (:data:`LEAF`, :data:`DEPTH`, :data:`CENTRED`, or a class c >= 0: the first stage's
        share of c) and a split's right child in 1 (both int32: the loop reads them through
        an int32 view); a split's offsets a (x, y), b (x, y) in 2-5 and its threshold in 6; a
        leaf's class shares from 1 on."""
        split = np.flatnonzero(self.feature >= 0)
        if not np.array_equal(self.left[split], split + 1):
            raise ValueError("the forest's nodes are not in depth-first order (a split's left "
                             "child right after it), as scikit-learn writes them")  # fmt: skip
        leaf = np.flatnonzero(self.feature < 0)
        n_classes = self.value.shape[1]
        packed = np.zeros((len(self.feature), max(8, 1 + n_classes)), dtype=np.float32)
        links = packed.view(np.int32)
        f = self.feature[split]
        kind = np.where((self.offsets[f, 2] == 0) & (self.offsets[f, 3] == 0), CENTRED, DEPTH)
        if self.channels is not None:
            kind = np.where(self.channels[f] >= 0, self.channels[f], kind)
        links[split, 0] = kind
        links[split, 1] = self.right[split]
        packed[split, 2:6] = self.offsets[f]
        packed[split, 6] = self.threshold[split]
        links[leaf, 0] = LEAF
        packed[leaf, 1 : 1 + n_classes] = self.value[leaf]
        return packed

    def save(self, path: str | Path) -> Path:
        from handviz.files import write_atomic

        arrays = {
            name: getattr(self, name)
            for name in ("offsets", "feature", "threshold", "left", "right", "value", "roots")
        }
        arrays["classes"] = np.array(self.classes)
        arrays["card"] = np.array(self.card)
        if self.channels is not None:
            arrays["channels"] = self.channels
        return write_atomic(path, lambda fh: np.savez_compressed(fh, **arrays))

    @classmethod
    def load(cls, path: str | Path) -> PixelForest:
        with np.load(path, allow_pickle=False) as z:
            return cls(
                offsets=z["offsets"].astype(np.float32),
                feature=z["feature"].astype(np.int32),
                threshold=z["threshold"].astype(np.float32),
                left=z["left"].astype(np.int32),
                right=z["right"].astype(np.int32),
                value=z["value"].astype(np.float32),
                roots=z["roots"].astype(np.int32),
                classes=tuple(str(c) for c in z["classes"]),
                card=str(z["card"]),
                channels=z["channels"].astype(np.int32) if "channels" in z.files else None,
            )


#: the coarse grid is about this many pixels wide (every round(width / COARSE_WIDTH)-th pixel)
COARSE_WIDTH = 160


def coarse_stride(width: int) -> int:
    """The stride of the coarse grid the forest reads for an image ``width`` pixels wide."""
    return max(1, round(width / COARSE_WIDTH))


def coarse_grid(depth: np.ndarray, intrinsics, *more: np.ndarray, stride: int | None = None):
    """The coarse grid of a depth image as the forest reads it: every stride-th pixel (depth
    float32 mm), the intrinsics of that grid, and the same pixels of any further images."""
    s = stride or coarse_stride(intrinsics.width)
    grid = np.ascontiguousarray(depth[::s, ::s], dtype=np.float32)
    return (grid, *(m[::s, ::s] for m in more), intrinsics.subsampled(s))


def shipped_forest(path: Path, what: str, make: str) -> PixelForest:
    """A forest that ships with the package, or an error naming the file and how to make it."""
    if not path.is_file():
        raise FileNotFoundError(f"the {what} {path} is missing; make it with: {make}")
    return PixelForest.load(path)


@lru_cache(maxsize=1)
def pixel_forest() -> PixelForest:
    """The forest that ships with the package (loaded once)."""
    return shipped_forest(FOREST_FILE, "pixel classifier", "python scripts/train_pixel_forest.py")


@lru_cache(maxsize=1)
def context_forest() -> PixelForest:
    """The second stage that ships with the package (loaded once)."""
    return shipped_forest(
        CONTEXT_FOREST_FILE,
        "second-stage pixel classifier",
        "python scripts/train_pixel_forest.py --stage context",
    )


def features(
    depth: np.ndarray, rows: np.ndarray, cols: np.ndarray, fx: float, fy: float, offsets
) -> np.ndarray:
    """Every feature of the pixels asked (N, F), for training."""
    return context_features(
        depth, _NO_SHARES, rows, cols, fx, fy, offsets, _depth_only(len(offsets))
    )


def context_features(
    depth: np.ndarray,
    shares: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    fx: float,
    fy: float,
    offsets,
    channels,
) -> np.ndarray:
    """Every feature of the pixels asked (N, F) of a second stage (``channels``: see
    :attr:`PixelForest.channels`), for training."""
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    out = np.empty((len(rows), len(offsets)), dtype=np.float32)
    feature_loop(depth, np.ascontiguousarray(shares, np.float32), np.asarray(rows, np.int64),
                 np.asarray(cols, np.int64), float(fx), float(fy),
                 np.ascontiguousarray(offsets, np.float32),
                 np.ascontiguousarray(channels, np.int32), out)  # fmt: skip
    return out
