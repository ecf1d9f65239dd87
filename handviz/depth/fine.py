"""The fine stage of segmentation: the hand's pixels checked one by one at full resolution.

The coarse search (:mod:`handviz.depth.segmentation`) finds the hand on a grid of every 4th
pixel, and its cells are too big for the edges that matter most: a bottle held at the fingers'
depth, a box in the grasp, the last centimetres of the forearm at the wrist. A third forest
(``FINE_FOREST_FILE``, trained by ``scripts/train_pixel_forest.py --stage fine``) reads, at each
full-resolution pixel of the hand and of a ring around it (``fine_ring_mm``, at the hand's depth
within ``fine_gate_mm``; see :class:`handviz.depth.segmentation.SegmentationParams`):

- depth comparisons around the pixel, as the first forest does (:mod:`handviz.depth.classifier`);
- the coarse hand's own mask at offsets around it (its shape: fingers are thin, a held object is
  a wide blob in front of them);
- the coarse forests' shares (hand, arm, object) there.

It says whether the pixel belongs to this hand. The ring's pixels it calls hand
(``fine_add_share``) join; the coarse hand's own leave below ``fine_keep_share``, but only when
the coarse forests saw an object touching the hand (on real palms, flat as a box, this forest
alone is not to be trusted), and otherwise are not read at all. The pieces that overlap the
coarse hand are the hand; when it keeps too little (``fine_min_kept``), the coarse hand stands.
It reads a subsample of the pixels (at most ``fine_budget``; each pixel takes the mean of the
read ones in its 3 x 3 block neighbourhood), about 2.5 ms a frame.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage as ndi

from handviz.depth.classifier import FOREST_FILE, PixelForest, shipped_forest
from handviz.depth.labels import OBJECT

if TYPE_CHECKING:  # the coarse analysis of a frame, made by segmentation
    from handviz.depth.segmentation import _Coarse

#: where the fine stage's forest lives (in the package)
FINE_FOREST_FILE = FOREST_FILE.with_name("pixel_forest_fine.npz")
#: what the fine forest reads besides the depth, channel by channel (its ``channels`` index them)
FINE_CHANNELS: tuple[str, ...] = (
    "the coarse hand's mask",
    "hand share",
    "arm share",
    "object share (first stage)",
    "object (the coarse class)",
)
#: the window read around the hand (pixels): probes beyond it read as far (no reading)
WINDOW_MARGIN_PX = 40
#: where the hand's pixels may leave, the pieces left smaller than this share of the largest go
CRUMB_SHARE = 0.05
_SQUARE = ndi.generate_binary_structure(2, 2)


@lru_cache(maxsize=1)
def fine_forest() -> PixelForest:
    """The fine stage's forest that ships with the package (loaded once)."""
    make = "python scripts/train_pixel_forest.py --stage fine"
    return shipped_forest(FINE_FOREST_FILE, "fine-stage pixel classifier", make)


def depth_band(
    d: np.ndarray, mask: np.ndarray, size: int, gate_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """At each pixel, the depths within ``gate_mm`` of the ``mask``'s depths in the size x size
    box around it: (lo, hi), float32 (empty, lo > hi, where the box holds none of the mask)."""
    gate = np.float32(gate_mm)
    hi = ndi.maximum_filter(np.where(mask, d, -np.inf), size=size) + gate
    lo = ndi.minimum_filter(np.where(mask, d, np.inf), size=size) - gate
    return lo, hi


def fine_window(
    depth: np.ndarray,
    crop: np.ndarray,
    corner: tuple[int, int],
    fx: float,
    ring_mm: float,
    gate_mm: float,
) -> tuple[tuple[slice, slice], np.ndarray, np.ndarray, np.ndarray]:
    """The window around a hand of a frame's ``depth``, the hand given as the mask ``crop``
    whose first pixel is at ``corner`` (row, column): the window's slices, its depth (float32),
    the hand's mask in it, and the pixels to check (the mask and the ring around it: within
    ``ring_mm`` of it at its depth, no farther than ``gate_mm`` in depth from its pixels
    there)."""
    vs, us = np.nonzero(crop)
    vs, us = vs + corner[0], us + corner[1]
    h, w = depth.shape
    z = float(np.median(depth[vs, us]))
    ring = max(1, int(round(ring_mm * fx / z)))
    m0 = WINDOW_MARGIN_PX
    win = (
        slice(max(int(vs.min()) - m0, 0), min(int(vs.max()) + m0 + 1, h)),
        slice(max(int(us.min()) - m0, 0), min(int(us.max()) + m0 + 1, w)),
    )
    d = np.ascontiguousarray(depth[win], dtype=np.float32)
    m = np.zeros(d.shape, dtype=bool)
    m[vs - win[0].start, us - win[1].start] = True
    # the hand's depths within the ring's reach of each pixel, on every second pixel each way
    # (the ring is tens of pixels wide), then brought back: only in the box that the ring can
    # reach (its first row and column even, on the same grid as the window's)
    box = _ring_box(vs - win[0].start, us - win[1].start, ring, d.shape)
    m2, d2 = m[box][::2, ::2], d[box][::2, ::2]
    lo, hi = depth_band(d2, m2, ring + 1, gate_mm)
    shape = d[box].shape
    hi = np.repeat(np.repeat(hi, 2, axis=0), 2, axis=1)[: shape[0], : shape[1]]
    lo = np.repeat(np.repeat(lo, 2, axis=0), 2, axis=1)[: shape[0], : shape[1]]
    region = m.copy()
    region[box] |= (d[box] > 0) & (d[box] >= lo) & (d[box] <= hi)
    return win, d, m, region


def _ring_box(vs: np.ndarray, us: np.ndarray, ring: int, shape: tuple[int, int]):
    """The slices of a window that the ring around pixels (vs, us) can reach, starting at an
    even row and column."""
    reach = ring + 4  # the filter's half-width on the half grid, and its rounding
    r0, c0 = max(int(vs.min()) - reach, 0) // 2 * 2, max(int(us.min()) - reach, 0) // 2 * 2
    return (slice(r0, min(int(vs.max()) + reach + 1, shape[0])),
            slice(c0, min(int(us.max()) + reach + 1, shape[1])))  # fmt: skip


def fine_shares(coarse: _Coarse, win: tuple[slice, slice], m: np.ndarray) -> np.ndarray:
    """The channels the fine forest reads (``FINE_CHANNELS``) over the window, (h, w, C)
    float32: the mask, and the coarse cells' shares at each pixel (the nearest coarse pixel)."""
    s, half = coarse.s, coarse.s // 2
    h, w = coarse.d.shape
    # the coarse pixels under the window, each repeated over the s x s pixels it stands for
    r0, c0 = (win[0].start + half) // s, (win[1].start + half) // s
    r1, c1 = min((win[0].stop - 1 + half) // s + 1, h), min((win[1].stop - 1 + half) // s + 1, w)
    cells = np.empty((r1 - r0, c1 - c0, len(FINE_CHANNELS)), dtype=np.float32)
    cells[..., 1] = coarse.hand_share[r0:r1, c0:c1]
    cells[..., 2] = coarse.arm_share[r0:r1, c0:c1]
    cells[..., 3] = coarse.first_shares[r0:r1, c0:c1, OBJECT]
    cells[..., 4] = coarse.cls[r0:r1, c0:c1] == OBJECT
    rows = np.minimum((np.arange(win[0].start, win[0].stop) + half) // s, h - 1) - r0
    cols = np.minimum((np.arange(win[1].start, win[1].stop) + half) // s, w - 1) - c0
    out = np.repeat(cells, np.bincount(rows, minlength=r1 - r0), axis=0)
    out = np.repeat(out, np.bincount(cols, minlength=c1 - c0), axis=1)
    out[..., 0] = m
    return out


def fine_mask(
    depth: np.ndarray,
    fx: float,
    fy: float,
    crop: np.ndarray,
    corner: tuple[int, int],
    coarse: _Coarse,
    ring_mm: float,
    gate_mm: float,
    budget: int,
    keep_share: float,
    add_share: float,
    forest: PixelForest | None = None,
) -> tuple[tuple[slice, slice], np.ndarray, np.ndarray]:
    """The fine stage's hand around the coarse one (the mask ``crop`` at ``corner``, see
    :func:`fine_window`): the window, the hand in it (bool), and the forest's hand share at each
    pixel checked (0 elsewhere). A pixel of the coarse hand stays if the forest's hand share
    there is at least ``keep_share``; one of the ring joins if it is at least ``add_share``."""
    forest = forest or fine_forest()
    win, d, m, region = fine_window(depth, crop, corner, fx, ring_mm, gate_mm)
    shares = fine_shares(coarse, win, m)
    # the pixels checked lie in the box the ring reaches; work there, in window coordinates
    box = _bounds(region)
    mb, rb = m[box], region[box]
    # the hand's own pixels stay whatever the forest says (keep_share 0): only the ring is read
    r, c = np.nonzero(rb & ~mb if keep_share <= 0 else rb)
    r += box[0].start
    c += box[1].start
    t = max(1, int(np.ceil(np.sqrt(len(r) / budget))))  # read every t-th pixel each way
    asked = (r % t == t // 2) & (c % t == t // 2)
    ra, ca = r[asked], c[asked]
    out = forest.predict(d, ra, ca, fx, fy, shares)
    # each pixel: the mean of the read ones in its block and the 8 around it
    gh, gw = d.shape[0] // t + 1, d.shape[1] // t + 1
    read = np.zeros((gh, gw), dtype=np.float32)
    share = np.zeros((gh, gw), dtype=np.float32)
    read[ra // t, ca // t] = 1.0
    share[ra // t, ca // t] = out[:, 1]
    read = ndi.uniform_filter(read, size=3, mode="constant")[r // t, c // t]
    share = ndi.uniform_filter(share, size=3, mode="constant")[r // t, c // t]
    p = np.where(read > 0, share / np.maximum(read, 1e-6), m[r, c])
    prob = np.zeros(d.shape, dtype=np.float32)
    if keep_share <= 0:
        prob[m] = 1.0
    prob[r, c] = p
    pb = prob[box]
    keep = np.zeros(d.shape, dtype=bool)
    keep_b = pb >= np.where(mb, np.float32(keep_share), np.float32(add_share))
    # the pieces that overlap the coarse hand (a thumb split off by a depth jump is one); where
    # its pixels may leave, not the crumbs they leave of a held object
    pieces, n = ndi.label(keep_b, structure=_SQUARE)
    if n == 0:
        return win, keep, prob
    size = np.bincount(pieces.ravel(), minlength=n + 1)
    over = np.bincount(pieces.ravel(), weights=mb.ravel(), minlength=n + 1)
    size[0], over[0] = 0, 0
    good = (over > 0) & (size >= (CRUMB_SHARE if keep_share > 0 else 0.0) * size.max())
    keep[box] = good[pieces]
    return win, keep, prob


def _bounds(mask: np.ndarray) -> tuple[slice, slice]:
    """The slices of the smallest box that holds a mask's pixels."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1)
