"""Find the hands in a full depth frame, and cut each at the wrist.

The hard cases are real: the torso is often as near as the hand or nearer, the forearm usually
runs off the image, the hand holds a bottle, a head-mounted camera sees a table full of things.
Neither "the nearest blob" nor "a blob that does not touch the border" works. What tells a hand
apart here is shape, measured in mm, at two scales: the limbs' outlines (below), and the local
depth pattern of each pixel, which a random forest trained on the renderer's labelled scenes
reads as hand, arm, body, object or background (:mod:`handviz.depth.classifier`):

1. On a coarse grid (every ``coarse_stride``-th pixel), take out the large planes (a table, a
   floor, a wall: :mod:`handviz.depth.planes`), then split the valid depth into smooth surfaces
   (connected components that do not cross a depth jump of more than ``jump_mm``).
2. Measure each pixel's local half-width (distance to its surface's edge, in mm at its depth).
   Whatever is thicker than ``body_half_width_mm`` (torso, head, wall) is body, together with
   what lies within that distance of it in the same surface (a morphological opening). What is
   left are limbs: arms and hands, which are thinner, and things of their size. The forest
   classifies the limb pixels, and a second forest (auto-context) those the first is unsure are
   hand, reading the first one's classes around them too; what they call an object or a body
   (a held bottle, a bowl, a head) leaves the limbs, and the fingers beyond a held object join
   the hand through it.
3. Limbs of hand size are candidates. A limb's anchor is where it leaves the image or joins a
   body; the point farthest from it starts the search for the tip. The arm's axis is the
   principal direction of the forearm part (``forearm_window`` hand lengths from there), the tip
   the most distal point along it. Across the axis, the arm's width profile shows the palm, then
   the narrower wrist and forearm: coming from the forearm, the cut goes where the width first
   rises ``wrist_rise`` above the forearm's, or falls ``wrist_drop`` below it (a palm seen
   edge-on is thinner than the forearm). Without a narrowing the cut is ``fallback_cut``
   hand lengths from the tip; without a forearm in view, nothing is cut. Each end of each limb
   is tried; each try is scored by nearness, a wrist narrowing, little contact with a body or
   the image edge, and how much more hand than arm the forest sees in its hand part (the sign of
   the right end; see ``rank_bonus_mm``, ``contact_penalty`` and ``label_weight_mm``). The best
   try of each limb is a hand; the best of those is the hand.
4. Back on the full-resolution image, around the coarse hand: the pixels whose depth agrees
   with the coarse hand pixels near them, on the hand's side of the wrist plane, and not in a
   cell the forest called an object or a body.
5. The fine stage (:mod:`handviz.depth.fine`): a third forest checks the hand's full-resolution
   pixels and a ring around it; what it calls hand in the ring joins, and where the forests saw
   an object touching the hand, what it calls something else leaves.

:func:`segment_hands` returns every hand found, best first; :func:`segment_hand` the best, or
the one at a pixel the user pointed at (``near=(u, v)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numba
import numpy as np
from scipy import ndimage as ndi

from handviz.depth.camera import Intrinsics, camera_to_world, pixels_to_world
from handviz.depth.classifier import coarse_stride, context_forest, pixel_forest
from handviz.depth.fine import depth_band, fine_mask
from handviz.depth.frames import DepthFrame
from handviz.depth.labels import ARM, BODY, HAND, OBJECT
from handviz.depth.planes import supporting_planes

# (pixel, its neighbour) slice pairs for the 4 direct neighbours
_DIRECT_NEIGHBOURS = [
    (
        (
            slice(max(-dv, 0), None if dv <= 0 else -dv),
            slice(max(-du, 0), None if du <= 0 else -du),
        ),
        (slice(max(dv, 0), None if dv >= 0 else dv), slice(max(du, 0), None if du >= 0 else du)),
    )
    for dv, du in ((-1, 0), (0, -1), (0, 1), (1, 0))
]


@numba.njit(cache=True, nogil=True)
def _label_loop(mask, diagonal, weights, out, parent, sums, boxes):
    """``ndimage.label`` of a uint8 (H, W) mask into ``out``, numbered alike (pieces in the
    order of their first pixel, row-major): 4-connected, or 8- with ``diagonal``; returns the
    number of pieces. ``parent`` holds H * W + 1 provisional numbers (one a pixel). If
    ``sums`` is not empty, sums[k] += each of piece k's ``weights``, row-major (as
    ``np.bincount`` adds them); if ``boxes`` is not empty, boxes[k] = its first and last row and
    column."""
    h, w = mask.shape
    n = 0
    for r in range(h):
        for c in range(w):
            if mask[r, c] == 0:
                out[r, c] = 0
                continue
            # the neighbours seen before: left, up, and up-left and up-right if diagonal
            lab = 0
            for k in range(4 if diagonal else 2):
                rr = r if k == 0 else r - 1
                cc = c - 1 if k == 0 or k == 2 else (c if k == 1 else c + 1)
                if rr < 0 or cc < 0 or cc >= w or out[rr, cc] == 0:
                    continue
                root = out[rr, cc]
                while parent[root] != root:
                    root = parent[root]
                if lab == 0:
                    lab = root
                elif root < lab:  # the smaller number is the root of the two
                    parent[lab] = root
                    lab = root
                elif root > lab:
                    parent[root] = lab
            if lab == 0:
                n += 1
                parent[n] = n
                lab = n
            out[r, c] = lab
    # a piece's root is its smallest provisional number, its first pixel's: numbered in that
    # order (a non-root's parent is smaller, so it is numbered by then)
    count = 0
    for k in range(1, n + 1):
        if parent[k] == k:
            count += 1
            parent[k] = -count
        else:
            parent[k] = parent[parent[k]]
    for k in range(1, count + 1 if boxes.shape[0] else 1):
        boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3] = h, -1, w, -1
    for r in range(h):
        for c in range(w):
            if out[r, c] > 0:
                k = -parent[out[r, c]]
                out[r, c] = k
                if sums.shape[0]:
                    sums[k] += weights[r, c]
                if boxes.shape[0]:
                    boxes[k, 0] = min(boxes[k, 0], r)
                    boxes[k, 1] = max(boxes[k, 1], r)
                    boxes[k, 2] = min(boxes[k, 2], c)
                    boxes[k, 3] = max(boxes[k, 3], c)
    return count


_NO_WEIGHTS = np.zeros((0, 0), dtype=np.float32)
_NO_SUMS = np.zeros(0)
_NO_BOXES = np.zeros((0, 4), dtype=np.int32)


def _label(mask: np.ndarray, diagonal: bool = False) -> tuple[np.ndarray, int]:
    """The 4-connected (or with ``diagonal`` 8-connected) pieces of a 2-D mask, numbered 1..n
    as ``ndimage.label`` numbers them (int32), and n: in half its time."""
    mask = np.ascontiguousarray(mask, dtype=np.bool_).view(np.uint8)
    out = np.empty(mask.shape, dtype=np.int32)
    parent = np.empty(mask.size + 1, dtype=np.int32)
    n = _label_loop(mask, diagonal, _NO_WEIGHTS, out, parent, _NO_SUMS, _NO_BOXES)
    return out, int(n)


def _label_sums(mask: np.ndarray, weights: np.ndarray, diagonal: bool = False, boxes: bool = False):
    """:func:`_label` and each piece's sum of ``weights`` (float32, the mask's
    shape), (n + 1,) with 0 for the background (``np.bincount``'s sums of its pieces' weights),
    and with ``boxes`` each piece's (first row, last row, first column, last column)."""
    mask = np.ascontiguousarray(mask, dtype=np.bool_).view(np.uint8)
    out = np.empty(mask.shape, dtype=np.int32)
    size = mask.size + 1
    sums = np.zeros(size)
    box = np.empty((size, 4), dtype=np.int32) if boxes else _NO_BOXES
    weights = np.ascontiguousarray(weights, dtype=np.float32)
    n = int(_label_loop(mask, diagonal, weights, out, np.empty(size, np.int32), sums, box))
    return (out, n, sums[: n + 1]) + ((box[: n + 1],) if boxes else ())


def _thirds_table() -> np.ndarray:
    """The 3 x 3 mean of a mask at a pixel from its neighbourhood's column counts a, b, c
    (0..3; left, middle, right) at index 16 a + 4 b + c, rounded as SciPy's uniform_filter
    rounds it: each column's count / 3 to float32, then their sum / 3 (all sums exact)."""
    third = (np.arange(4) / 3.0).astype(np.float32).astype(float)
    a, b, c = np.meshgrid(third, third, third, indexing="ij")
    return ((a + b + c) / 3.0).astype(np.float32).ravel()


_THIRDS = _thirds_table()


def _mean3_of_mask(mask: np.ndarray) -> np.ndarray:
    """``ndi.uniform_filter(mask.astype(np.float32), size=3, mode="constant")`` of a 2-D mask,
    to the bit, looked up from the column counts (its running sums of 0s and 1s, and of the
    thirds, are exact: a pixel's value depends on nothing else)."""
    h, w = mask.shape
    padded = np.zeros((h + 2, w + 2), dtype=np.uint8)
    padded[1:-1, 1:-1] = mask
    col = padded[:-2] + padded[1:-1] + padded[2:]  # (h, w + 2): each column's count
    return _THIRDS[col[:, :-2] * 16 + col[:, 1:-1] * 4 + col[:, 2:]]


class SegmentationError(ValueError):
    """No hand found in a frame (or none at the point given); the message says what was seen."""


@dataclass
class SegmentationParams:
    """Every knob of :func:`segment_hand` (lengths in mm, areas in mm^2)."""

    #: depth readings outside this range are ignored
    min_depth_mm: float = 200.0
    max_depth_mm: float = 2000.0
    #: the coarse grid used to find the hand: every n-th pixel in both directions (None: the
    #: stride that makes the grid about 160 pixels wide, 4 for 640 x 480)
    coarse_stride: int | None = None
    #: a larger depth step between neighbouring coarse pixels separates two surfaces
    jump_mm: float = 30.0
    #: large planes (a table top, a floor, a wall: seen area over plane_min_area_mm2, spread
    #: over plane_min_extent_mm both ways) are taken out of the surfaces first: an arm lying
    #: on a table meets it without a depth jump, and would be one thick "body" with it. A
    #: pixel within plane_tolerance_mm + plane_tolerance_mm_per_m2 * (depth in m)^2 of one is
    #: on it (the sensor's noise grows so; a finger on the table is about 15 mm thick)
    remove_planes: bool = True
    plane_tolerance_mm: float = 5.0
    plane_tolerance_mm_per_m2: float = 4.0
    plane_min_area_mm2: float = 100_000.0
    plane_min_extent_mm: float = 250.0
    #: parts locally thicker than this half-width (torso, head, wall) are body, not hand
    body_half_width_mm: float = 65.0
    #: coarse pixels this close to the image edge count as leaving the image
    border_margin_px: int = 2
    #: choosing among candidates: score = rank_bonus_mm * rank - hand depth (mm)
    #: - contact_penalty * contact (mm) + label_weight_mm * (hand share - arm share); rank 2 =
    #: wrist narrowing, 1 = fallback cut, 0 = no forearm; contact = how long the hand part
    #: touches a body or the image edge; the shares: the forest's mean class shares over the
    #: hand part's pixels
    rank_bonus_mm: float = 150.0
    contact_penalty: float = 3.0
    label_weight_mm: float = 150.0
    #: the forest's turn from arm to hand along the arm overrules the width profile's wrist
    #: when they lie farther apart than this (mm) and the mean lead of hand over arm share
    #: over label_turn_mm on its tip side exceeds that on its elbow side by label_turn_step
    #: (on real SR305 frames the forest's turn can lie 35 mm up the palm, the profile's not);
    #: a weaker wrist, where the width falls (a sleeve's cuff does that too) or the fallback
    #: cut, from labels_overrule_weak_mm
    labels_overrule_mm: float = 40.0
    labels_overrule_weak_mm: float = 20.0
    #: ... and from this far when the turn lies on the elbow side of the profile's wrist (a
    #: palm seen edge-on is no wider than the forearm for its first few cm)
    labels_overrule_elbow_mm: float = 20.0
    label_turn_mm: float = 30.0
    label_turn_step: float = 0.6
    #: a try cut at a wrist whose hand part the forest calls hand this surely (mean share)
    #: is not tried the other way round
    sure_hand_share: float = 0.5
    #: pixels of a hand part's elbow half whose arm share exceeds their hand share by this
    #: much leave it (a forearm pointing away from the camera, its wrist unseen in the profile)
    sure_arm_lead: float = 0.5
    #: a try whose hand part the forest calls hand less than this (mean share) is no hand
    min_hand_share: float = 0.1
    #: the forest reads every other limb pixel (a checkerboard; the rest take their
    #: neighbours' classes): half the time, the same hands
    classify_checkerboard: bool = True
    #: the second stage (auto-context, :data:`handviz.depth.classifier.CONTEXT_FOREST_FILE`)
    #: reads the limb pixels the first calls hand at least this surely (mean share) ...
    context: bool = True
    context_min_hand_share: float = 0.2
    #: ... and less surely than this; on every other row of the checkerboard (a quarter of
    #: the pixels; the smoothing spreads its classes to the others)
    context_max_hand_share: float = 0.7
    context_sparse: bool = True
    #: what the forest calls an object or a body leaves the limbs in pieces of this size
    min_other_area_mm2: float = 1200.0
    min_other_share: float = 0.55
    #: holes in a hand up to this size (mm^2) are filled (pixels of a palm the forest
    #: mistook for something else)
    max_hole_mm2: float = 800.0
    #: how many hands segment_hands returns at most (one per limb)
    max_hands: int = 4
    #: the expected hand length, wrist to the tip of the middle finger
    hand_length_mm: float = 190.0
    #: limbs smaller than this (seen area) are not tried
    min_hand_area_mm2: float = 3000.0
    #: a hand seen larger than this is rejected (the next candidate is tried)
    max_hand_area_mm2: float = 45000.0
    #: how many limb candidates to try, nearest first
    max_candidates: int = 6
    #: the forearm part (for the arm's axis): this range of distances from the tip, hand lengths
    forearm_window: tuple[float, float] = (1.0, 1.7)
    #: forearm parts with fewer coarse points are "no forearm visible"
    min_forearm_points: int = 8
    #: a forearm part less elongated than this (principal axes' ratio) gives no direction
    min_forearm_elongation: float = 1.5
    #: where the wrist is searched: this range of distances from the tip along the axis
    wrist_window: tuple[float, float] = (0.25, 1.3)
    #: a wrist narrowing counts only below a palm at least this wide
    min_palm_width_mm: float = 50.0
    #: the forearm's width is the median over this far fraction of the wrist window
    forearm_fraction: float = 0.35
    #: the wrist: coming from the forearm, where the width first rises this much above it ...
    wrist_rise: float = 0.2
    #: ... or falls this much below it (a palm seen edge-on, 25 mm thick, or a fist seen from
    #: the side is thinner than a forearm, about 40 mm there)
    wrist_drop: float = 0.25
    #: slices thinner than this fraction of the forearm are gaps, not measured widths
    min_slice_width: float = 0.3
    #: the cut when no narrowing is seen, hand lengths from the tip
    fallback_cut: float = 1.05
    #: no hand point lies farther than this from the tip, hand lengths
    max_reach: float = 1.4
    #: points farther than this from the arm's axis are left out of the width profile
    max_half_span: float = 0.7
    #: bin width of the width profile
    profile_bin_mm: float = 10.0
    #: a small piece beside the hand (split off by a depth jump) joins it if it is not behind
    #: the hand's farthest point, or, if smaller than ``min_hand_area_mm2`` (a finger), no more
    #: than this behind it (fingers curled away from the camera)
    piece_behind_mm: float = 80.0
    #: a full-resolution pixel belongs to the hand if its depth is within this margin of the
    #: coarse hand pixels around it
    depth_margin_mm: float = 30.0
    #: the fine stage (:mod:`handviz.depth.fine`): a forest checks the hand's full-resolution
    #: pixels and those of a ring this wide around it (no farther in depth from the hand than
    #: fine_gate_mm: the wrist's last cm the coarse cut left out), reading at most fine_budget
    #: of them. A ring pixel joins if its hand share is at least fine_add_share. A hand pixel
    #: leaves only when the coarse forests saw an object or a body touching the hand, and its
    #: hand share is below fine_keep_share: on real palms, flat as a box, the fine forest alone
    #: is not to be trusted. Touching in depth too (a held bottle they split between hand and
    #: object), any hand pixel may leave, below fine_held_share; touching in the image only (a
    #: torso far behind the wrist, a surface far behind a thumb), only those within
    #: fine_wrist_mm of the wrist. If less than fine_min_kept of the hand's pixels are kept, the
    #: coarse hand stands
    fine: bool = True
    fine_ring_mm: float = 35.0
    fine_gate_mm: float = 40.0
    fine_budget: int = 500
    fine_keep_share: float = 0.3
    fine_held_share: float = 0.45
    fine_add_share: float = 0.5
    fine_min_kept: float = 0.3
    fine_wrist_mm: float = 30.0

    def __post_init__(self) -> None:
        if self.coarse_stride is not None and self.coarse_stride < 1:
            raise ValueError(f"coarse_stride must be >= 1, got {self.coarse_stride}")
        if not 0 < self.min_depth_mm < self.max_depth_mm:
            raise ValueError(
                f"need 0 < min_depth_mm < max_depth_mm, got {self.min_depth_mm}, "
                f"{self.max_depth_mm}"
            )
        for name in ("jump_mm", "body_half_width_mm", "hand_length_mm", "depth_margin_mm"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.max_hands < 1:
            raise ValueError(f"max_hands must be at least 1, got {self.max_hands}")
        for name in ("fine_keep_share", "fine_held_share", "fine_add_share", "fine_min_kept"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be between 0 and 1, got {getattr(self, name)}")

    def plane_options(self) -> dict:
        """The plane_* knobs as :func:`handviz.depth.planes.supporting_planes` takes them."""
        names = ("tolerance_mm", "tolerance_mm_per_m2", "min_area_mm2", "min_extent_mm")
        return {name: getattr(self, f"plane_{name}") for name in names}


class HandSegment:
    """The hand cut out of one frame.

    ``points`` (P, 3) world mm of the hand's pixels (row-major), ``mask`` (H, W) bool, ``depth``
    (H, W) float32 with everything but the hand set to 0, ``bbox`` (u0, v0, u1, v1) pixel box of
    the mask with exclusive ends (``depth[v0:v1, u0:u1]`` is the crop, also ``crop_depth``),
    ``info`` what was found: ``tip``, ``wrist`` and ``axis`` (world; the axis points from the
    wrist towards the fingers; ``wrist`` None when nothing was cut), ``cut`` (how the wrist was
    found), ``candidates`` tried, and more. The full-size ``mask`` and ``depth`` are made on first
    use from the crop. ``scene`` is the whole frame's depth (the frame's own array, not a copy),
    or None.
    """

    def __init__(
        self,
        points: np.ndarray,
        crop_depth: np.ndarray,
        bbox: tuple[int, int, int, int],
        shape: tuple[int, int],
        info: dict | None = None,
        scene: np.ndarray | None = None,
    ):
        self.points = points
        self.scene = scene
        self.crop_depth = crop_depth
        self.bbox = bbox
        self.shape = shape
        self.info = info if info is not None else {}

    @property
    def n_points(self) -> int:
        return len(self.points)

    @cached_property
    def depth(self) -> np.ndarray:
        out = np.zeros(self.shape, dtype=np.float32)
        u0, v0, u1, v1 = self.bbox
        out[v0:v1, u0:u1] = self.crop_depth
        return out

    @cached_property
    def mask(self) -> np.ndarray:
        out = np.zeros(self.shape, dtype=bool)
        u0, v0, u1, v1 = self.bbox
        out[v0:v1, u0:u1] = self.crop_depth > 0
        return out

    def __repr__(self) -> str:
        return (
            f"HandSegment({self.n_points} points, bbox={self.bbox}, cut={self.info.get('cut')!r})"
        )


def _jump_split(d: np.ndarray, valid: np.ndarray, jump: float) -> np.ndarray:
    """``valid`` minus the far side of every depth jump between 4-neighbours."""
    cut = np.zeros_like(valid)
    for axis in (0, 1):
        a = d[:-1] if axis == 0 else d[:, :-1]
        b = d[1:] if axis == 0 else d[:, 1:]
        va = valid[:-1] if axis == 0 else valid[:, :-1]
        vb = valid[1:] if axis == 0 else valid[:, 1:]
        jump_here = va & vb & (np.abs(a - b) > jump)
        far_b = jump_here & (b > a)
        far_a = jump_here & ~far_b
        if axis == 0:
            cut[1:] |= far_b
            cut[:-1] |= far_a
        else:
            cut[:, 1:] |= far_b
            cut[:, :-1] |= far_a
    return valid & ~cut


def _coarse_points(d: np.ndarray, vv: np.ndarray, uu: np.ndarray, intr: Intrinsics, s: int):
    """Camera-frame points (n, 3) of coarse pixels (vv, uu) of the coarse depth d."""
    z = d[vv, uu].astype(float)
    pts = np.empty((len(z), 3))
    pts[:, 0] = (uu * s - intr.cx) * z / intr.fx
    pts[:, 1] = (vv * s - intr.cy) * z / intr.fy
    pts[:, 2] = z
    return pts


class _Coarse:
    """The coarse analysis of one frame: surfaces, body, the forest's classes, limbs."""

    def __init__(self, depth: np.ndarray, intr: Intrinsics, p: SegmentationParams):
        s = p.coarse_stride or coarse_stride(intr.width)
        self.s = s
        d = np.ascontiguousarray(depth[::s, ::s], dtype=np.float32)
        self.d = d
        valid = (d > p.min_depth_mm) & (d < p.max_depth_mm)
        surf = _jump_split(d, valid, p.jump_mm)
        on = p.remove_planes  # tables, floors, walls: an arm lying on one has no jump to it
        self.planes = (
            supporting_planes(d, valid, intr, s, **p.plane_options()) if on else valid & False
        )
        surf &= ~self.planes
        self.surfaces, self.n_surfaces = _label(surf)
        lab = self.surfaces
        f = 0.5 * (intr.fx + intr.fy)
        self.mm_per_px = d * np.float32(s / f)  # the coarse pixel pitch at each depth
        self.pitch2 = self.mm_per_px * self.mm_per_px  # the area a coarse pixel sees
        self.body = body = self._body(lab, d, s * 2, f, p)
        limbs = surf & ~body
        # each piece's seen area in mm^2, and its box (first and last row and column)
        pieces = _label_sums(limbs, self.pitch2, boxes=True)
        self.other = other = self._classify(limbs, pieces[0], pieces[2], intr, p)
        self.limb_mask = limbs & ~other
        if other.any():  # the limbs: the pieces less what the forest saw as other things
            pieces = _label_sums(self.limb_mask, self.pitch2, boxes=True)
        self.limbs, self.n_limbs, self.limb_area, self.limb_boxes = pieces
        # where a limb joins a body of the same surface, and where it leaves the image
        same_body = np.zeros_like(surf)
        for sl_a, sl_b in _DIRECT_NEIGHBOURS:
            same_body[sl_a] |= body[sl_b] & (lab[sl_b] == lab[sl_a])
        self.body_contact = self.limb_mask & same_body
        m = p.border_margin_px
        edge = np.ones_like(surf)
        edge[m:-m, m:-m] = False
        self.border_contact = self.limb_mask & edge
        self._pixels: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._ends: dict[int, list] = {}

    def _classify(
        self, limbs: np.ndarray, pieces: np.ndarray, area: np.ndarray, intr: Intrinsics, p
    ) -> np.ndarray:
        """The forest's classes of the limb pixels (``cls``, 0 elsewhere) and its hand and arm
        shares (``pieces``: the limbs labelled, ``area`` each one's seen area); returns the
        pixels of the objects and bodies it saw among the limbs (a held bottle, a bowl, a
        head), which are not limbs.

        Only the limbs that could hold a hand are read, in the window around them, at every
        other pixel (a checkerboard); each pixel then takes the mean of the read ones in its
        3 x 3 neighbourhood, so that single pixels the forest got wrong (noise on a real palm)
        make no holes either."""
        d, s = self.d, self.s
        pitch2 = self.pitch2
        self.cls = np.zeros(d.shape, dtype=np.uint8)
        self.hand_share = np.zeros(d.shape, dtype=np.float32)
        self.arm_share = np.zeros(d.shape, dtype=np.float32)
        self.first_shares = np.zeros(d.shape + (5,), dtype=np.float32)
        self.context_mask = np.zeros(d.shape, dtype=bool)
        asked = limbs & (area >= 0.5 * p.min_hand_area_mm2)[pieces]
        if not asked.any():
            return np.zeros(d.shape, dtype=bool)
        rows, cols = np.nonzero(asked)
        h, w = d.shape
        win = (slice(max(rows.min() - 1, 0), min(rows.max() + 2, h)),
               slice(max(cols.min() - 1, 0), min(cols.max() + 2, w)))  # fmt: skip
        asked, limbs_w = asked[win], limbs[win]
        read = asked.copy()  # the limbs read (the checkerboard's pixels and the others)
        if p.classify_checkerboard:  # the pixels whose row + column is even
            odd = (win[0].start + win[1].start) % 2
            asked[0::2, 1 - odd :: 2] = False
            asked[1::2, odd::2] = False
        rows, cols = np.nonzero(asked)
        raw = np.zeros(asked.shape + (5,), dtype=np.float32)
        fx, fy = intr.fx / s, intr.fy / s
        first = pixel_forest().predict(d, rows + win[0].start, cols + win[1].start, fx, fy)
        raw[rows, cols] = first
        weight = np.maximum(_mean3_of_mask(asked), np.float32(1e-6))[..., None]
        shares = ndi.uniform_filter(raw, size=(3, 3, 1), mode="constant") / weight
        # the second stage: where the first sees some hand, a forest that also reads the first
        # one's shares around the pixel (a held bottle is hand-like in depth, but the fingers
        # lie around it, and the arm on one side only)
        self.first_shares[win] = shares
        self.context_mask[win] = read & (shares[..., HAND] >= p.context_min_hand_share)
        if p.context:
            # (it was trained on all of context_mask; it reads the pixels the first stage is
            # not sure of, which is where it is needed, and half the time)
            second = self.context_mask[win][rows, cols]
            second &= shares[rows, cols, HAND] < p.context_max_hand_share
            if p.context_sparse:  # every other row of the checkerboard
                second &= (rows + win[0].start) % 2 == 0
            r2, c2 = rows[second], cols[second]
            if len(r2):
                raw[r2, c2] = context_forest().predict(
                    d, r2 + win[0].start, c2 + win[1].start, fx, fy, self.first_shares
                )
                # smoothed again only around them
                box = (slice(max(r2.min() - 1, 0), r2.max() + 2),
                       slice(max(c2.min() - 1, 0), c2.max() + 2))  # fmt: skip
                grown = (slice(max(box[0].start - 1, 0), box[0].stop + 1),
                         slice(max(box[1].start - 1, 0), box[1].stop + 1))  # fmt: skip
                again = ndi.uniform_filter(raw[grown], size=(3, 3, 1), mode="constant")
                g0, g1 = grown[0].start, grown[1].start
                inner = (slice(box[0].start - g0, box[0].stop - g0),
                         slice(box[1].start - g1, box[1].stop - g1))  # fmt: skip
                shares[box] = again[inner] / weight[box]
        cls = np.where(limbs_w, shares.argmax(axis=-1), 0).astype(np.uint8)
        # objects and bodies leave the limbs in pieces of some size that the forest is sure
        # of (a few pixels of one inside a palm are noise; a real palm, flat as a box, can
        # look a little like one to it)
        other = (cls == OBJECT) | (cls == BODY)
        pieces, n, area = _label_sums(other, pitch2[win], diagonal=True)
        if n:
            sure = np.maximum(shares[..., OBJECT], shares[..., BODY]).ravel()
            count = np.maximum(np.bincount(pieces.ravel(), minlength=n + 1), 1)
            mean = np.bincount(pieces.ravel(), weights=sure, minlength=n + 1) / count
            big = (area >= p.min_other_area_mm2) & (mean >= p.min_other_share)
            big[0] = False
            noise = other & ~big[pieces]
            other = big[pieces]
            # ... the rest take their next likeliest class: background, hand or arm
            cls[noise] = shares[noise][:, : OBJECT - 1].argmax(axis=-1)
        self.cls[win] = cls
        self.hand_share[win] = shares[..., HAND]
        self.arm_share[win] = shares[..., ARM]
        out = np.zeros(d.shape, dtype=bool)
        out[win] = other
        return out

    @staticmethod
    def _body(lab: np.ndarray, d: np.ndarray, s2: int, f: float, p) -> np.ndarray:
        """Body pixels: thicker than ``body_half_width_mm``, and what lies within that
        distance of it in the same surface (an opening). Worked out on every second pixel (the
        scale of a body is tens of mm), then brought back to the grid."""
        h, w = lab.shape
        lab2 = lab[::2, ::2]
        # interior: all 4-neighbours in the same surface; its distance transform is the
        # distance to the surface's edge (the image border does not count as an edge)
        inner = lab2 > 0
        inner[1:] &= lab2[1:] == lab2[:-1]
        inner[:-1] &= lab2[:-1] == lab2[1:]
        inner[:, 1:] &= lab2[:, 1:] == lab2[:, :-1]
        inner[:, :-1] &= lab2[:, :-1] == lab2[:, 1:]
        pitch = d[::2, ::2] * np.float32(s2 / f)
        # chessboard distances: cheap, and within a factor sqrt(2) below Euclidean
        steps = ndi.distance_transform_cdt(inner, metric="chessboard")
        if steps[0, 0] < 0:  # no edge anywhere: one surface fills the image
            core = inner
        else:
            core = steps * pitch > p.body_half_width_mm
        if not core.any():
            return np.zeros((h, w), dtype=bool)
        # grow the core back by the same half-width, within its own surface: one square window
        # for all (sized at the nearest core depth, so nothing of a body is left as fringe;
        # farther bodies grow more, but only into themselves)
        core_z = d[::2, ::2][core]
        k = len(core_z) // 20
        near_z = float(np.partition(core_z, k)[k])
        size = 2 * int(np.ceil(p.body_half_width_mm / (near_z * s2 / f))) + 3
        core_lab = np.where(core, lab2, 0)
        top = ndi.maximum_filter(core_lab, size=size, mode="constant")
        core_lab[~core] = np.iinfo(core_lab.dtype).max
        bottom = ndi.minimum_filter(core_lab, size=size, mode="constant")
        # each half-grid cell stands for its 2 x 2 pixels (compared block by block)
        h2, w2 = top.shape
        blocks = lab
        if (2 * h2, 2 * w2) != (h, w):
            blocks = np.zeros((2 * h2, 2 * w2), dtype=lab.dtype)
            blocks[:h, :w] = lab
        blocks = blocks.reshape(h2, 2, w2, 2)
        top, bottom = top[:, None, :, None], bottom[:, None, :, None]
        body = (blocks > 0) & ((top == blocks) | (bottom == blocks))
        return body.reshape(2 * h2, 2 * w2)[:h, :w]

    @cached_property
    def other_pieces(self) -> np.ndarray:
        """The objects and bodies the forest took out of the limbs, labelled piece by piece."""
        return _label(self.other, diagonal=True)[0]

    @cached_property
    def other_slices(self) -> list:
        return ndi.find_objects(self.other_pieces)

    def pixels(self, limb: int) -> tuple[np.ndarray, np.ndarray]:
        """A limb's coarse pixels (rows, cols), row-major (found once; do not change them)."""
        if limb not in self._pixels:
            r0, r1, c0, c1 = self.limb_boxes[limb]
            vv, uu = np.nonzero(self.limbs[r0 : r1 + 1, c0 : c1 + 1] == limb)
            self._pixels[limb] = (vv + r0, uu + c0)
        return self._pixels[limb]

    def limb_end(self, limb: int, intr: Intrinsics, reverse: bool = False):
        """A limb's pixels, points, whether it touches a body or the image edge, and its hand
        end (the index of the point farthest from its elbow side: where it touches, or else its
        end farthest from the camera); ``reverse``: its elbow end (the point farthest from the
        hand end). Worked out once for both tries of a limb."""
        if limb not in self._ends:
            vv, uu = self.pixels(limb)
            pts = _coarse_points(self.d, vv, uu, intr, self.s)
            anchor = self.body_contact[vv, uu] | self.border_contact[vv, uu]
            if anchor.any():
                a_ref = pts[anchor].mean(axis=0)
            else:
                # a free limb (a forearm ending mid-image, or a lone hand): arms mostly reach
                # towards the camera, so the far end is the elbow side
                a_ref = pts[np.argmax(pts[:, 2])]
            tip_k = int(np.argmax(_norms(pts - a_ref)))
            self._ends[limb] = [vv, uu, pts, bool(anchor.any()), tip_k, None]
        end = self._ends[limb]
        if reverse and end[5] is None:
            end[5] = int(np.argmax(_norms(end[2] - end[2][end[4]])))
        return (*end[:4], end[5] if reverse else end[4])

    def _values(self, limb: int) -> np.ndarray:
        return self.d[self.pixels(limb)]

    def distance(self, limb: int, point: np.ndarray, intr: Intrinsics) -> float:
        """How far (mm) a limb's nearest pixel is from a camera-frame point."""
        vv, uu = self.pixels(limb)
        pts = _coarse_points(self.d, vv, uu, intr, self.s)
        return float(_norms(pts - point).min())

    def nearest(self, limb: int) -> float:
        """The nearest depth of a limb."""
        return float(self._values(limb).min())

    def candidates(self, p: SegmentationParams) -> list[int]:
        """Limbs of hand size, nearest (mean depth) first."""
        ids = np.flatnonzero(self.limb_area >= p.min_hand_area_mm2)
        ids = ids[ids > 0]
        depth = [float(self._values(int(k)).mean()) for k in ids]
        self.limb_depth = dict(zip(ids.tolist(), depth, strict=True))
        return [int(ids[i]) for i in np.argsort(depth)]


def _dot(points: np.ndarray, v: np.ndarray) -> np.ndarray:
    """points (n, 3) . v (3,), without BLAS (whose threads stall on a busy machine)."""
    return points[:, 0] * v[0] + points[:, 1] * v[1] + points[:, 2] * v[2]


def _norms(points: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(points, axis=1)`` of real (n, 3) points: the same sums, without its
    copy and checks."""
    return np.sqrt(np.add.reduce(points * points, axis=1))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors (the same products and differences) without its overhead."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _principal_axis(pts: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit principal direction of points (n, 3) and its elongation (sqrt of eigenvalue ratio)."""
    c = pts - pts.mean(axis=0)
    w, v = np.linalg.eigh(np.einsum("ni,nj->ij", c, c))
    return v[:, 2], float(np.sqrt(w[2] / max(w[1], 1e-9)))


_RANK = {"narrowing": 2, "labels": 2, "fallback": 1, "none": 0}


def _measure(coarse: _Coarse, vv: np.ndarray, uu: np.ndarray, pts: np.ndarray, how: str, p):
    """A hand part's seen area (mm^2), contact with a body or the image edge (mm), mean depth
    (mm), the forest's mean hand share over it, and its score (see
    ``SegmentationParams.rank_bonus_mm``)."""
    pitch = coarse.mm_per_px[vv, uu].astype(float)
    touching = coarse.body_contact[vv, uu] | coarse.border_contact[vv, uu]
    area, contact = float((pitch**2).sum()), float(pitch[touching].sum())
    depth = float(pts[:, 2].mean()) if len(pts) else np.inf
    hand = float(coarse.hand_share[vv, uu].mean()) if len(vv) else 0.0
    arm = float(coarse.arm_share[vv, uu].mean()) if len(vv) else 0.0
    score = (
        p.rank_bonus_mm * _RANK[how.split()[0]]
        - depth
        - p.contact_penalty * contact
        + p.label_weight_mm * (hand - arm)
    )
    return area, contact, depth, hand, score


def _find_hand(
    coarse: _Coarse, limb: int, intr: Intrinsics, p: SegmentationParams, reverse: bool = False
):
    """The hand part of one limb: its coarse pixels and the cut geometry (or None), and info.

    The elbow side is where the limb touches a body or leaves the image, or else its end
    farthest from the camera; ``reverse`` takes the other end instead (fingers that reach the
    image edge, an elbow nearer to the camera than the hand)."""
    vv, uu, pts, attached, tip_k = coarse.limb_end(limb, intr, reverse)
    hl = p.hand_length_mm
    tip = pts[tip_k]
    # from here on only what is connected to the tip within reach of the forearm window: an
    # arm bent back on itself (the upper arm beside the forearm) stays out
    ball = _norms(pts - tip) <= p.forearm_window[1] * p.hand_length_mm
    v_lo, u_lo = vv.min(), uu.min()
    img = np.zeros((vv.max() - v_lo + 1, uu.max() - u_lo + 1), dtype=bool)
    img[vv[ball] - v_lo, uu[ball] - u_lo] = True
    pieces, _ = _label(img, diagonal=True)
    piece = pieces[vv - v_lo, uu - u_lo]
    same = piece == piece[tip_k]
    vv, uu, pts = vv[same], uu[same], pts[same]
    rel = pts - tip
    dist_tip = _norms(rel)
    near = dist_tip <= p.max_reach * hl
    forearm = (dist_tip >= p.forearm_window[0] * hl) & (dist_tip <= p.forearm_window[1] * hl)
    info: dict = {"attached": attached, "forearm_points": int(forearm.sum())}
    if forearm.sum() >= p.min_forearm_points:
        centre = pts[forearm].mean(axis=0)
        axis, elong = _principal_axis(pts[forearm])
        to_tip = (tip - centre) / np.linalg.norm(tip - centre)
        if axis @ to_tip < 0:
            axis = -axis
        # a blob (a forearm cut short by the image edge), or a long part that does not point
        # at the tip (not the forearm): use the direction from it to the tip instead
        if elong < p.min_forearm_elongation or axis @ to_tip < 0.8:
            axis = to_tip
        # the tip is now the most distal point along the arm (not, say, a thumb held out)
        along = _dot(rel, axis)
        tip = pts[np.flatnonzero(near)[np.argmax(along[near])]]
        rel = pts - tip
        along = _dot(rel, axis)  # <= 0 towards the forearm
        across = rel - along[:, None] * axis
        prof = near & (_norms(across) <= p.max_half_span * hl)
        # sideways across the arm as the camera sees it: perpendicular to axis and view ray
        side_dir = _cross(axis, tip / np.linalg.norm(tip))
        side_dir /= max(np.linalg.norm(side_dir), 1e-9)
        cut_at, how, palm_w, widens = _wrist_from_profile(
            along[prof], _dot(across[prof], side_dir), p
        )
        # where the forest's pixels turn from arm to hand, if it sees that clearly: a cut
        # there when the width profile's is elsewhere (a thumb's gap taken for the wrist)
        turn = _label_turn(coarse, vv[near], uu[near], along[near], p)
        overrule = p.labels_overrule_mm if widens else p.labels_overrule_weak_mm
        if turn is not None and turn < cut_at:
            overrule = p.labels_overrule_elbow_mm
        info.update(profile_cut_mm=round(float(cut_at)), label_turn_mm=turn and round(turn))
        edge_on = palm_w < p.min_palm_width_mm
        # a palm seen edge-on looks like a forearm to the forest: when the profile saw it (a
        # slice thinner than the forearm), a turn on its tip side is the forest's mistake
        mistaken = edge_on and not widens and turn is not None and turn > cut_at
        if turn is not None and abs(turn - cut_at) > overrule and not mistaken:
            cut_at, how = turn, f"labels (arm to hand; the profile said {how})"
        info.update(axis_elongation=round(elong, 2), palm_width_mm=round(palm_w, 1))
        if edge_on:
            how = "none (too narrow for a palm)"
    else:
        # no forearm in view: keep the whole limb near the tip, no cut
        axis = tip - pts[near].mean(axis=0)
        n = np.linalg.norm(axis)
        axis = axis / n if n > 1e-6 else np.array([0.0, -1.0, 0.0])
        along = _dot(rel, axis)
        cut_at, how = -np.inf, "none (no forearm in view)"
        # a stub of forearm that leaves the image: cut where the forest sees it turn to hand
        turn = _label_turn(coarse, vv[near], uu[near], along[near], p)
        info.update(label_turn_mm=turn and round(turn))
        if turn is not None:
            cut_at, how = turn, "labels (arm to hand; no forearm in view)"
    keep = near & (along >= cut_at)
    if how.startswith(("fallback", "none")):  # no wrist seen: the forest's arm may say where
        keep = _without_sure_arm(coarse, vv, uu, along, keep, p)
    hand_area, contact, depth, hand, score = _measure(coarse, vv[keep], uu[keep], pts[keep], how, p)
    info.update(
        cut=how,
        hand_area_mm2=round(hand_area),
        contact_mm=round(contact),
        hand_depth_mm=depth,
        hand_share=round(hand, 3),
    )
    info["reversed"] = reverse
    info["limb"] = limb
    found = (vv[keep], uu[keep], pts[keep], tip, axis, cut_at)
    if not p.min_hand_area_mm2 <= hand_area <= p.max_hand_area_mm2:
        # kept for _with_small_pieces: a part of a hand split by a depth jump
        return found, {**info, "rejected": "hand area out of range"}
    if hand < p.min_hand_share:
        return found, {**info, "rejected": "the forest sees too little hand in it"}
    info["score"] = score
    return found, info


def _without_sure_arm(coarse: _Coarse, vv, uu, along: np.ndarray, keep: np.ndarray, p):
    """``keep`` less the pixels of its elbow half the forest is sure are arm (a forearm seen
    end-on, foreshortened, whose width profile shows no wrist), and what that cuts off from
    the tip; unchanged if less than a hand's area would be left."""
    if not keep.any():
        return keep
    lead = coarse.arm_share[vv, uu] - coarse.hand_share[vv, uu]
    arm = keep & (along < 0.5 * along[keep].min()) & (lead > p.sure_arm_lead)
    if not arm.any():
        return keep
    rest = keep & ~arm
    v_lo, u_lo = vv.min(), uu.min()
    img = np.zeros((vv.max() - v_lo + 1, uu.max() - u_lo + 1), dtype=bool)
    img[vv[rest] - v_lo, uu[rest] - u_lo] = True
    pieces, _ = _label(img, diagonal=True)
    piece = pieces[vv - v_lo, uu - u_lo]
    tip_side = np.unique(piece[rest & (along >= 0.5 * along[keep].min())])
    rest &= np.isin(piece, tip_side[tip_side > 0])
    # what is left must still be a hand (an arm's stub is no hand, whatever is trimmed off)
    pitch = coarse.mm_per_px[vv[rest], uu[rest]].astype(float)
    return rest if (pitch**2).sum() >= p.min_hand_area_mm2 else keep


def _holes(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The pixels ``mask`` encloses (``binary_fill_holes(mask) & ~mask``), row-major, and the
    number of the hole each is in (1..n, some unused): the 4-connected pieces of the rest that
    do not reach the array's edge, found by one labelling (no fill from the edge)."""
    gaps, n = _label(~mask)
    outside = np.zeros(n + 1, dtype=bool)
    for edge in (gaps[0], gaps[-1], gaps[:, 0], gaps[:, -1]):
        outside[edge] = True
    outside[0] = True  # the mask itself
    hv, hu = np.nonzero(~outside[gaps])
    return hv, hu, gaps[hv, hu], n


def _filled(coarse: _Coarse, found, intr: Intrinsics, p):
    """The hand with its small holes filled: pixels enclosed by it that the forest called an
    object or a body by mistake (noise on a palm), smaller than ``max_hole_mm2``."""
    vv, uu, pts, tip, axis, cut_at = found
    v0, u0 = int(vv.min()), int(uu.min())
    mask = np.zeros((int(vv.max()) - v0 + 1, int(uu.max()) - u0 + 1), dtype=bool)
    mask[vv - v0, uu - u0] = True
    hv, hu, hole, n = _holes(mask)
    if len(hv) == 0:
        return found
    depth = coarse.d[hv + v0, hu + u0]
    pitch = coarse.mm_per_px[hv + v0, hu + u0].astype(float)
    area = np.bincount(hole, weights=pitch**2, minlength=n + 1)
    keep = (area[hole] <= p.max_hole_mm2) & (depth > p.min_depth_mm)
    if not keep.any():
        return found
    hv, hu = hv[keep] + v0, hu[keep] + u0
    hp = _coarse_points(coarse.d, hv, hu, intr, coarse.s)
    return (np.r_[vv, hv], np.r_[uu, hu], np.concatenate([pts, hp]), tip, axis, cut_at)


def _label_turn(coarse: _Coarse, vv, uu, along: np.ndarray, p) -> float | None:
    """Where along the arm's axis (0 at the tip, negative towards the elbow) the forest's
    pixels turn from arm to hand, if they do so clearly, inside the wrist window.

    The turn is the step that fits the bins' lead (hand minus arm share) best: the end of the
    run from the tip whose leads sum highest. It counts if the mean lead over the
    ``label_turn_mm`` on its tip side exceeds that on its elbow side by ``label_turn_step``
    (the forest is often unsure of the forearm's last few cm, so no one bin is asked to be
    sure)."""
    b = p.profile_bin_mm
    k = np.maximum((-along / b).astype(int), 0)
    n = int(k.max()) + 1
    count = np.bincount(k, minlength=n)
    hand = np.bincount(k, weights=coarse.hand_share[vv, uu], minlength=n)
    arm = np.bincount(k, weights=coarse.arm_share[vv, uu], minlength=n)
    lead = (hand - arm) / np.maximum(count, 1)  # > 0 hand, < 0 arm; bin 0 at the tip
    span = max(int(p.label_turn_mm / b), 1)
    lo = max(int(p.wrist_window[0] * p.hand_length_mm / b), span)
    hi = min(int(np.ceil(p.wrist_window[1] * p.hand_length_mm / b)), n - span)
    if hi <= lo:
        return None
    i = lo - 1 + int(np.argmax(np.cumsum(lead)[lo - 1 : hi]))  # the hand side's last bin
    step = lead[i - span + 1 : i + 1].mean() - lead[i + 1 : i + 1 + span].mean()
    if step < p.label_turn_step or lead[i] <= 0 or lead[i + 1] >= 0:
        return None
    # where the lead crosses zero, between the two bins' centres
    return -((i + 0.5 + lead[i] / (lead[i] - lead[i + 1])) * b)


def _grown(mask: np.ndarray) -> np.ndarray:
    """``mask`` grown by 2 pixels in every direction (a 5 x 5 square), nothing beyond the array:
    ``ndi.binary_dilation(mask, np.ones((5, 5)))`` in a quarter of its time (rows, then
    columns, of shifted copies)."""
    h, w = mask.shape
    padded = np.zeros((h + 4, w + 4), dtype=bool)
    padded[2:-2, 2:-2] = mask
    rows = padded[:-4] | padded[1:-3] | padded[2:-2] | padded[3:-1] | padded[4:]
    return rows[:, :-4] | rows[:, 1:-3] | rows[:, 2:-2] | rows[:, 3:-1] | rows[:, 4:]


def _with_small_pieces(
    coarse: _Coarse,
    found,
    intr: Intrinsics,
    p: SegmentationParams,
    cut_parts: dict | None = None,
):
    """The hand plus the other limbs' pixels beside it, not far behind it and within its
    reach: fingers curled towards or away from the camera are split off the hand by a depth
    jump, but belong to it.

    ``cut_parts``: limb -> (rows, cols) of the hand side of a limb that was cut at its own
    wrist (an arm whose hand part alone was too small): only that part is added, not its
    forearm.
    """
    cut_parts = cut_parts or {}
    vv, uu, pts, tip, axis, cut_at = found
    m = 3
    v0, u0 = max(int(vv.min()) - m, 0), max(int(uu.min()) - m, 0)
    v1, u1 = int(vv.max()) + m + 1, int(uu.max()) + m + 1
    hand = np.zeros(coarse.limbs[v0:v1, u0:u1].shape, dtype=bool)
    hand[vv - v0, uu - u0] = True
    near = _grown(hand)
    beyond = np.zeros(0, dtype=int)
    other = coarse.other[v0:v1, u0:u1]
    if (near & other).any():
        # a held object the forest took out of the limbs: the fingers on its far side are
        # beside it, not beside the palm; pieces of a finger's size touching it join too
        held = np.unique(coarse.other_pieces[v0:v1, u0:u1][near & other])
        held = held[held > 0]
        boxes = [coarse.other_slices[k - 1] for k in held]
        h, w = coarse.limbs.shape
        b = (slice(max(min([v0] + [r.start for r, _ in boxes]) - m, 0),
                   min(max([v1] + [r.stop for r, _ in boxes]) + m, h)),
             slice(max(min([u0] + [c.start for _, c in boxes]) - m, 0),
                   min(max([u1] + [c.stop for _, c in boxes]) + m, w)))  # fmt: skip
        hand_b = np.zeros(coarse.limbs[b].shape, dtype=bool)
        hand_b[vv - b[0].start, uu - b[1].start] = True
        by_object = _grown(np.isin(coarse.other_pieces[b], held))
        limbs_b = coarse.limbs[b]
        beyond = np.unique(limbs_b[by_object & ~_grown(hand_b)])
        beyond = beyond[beyond > 0]
        beyond = beyond[coarse.limb_area[beyond] < p.min_hand_area_mm2]
    around = near & ~hand
    limbs = coarse.limbs[v0:v1, u0:u1]
    touching = np.union1d(np.unique(limbs[around & (limbs > 0)]), beyond)
    small = touching[coarse.limb_area[touching] < p.max_hand_area_mm2]
    if len(small) == 0:
        return found
    pieces = []
    for k in small:
        if int(k) in cut_parts:
            pieces.append(cut_parts[int(k)])
            continue
        pieces.append(coarse.pixels(int(k)))
    ov = np.concatenate([a for a, _ in pieces])
    ou = np.concatenate([b for _, b in pieces])
    # a piece behind the hand must be of a finger's size, not a surface the hand is in front of
    finger_sized = np.concatenate(
        [
            np.full(len(a), coarse.limb_area[k] < p.min_hand_area_mm2)
            for k, (a, _) in zip(small, pieces, strict=True)
        ]
    )
    opts = _coarse_points(coarse.d, ov, ou, intr, coarse.s)
    rel = opts - tip
    z_far = pts[:, 2].max()
    ok = (
        ((opts[:, 2] <= z_far) | (finger_sized & (opts[:, 2] <= z_far + p.piece_behind_mm)))
        & (_dot(rel, axis) >= cut_at)
        & (_norms(rel) <= p.max_reach * p.hand_length_mm)
        # nor what the forest is sure is arm (a forearm split from the hand by a depth jump)
        & (coarse.arm_share[ov, ou] - coarse.hand_share[ov, ou] <= p.sure_arm_lead)
    )
    if not ok.any():
        return found
    return (
        np.concatenate([vv, ov[ok]]),
        np.concatenate([uu, ou[ok]]),
        np.concatenate([pts, opts[ok]]),
        tip,
        axis,
        cut_at,
    )


def _joined_with_pieces(coarse: _Coarse, found, info: dict, intr: Intrinsics, p):
    """An arm's hand part too small alone, joined with the small limbs beside it (a hand split
    from its arm's stub by depth jumps: fingers curled towards the camera, a palm seen
    edge-on); the info says ``joined`` and has a score if the whole is of hand size."""
    joined = _with_small_pieces(coarse, found, intr, p)
    if joined is found:
        return found, info
    vv, uu, pts = joined[:3]
    area, contact, depth, hand, score = _measure(coarse, vv, uu, pts, info["cut"], p)
    info = {k: v for k, v in info.items() if k != "rejected"}
    info.update(
        joined=True,
        hand_area_mm2=round(area),
        contact_mm=round(contact),
        hand_depth_mm=depth,
        hand_share=round(hand, 3),
    )
    if not p.min_hand_area_mm2 <= area <= p.max_hand_area_mm2:
        return joined, {**info, "rejected": "hand area out of range"}
    if hand < p.min_hand_share:
        return joined, {**info, "rejected": "the forest sees too little hand in it"}
    return joined, {**info, "score": score}


def _median3(x: np.ndarray) -> np.ndarray:
    """``ndi.median_filter(x, size=3, mode="nearest")`` of a 1-D array without NaN, in a
    tenth of its time (the median of three is the largest of the smaller two)."""
    padded = np.concatenate([x[:1], x, x[-1:]])
    a, b, c = padded[:-2], x, padded[2:]
    return np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), c))


def _median(x: np.ndarray) -> float:
    """``np.median`` of a short 1-D array without NaN, in a tenth of its time."""
    x = np.sort(x)
    m = len(x) // 2
    return float(x[m] if len(x) % 2 else (x[m - 1] + x[m]) / 2)


def _wrist_from_profile(along: np.ndarray, side: np.ndarray, p: SegmentationParams):
    """Where the arm widens from forearm to palm, scanning from the forearm towards the tip.

    ``along`` is each point's position on the axis (0 at the tip, negative towards the
    forearm), ``side`` its sideways offset. The width of a slice is the sideways extent of its
    points, which foreshortening (an arm pointing into the scene) does not shrink. Returns the
    cut, how it was found, the palm's width, and whether the arm widens there (a sure wrist).
    """
    hl, b = p.hand_length_mm, p.profile_bin_mm
    n_bins = int(np.ceil(p.wrist_window[1] * hl / b)) + 1
    k = np.minimum((-along / b).astype(int), n_bins - 1)
    k = np.maximum(k, 0)
    hi_side = np.full(n_bins, -np.inf)
    lo_side = np.full(n_bins, np.inf)
    np.maximum.at(hi_side, k, side)
    np.minimum.at(lo_side, k, side)
    width = _median3(np.where(np.isfinite(hi_side), hi_side - lo_side, 0.0))
    centres = -(np.arange(n_bins) + 0.5) * b  # bin i covers along in (-(i+1) b, -i b]
    lo, hi = -p.wrist_window[1] * hl, -p.wrist_window[0] * hl
    window = np.flatnonzero((centres >= lo) & (centres <= hi))  # tip side first
    in_far = (centres[window] <= lo + p.forearm_fraction * (hi - lo)) & (width[window] > 0)
    far = window[in_far]
    palm_w = float(width[: window[-1] + 1].max())
    if len(far) < 2:
        return lo, "none (nothing of the arm beyond the wrist window)", palm_w, False
    forearm_w = _median(width[far])
    # a slice unlike the forearm: wider (the palm, seen from the front), or thinner (the palm
    # edge-on, a fist from the side)
    # slices far thinner than the forearm hold too few points to measure (a surface seen at a
    # grazing angle): they are neither
    measured = width >= p.min_slice_width * forearm_w
    unlike = measured & (
        (width > (1.0 + p.wrist_rise) * forearm_w) | (width < (1.0 - p.wrist_drop) * forearm_w)
    )
    # the forearm: the run of slices like it in the window that covers most of the far part
    # (where its width was measured), else the longest (beyond it the arm may run into something
    # wider, a torso or the image edge); the palm: the first two slices in a row unlike it on
    # its tip side
    like = measured[window] & ~unlike[window]
    best, best_len, best_start, run, run_far = (0, 0), 0, None, 0, 0
    for j, is_like in enumerate(like):
        run, run_far = (run + 1, run_far + int(in_far[j])) if is_like else (0, 0)
        if (run_far, run) > best:
            best, best_len, best_start = (run_far, run), run, j - run + 1
    if best_len >= 2:
        for i in range(int(window[best_start]) - 1, -1, -1):
            if unlike[i] and (i == 0 or unlike[i - 1]):
                how = f"narrowing ({forearm_w:.0f} after {width[i]:.0f} mm)"
                return -((i + 1) * b), how, palm_w, bool(width[i] > forearm_w)
    return -p.fallback_cut * hl, "fallback (no narrowing seen)", palm_w, False


def segment_hands(
    frame: DepthFrame,
    params: SegmentationParams | None = None,
    near: tuple[float, float] | None = None,
    best_only: bool = False,
) -> list[HandSegment]:
    """Every hand found in a full depth frame, each cut at its wrist, best first (one a limb).

    ``near`` (u, v): a pixel the user says the hand is at; the hand there comes first (the try
    of its limb whose hand part holds the point, or is nearest to it). Raises
    :class:`SegmentationError` when no hand is found (saying what was seen), or when ``near`` is
    outside the image, on no surface, or on nothing of a hand's size.
    """
    p = params or SegmentationParams()
    intr = frame.intrinsics
    point = None if near is None else _near(frame, near, p)
    coarse = _Coarse(frame.depth, intr, p)
    candidates = coarse.candidates(p)
    if point is None:
        candidates = candidates[: p.max_candidates]
    else:  # the limb at the point first; none there: the limbs nearest to it
        candidates.sort(key=lambda k: coarse.distance(k, point, intr))
        candidates = candidates[:1]
    tried, tries, cut_parts = [], [], {}
    # no try of a limb can score more than its nearest point with the best rank and all hand
    bound = 2 * p.rank_bonus_mm + p.label_weight_mm
    for limb in candidates:
        best_so_far = max((t[0] for t in tries), default=-np.inf)
        if best_only and point is None and bound - coarse.nearest(limb) <= best_so_far:
            continue
        for reverse in (False, True):
            found, info = _find_hand(coarse, limb, intr, p, reverse)
            if "rejected" in info and np.isfinite(found[5]) and info["hand_area_mm2"] > 0:
                if info["hand_area_mm2"] < p.min_hand_area_mm2:
                    found, info = _joined_with_pieces(coarse, found, info, intr, p)
                if "rejected" in info:
                    cut_parts[limb] = found[:2]  # an arm whose hand part alone is too small
            tried.append({"limb_depth_mm": round(coarse.limb_depth[limb]), **info})
            if point is not None and len(found[2]):
                # pointed at: the try whose hand part holds the point wins, whatever its score
                gap = float(_norms(found[2] - point).min())
                info = {k: v for k, v in info.items() if k != "rejected"}
                info["score"] = -gap
            if "rejected" not in info:
                tries.append((info["score"], found, info))
                if (
                    point is None
                    and info["cut"].startswith(("narrowing", "labels"))
                    and info["hand_share"] >= p.sure_hand_share
                ):
                    break  # cut at a wrist, the hand's end sure: the other way round rarely is
    best: dict[int, tuple] = {}
    for score, found, info in tries:  # the best try of each limb
        if info["limb"] not in best or score > best[info["limb"]][0]:
            best[info["limb"]] = (score, found, info)
    ranked = sorted(best.values(), key=lambda t: -t[0])[: 1 if best_only else p.max_hands]
    hands = []
    for _, found, info in ranked:
        found = _filled(coarse, _with_small_pieces(coarse, found, intr, p, cut_parts), intr, p)
        try:
            hand = _refine(frame, coarse, found, p, {**info, "candidates": tried})
        except SegmentationError:
            continue
        if p.fine:
            hand = _checked(frame, coarse, hand, _contact(coarse, found, p), p)
        hands.append(hand)
    if not hands:
        raise SegmentationError(_nothing_seen(frame, coarse, tried, p, near))
    return hands


def segment_hand(
    frame: DepthFrame,
    params: SegmentationParams | None = None,
    near: tuple[float, float] | None = None,
) -> HandSegment:
    """The best hand in a full depth frame (or the one at ``near`` = (u, v)), cut at the wrist.

    Raises :class:`SegmentationError` when there is none; the message says what was seen.
    """
    return segment_hands(frame, params, near, best_only=True)[0]


def _near(frame: DepthFrame, near: tuple[float, float], p: SegmentationParams) -> np.ndarray:
    """The camera-frame point at pixel ``near`` (u, v), or a SegmentationError saying why not."""
    u, v = (int(round(float(c))) for c in near)
    h, w = frame.depth.shape
    if not (0 <= u < w and 0 <= v < h):
        raise SegmentationError(f"the point ({u}, {v}) is outside the {w}x{h} image")
    window = frame.depth[max(v - 2, 0) : v + 3, max(u - 2, 0) : u + 3]
    ok = window[(window > p.min_depth_mm) & (window < p.max_depth_mm)]
    if ok.size == 0:
        raise SegmentationError(
            f"the point ({u}, {v}) is on no surface: the sensor has no reading there (between "
            f"{p.min_depth_mm:g} and {p.max_depth_mm:g} mm); point at the hand itself"
        )
    z = float(np.median(ok))
    intr = frame.intrinsics
    return np.array([(u - intr.cx) * z / intr.fx, (v - intr.cy) * z / intr.fy, z])


def _nothing_seen(frame, coarse: _Coarse, tried: list, p, near) -> str:
    """What the frame showed, for the error of a frame without a hand."""
    where = f"frame {frame.index}" + ("" if near is None else f" near the point {tuple(near)}")
    valid = (coarse.d > p.min_depth_mm) & (coarse.d < p.max_depth_mm)
    if not valid.any():
        return (
            f"no hand found in {where}: no depth reading between {p.min_depth_mm:g} and "
            f"{p.max_depth_mm:g} mm"
        )
    n = int(valid.sum())
    shares = {
        "large planes (tables, floors, walls)": coarse.planes.sum() / n,
        "bodies, walls and tables (thicker than a hand)": coarse.body.sum() / n,
        "arms": (coarse.cls == ARM).sum() / n,
        "objects": (coarse.cls == OBJECT).sum() / n,
        "hand-like": (coarse.cls == HAND).sum() / n,
    }
    seen = ", ".join(f"{name} {100 * v:.0f} %" for name, v in shares.items())
    reasons = sorted({t.get("rejected", "") for t in tried} - {""})
    return (
        f"no hand found in {where}: of the pixels between {p.min_depth_mm:g} and "
        f"{p.max_depth_mm:g} mm, {seen}; {len(coarse.candidates(p))} limb(s) of a hand's size"
        + (f", rejected: {'; '.join(reasons)}" if reasons else "")
    )


def _contact(coarse: _Coarse, found, p: SegmentationParams) -> tuple[bool, bool]:
    """Whether the forests saw an object or a body touching the coarse hand in the image (a
    held bottle whose cells they split between hand and object, a torso behind the wrist), and
    whether one touches it in depth too (within ``fine_gate_mm`` of the hand's cells beside it;
    not a surface far behind a finger)."""
    vv, uu = found[:2]
    h, w = coarse.d.shape
    win = (slice(max(int(vv.min()) - 2, 0), min(int(vv.max()) + 3, h)),
           slice(max(int(uu.min()) - 2, 0), min(int(uu.max()) + 3, w)))  # fmt: skip
    hand = np.zeros(coarse.d[win].shape, dtype=bool)
    hand[vv - win[0].start, uu - win[1].start] = True
    contact = _grown(hand) & coarse.other[win]
    if not contact.any():
        return False, False
    d = coarse.d[win]
    lo, hi = depth_band(d, hand, 3, p.fine_gate_mm)
    return True, bool(((d >= lo) & (d <= hi))[contact].any())


def _checked(
    frame: DepthFrame, coarse: _Coarse, hand: HandSegment, contact: tuple[bool, bool], p
) -> HandSegment:
    """The hand after the fine stage (:mod:`handviz.depth.fine`), or as it was when the fine
    forest keeps too little of it (it is not the forest's to reject a hand). Its pixels leave
    only where something touches it (``contact``, see :func:`_contact` and
    ``fine_keep_share``): anywhere if it touches in depth too, else only within
    ``fine_wrist_mm`` of the wrist (the forest's doubts about a real thumb beside a surface far
    behind it are not to be trusted, its wrist before a torso are)."""
    intr = frame.intrinsics
    u0, v0 = hand.bbox[:2]
    touches, holds = contact
    win, keep, _ = fine_mask(frame.depth, intr.fx, intr.fy, hand.crop_depth > 0, (v0, u0),
                             coarse, p.fine_ring_mm, p.fine_gate_mm, p.fine_budget,
                             (p.fine_held_share if holds else p.fine_keep_share) if touches
                             else 0.0, p.fine_add_share)  # fmt: skip
    kept = int(np.count_nonzero(keep))
    if kept < p.fine_min_kept * hand.n_points:
        hand.info["fine"] = f"the coarse hand ({kept} of its {hand.n_points} pixels kept)"
        return hand
    if touches and not holds:
        cv, cu = np.nonzero(hand.crop_depth > 0)  # row-major, like hand.points
        far = np.ones(len(cv), dtype=bool)
        if hand.info.get("wrist") is not None:
            far = (hand.points - hand.info["wrist"]) @ hand.info["axis"] >= p.fine_wrist_mm
        keep[cv[far] + v0 - win[0].start, cu[far] + u0 - win[1].start] = True
    rows, cols = np.nonzero(keep)  # row-major, like the image
    rows, cols = rows + win[0].start, cols + win[1].start
    z = frame.depth[rows, cols]
    r_lo, r_hi, c_lo, c_hi = int(rows[0]), int(rows[-1]) + 1, int(cols.min()), int(cols.max()) + 1
    crop = np.zeros((r_hi - r_lo, c_hi - c_lo), dtype=np.float32)
    crop[rows - r_lo, cols - c_lo] = z
    info = {**hand.info, "n_points": len(rows), "fine": f"{len(rows)} pixels (the coarse hand "
            f"{hand.n_points})"}  # fmt: skip
    points = pixels_to_world(cols, rows, z, intr)
    if info.get("wrist") is not None:  # the ring may reach past the cut: the wrist moves there
        below = float(((points - info["wrist"]) @ info["axis"]).min())
        if below < 0:
            info["wrist"] = info["wrist"] + below * info["axis"]
            info["fine"] += f", the wrist {-below:.0f} mm lower"
    return HandSegment(points, crop, (c_lo, r_lo, c_hi, r_hi), hand.shape, info, frame.depth)


def _refine(frame: DepthFrame, coarse: _Coarse, found, p: SegmentationParams, info: dict):
    """The hand's full-resolution pixels from its coarse pixels and cut.

    A full-resolution pixel is kept if its depth lies within ``depth_margin_mm`` of the depths
    of the coarse hand pixels around it (3 x 3), it is on the hand's side of the wrist plane and
    within reach of the tip, and its piece holds a pixel the coarse search called hand.
    """
    vv, uu, pts, tip, axis, cut_at = found
    s, half = coarse.s, coarse.s // 2
    intr = frame.intrinsics
    h, w = frame.depth.shape
    # coarse cells around the hand; cell (r, c) covers the full-resolution pixels nearest to
    # coarse pixel (r, c): rows r*s - half .. r*s - half + s - 1
    r0, c0 = int(vv.min()) - 1, int(uu.min()) - 1
    nr, nc = int(vv.max()) + 2 - r0, int(uu.max()) + 2 - c0
    z = np.full((nr, nc), np.inf, dtype=np.float32)
    z[vv - r0, uu - c0] = pts[:, 2]
    m = np.float32(p.depth_margin_mm)
    lo = ndi.minimum_filter(z, size=3, mode="constant", cval=np.inf) - m
    z[np.isinf(z)] = -np.inf
    hi = ndi.maximum_filter(z, size=3, mode="constant", cval=-np.inf) + m
    # the cells' pixels (zero outside the image), each compared with its cell's depth range
    v0, u0 = r0 * s - half, c0 * s - half
    crop = np.zeros((nr * s, nc * s), dtype=np.float32)
    a0, a1 = max(v0, 0), min(v0 + nr * s, h)
    b0, b1 = max(u0, 0), min(u0 + nc * s, w)
    crop[a0 - v0 : a1 - v0, b0 - u0 : b1 - u0] = frame.depth[a0:a1, b0:b1]
    cells = crop.reshape(nr, s, nc, s)
    cand = (cells >= lo[:, None, :, None]) & (cells <= hi[:, None, :, None])
    # not in the cells of other things: an object or a body the forest saw there (a bottle at
    # the fingers' depth)
    cls = np.zeros((nr, nc), dtype=np.uint8)
    ra0, ra1 = max(r0, 0), min(r0 + nr, coarse.d.shape[0])
    ca0, ca1 = max(c0, 0), min(c0 + nc, coarse.d.shape[1])
    cls[ra0 - r0 : ra1 - r0, ca0 - c0 : ca1 - c0] = coarse.cls[ra0:ra1, ca0:ca1]
    other = (cls == OBJECT) | (cls == BODY)
    other[vv - r0, uu - c0] = False
    cand &= ~other[:, None, :, None]
    cv, cu = np.nonzero(cand.reshape(nr * s, nc * s))
    # world coordinates, and the cut tested there (the camera-to-world flip keeps dot products)
    zc = crop[cv, cu].astype(float)
    wx = (cu + (u0 - intr.cx)) * zc / intr.fx
    wy = (cv + (v0 - intr.cy)) * zc / -intr.fy
    wz = -zc
    tw, aw = camera_to_world(tip), camera_to_world(axis)
    dx, dy, dz = wx - tw[0], wy - tw[1], wz - tw[2]
    keep = (dx * aw[0] + dy * aw[1] + dz * aw[2] >= cut_at) & (
        dx * dx + dy * dy + dz * dz <= (p.max_reach * p.hand_length_mm) ** 2
    )
    idx = np.flatnonzero(keep)
    kv, ku = cv[idx], cu[idx]
    sel = np.zeros((nr * s, nc * s), dtype=bool)
    sel[kv, ku] = True
    # only the pieces that hold a pixel the coarse search called hand
    labels, _ = _label(sel)
    good = np.zeros(labels.max() + 1, dtype=bool)
    good[labels[(vv - r0) * s + half, (uu - c0) * s + half]] = True
    good[0] = False
    fine = good[labels[kv, ku]]
    if not fine.any():
        raise SegmentationError(f"frame {frame.index}: the hand found on the coarse grid is empty")
    sel[kv[~fine], ku[~fine]] = False
    idx = idx[fine]
    points = np.empty((len(idx), 3))  # row-major, like the image
    points[:, 0], points[:, 1], points[:, 2] = wx[idx], wy[idx], wz[idx]
    rows, cols = cv[idx], cu[idx]
    r_lo, r_hi, c_lo, c_hi = int(rows[0]), int(rows[-1]) + 1, int(cols.min()), int(cols.max()) + 1
    crop_depth = np.where(sel[r_lo:r_hi, c_lo:c_hi], crop[r_lo:r_hi, c_lo:c_hi], np.float32(0))
    bbox = (c_lo + u0, r_lo + v0, c_hi + u0, r_hi + v0)
    cut_point = tip + cut_at * axis if np.isfinite(cut_at) else None
    info.update(
        tip=tw,
        axis=aw,
        wrist=None if cut_point is None else camera_to_world(cut_point),
        stride=s,
        n_points=int(len(points)),
    )
    return HandSegment(points, crop_depth, bbox, (h, w), info, scene=frame.depth)
