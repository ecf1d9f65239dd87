"""How far to trust a fit: measures of agreement between the fitted model and the whole frame,
and a verdict (ok, doubtful, failed) with its reason in words.

A small residual says the model sits on the points it was given; it does not say that those
were the hand, nor that the hand is all there. A fit on the wrong end of an arm, or on a bowl,
can have a residual of 2 mm. What tells them apart is what the model and the frame show
together, measured in the segmented depth image (:class:`~handviz.fitting.observation.
ImageEvidence`, with the whole frame's depth around the hand):

- ``model_on_data``: the share of the model's silhouette that lies on the observed hand. Where
  the model lies off the hand mask, the whole frame's depth says why: behind a nearer surface
  (a held object, the other hand) the model is hidden, and that part is left out (``hidden``
  says how much); on a surface at the palm's own depth the palm lies on the hand the
  segmentation cut short, and counts as on it; over anything else (the background, or a finger
  over an unsegmented arm or object) it lies off the hand;
- ``data_on_model``: the share of the observed hand the model's silhouette covers;
- ``free_space``: the share of the model's visible surface where the sensor saw through it
  (a surface farther than the model by more than a margin);
- ``past_tips``: the share of probes just beyond the four fingertips (the fingers in the image
  plane) that land on a
  surface at the fingertip's depth (data continuing past the fingers: the sign of a hand fitted
  to the end of a forearm, fingers along the arm);
- ``explained``: the share of the hand's points within ``explained_mm`` of the model;
- ``side_ratio``: where both hands were fitted (``sides=("right", "left")``), this fit's energy
  over the other side's. Energies of two fits of the same points compare; a right fit of a
  true hand explains them far better than any left one (on the development scenes, within 15
  mm, the ratio is 0.26 at the median, 0.7 at the 95th percentile), while a fit on the wrong
  side, or on what the segmentation took for the hand (a held object), is no better settled
  than its mirror image (0.84 at the median of the fits over 30 mm). From ``side_margin`` on,
  an ok fit is doubtful whatever the other side's verdict.

The verdict's thresholds (:class:`QualitySettings`) were set on development sets of random
scenes (``benchmarks/scenes.py --seed 11``, 13 and 14, never the benchmark's own seed, 12) and
the 19 SR305 frames. It is a trade-off, and the measures cannot see everything: what is still
called ok though over 30 mm is mostly a finger in a wrong basin that the frame agrees with (the
middle finger raised for the index), a hand fitted to a held object together with the hand,
or a hand cut off by the sensor's near range, where the other side's fit is far worse.
Residuals would tell many of these apart on synthetic frames (2.5 to 3.9 mm against 1 to 2.3),
but the real SR305 frames' good fits have 1.8 to 4.1 mm: the cylinders are not a real hand.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from handviz.fitting.knobs import Knobs
from handviz.model.fingers import FINGER_TABLE, JOINT_NAMES, SEGMENT_NAMES
from handviz.model.jacobians import ModelData, PoseBatch

if TYPE_CHECKING:
    from handviz.fitting.observation import ImageEvidence

VERDICTS = ("ok", "doubtful", "failed")
_SQUARE = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class QualitySettings(Knobs):
    """The verdict's thresholds and the measures' own scales."""

    #: a model point this much nearer than what the sensor saw there is in free space (mm)
    free_space_margin_mm: float = 25.0
    #: hand points within this of the model are explained (mm)
    explained_mm: float = 10.0
    #: probes beyond each outstretched fingertip (mm along the finger), and how near in depth a
    #: surface must be to count as the data continuing (mm)
    tip_probes_mm: tuple[float, ...] = (20.0, 35.0, 50.0)
    tip_depth_mm: float = 25.0
    #: only fingers in the image plane are probed: the z of their tip's direction at most this
    max_tip_towards: float = 0.6
    #: the model's silhouette is drawn from surface samples this many pixels apart (at the
    #: hand's depth), at least min_sample_mm
    sample_px: float = 1.4
    min_sample_mm: float = 1.5
    # doubtful below / above these
    min_model_on_data: float = 0.8
    min_data_on_model: float = 0.8
    max_free_space: float = 0.2
    max_past_tips: float = 0.5
    min_explained: float = 0.95
    #: where a right and a left hand were fitted, the kept one's energy must be below this share
    #: of the other's (``side_ratio``), else the side is in doubt, whatever the other's verdict
    #: (:func:`~handviz.fitting.results.most_trusted`)
    side_margin: float = 0.75
    # failed below / above these
    fail_model_on_data: float = 0.45
    fail_data_on_model: float = 0.4
    fail_explained: float = 0.5


@dataclass(frozen=True)
class FitQuality:
    """The measures (shares, 0 to 1, but ``side_ratio``), the verdict and its reason in words.

    ``hidden``: the share of the model's silhouette behind a nearer surface (a held object, the
    other hand), which ``model_on_data`` leaves out: there the frame says nothing of the model.
    ``side_ratio``: where both hands were fitted, this fit's energy over the other side's fit's
    (NaN where one side was): near 1 or above, the other hand explains the points about as well,
    and the side (so the pose) is in doubt whatever the other's verdict
    (:func:`~handviz.fitting.results.most_trusted`).
    """

    model_on_data: float
    data_on_model: float
    free_space: float
    past_tips: float
    explained: float
    verdict: str
    reason: str
    hidden: float = 0.0
    side_ratio: float = float("nan")

    def as_dict(self) -> dict:
        out = asdict(self)
        for k, v in out.items():
            if isinstance(v, float):  # JSON has no NaN: a measure not taken is null
                out[k] = None if np.isnan(v) else round(v, 4)
        return out


_PALM = SEGMENT_NAMES.index("palm")
#: depths of two drawings of one surface agree within this (mm): the palm's own drawing is the
#: model's nearest surface where it is no farther than this
_SAME_SURFACE_MM = 0.5
# the four fingers (the thumb points aside: beyond its tip there is no arm to find)
_TIPS = [JOINT_NAMES.index(f.tip) for f in FINGER_TABLE if f.coupled]
_DISTAL = [SEGMENT_NAMES.index(f.segment_names[-1]) for f in FINGER_TABLE if f.coupled]


def _surface_samples(data: ModelData, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (S, 3) on the primitives' surfaces in their own frames, and their primitive (S,):
    a grid on every box face, rings along every cylinder, ``spacing`` apart. Cached."""
    key = ("quality_samples", spacing)
    if key in data.cache:
        return data.cache[key]
    prims = data.primitives
    pts, idx = [], []
    for k in range(len(prims.names)):
        if prims.box[k]:
            ext = prims.dims[k]
            for axis in range(3):
                u, w = [a for a in range(3) if a != axis]
                gu = np.linspace(-ext[u] / 2, ext[u] / 2, max(int(ext[u] / spacing), 2))
                gw = np.linspace(-ext[w] / 2, ext[w] / 2, max(int(ext[w] / spacing), 2))
                grid = np.zeros((len(gu) * len(gw), 3))
                grid[:, u] = np.repeat(gu, len(gw))
                grid[:, w] = np.tile(gw, len(gu))
                for side in (-1.0, 1.0):
                    face = grid.copy()
                    face[:, axis] = side * ext[axis] / 2
                    pts.append(face)
                    idx.append(np.full(len(face), k))
        else:
            radius, height = prims.dims[k, :2]
            around = max(int(2 * np.pi * radius / spacing), 8)
            along = max(int(height / spacing), 2)
            phi = 2 * np.pi * np.arange(around) / around
            z = np.linspace(-height / 2, height / 2, along)
            ring = np.stack([radius * np.cos(phi), radius * np.sin(phi)], axis=1)
            side = np.concatenate([np.repeat(ring[None], along, 0), np.broadcast_to(
                z[:, None, None], (along, around, 1))], axis=2).reshape(-1, 3)  # fmt: skip
            r = np.linspace(0, radius, max(int(radius / spacing), 2))[:, None]
            disc = (r[:, None] * np.stack([np.cos(phi), np.sin(phi)], 1)[None]).reshape(-1, 2)
            caps = [np.column_stack([disc, np.full(len(disc), s * height / 2)]) for s in (-1, 1)]
            for part in [side, *caps]:
                pts.append(part)
                idx.append(np.full(len(part), k))
    out = (np.concatenate(pts), np.concatenate(idx))
    data.cache[key] = out
    return out


def model_depth(
    data: ModelData,
    theta: np.ndarray,
    image: ImageEvidence,
    spacing: float,
    only: np.ndarray | None = None,
) -> np.ndarray:
    """The posed model drawn into the crop of ``image``: camera Z (mm) of its nearest surface at
    each crop pixel, inf where the model is not (surface samples z-buffered, each filling the
    pixel it falls in and its 3 x 3 neighbourhood, so that no gaps open between samples).
    ``only``: (K,) bool, the primitives to draw (default all)."""
    samples = _project(data, PoseBatch.compute(data, theta[None]), image, spacing)
    if only is not None:
        samples = tuple(a[only[samples[3]]] for a in samples)
    return _zbuffer(*samples[:3], image.mask.shape)


def _project(data: ModelData, batch: PoseBatch, image: ImageEvidence, spacing: float) -> tuple:
    """The crop pixel (row, col), camera Z and primitive of each of the posed model's surface
    samples that falls in the crop."""
    local, prim = _surface_samples(data, spacing)
    tf = batch.transforms[0][prim]  # (S, 4, 4)
    world = np.einsum("sij,sj->si", tf[:, :3, :3], local) + tf[:, :3, 3]
    z = -world[:, 2]
    front = z > 1.0
    world, z, prim = world[front], z[front], prim[front]
    u = image.fx * world[:, 0] / z + image.cx - image.u0
    v = image.fy * -world[:, 1] / z + image.cy - image.v0
    h, w = image.mask.shape
    col, row = np.floor(u + 0.5).astype(int), np.floor(v + 0.5).astype(int)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    return row[inside], col[inside], z[inside], prim[inside]


def _zbuffer(row: np.ndarray, col: np.ndarray, z: np.ndarray, shape: tuple) -> np.ndarray:
    """The nearest Z of the samples at each pixel, the gaps between samples closed (a pixel
    between drawn ones takes their nearest depth); inf where nothing is drawn."""
    out = np.full(shape, np.inf)
    np.minimum.at(out, (row, col), z)
    filled = ndimage.minimum_filter(out, size=3, mode="constant", cval=np.inf)
    closed = ndimage.binary_erosion(np.isfinite(filled), _SQUARE, border_value=1)
    return np.where(np.isfinite(out) | closed, np.minimum(out, filled), np.inf)


def measure_quality(
    data: ModelData,
    theta: np.ndarray,
    image: ImageEvidence,
    distances: np.ndarray,
    settings: QualitySettings | None = None,
) -> FitQuality:
    """The quality of pose ``theta`` (in range) fitted to a frame: its segmented image (with the
    whole frame's depth where the caller had it) and the distances (mm, absolute) of the hand's
    points to the model."""
    s = settings or QualitySettings()
    depth = -float(theta[2])  # the wrist's camera Z: the hand's distance, near enough
    spacing = max(s.sample_px * max(depth, 100.0) / image.fx, s.min_sample_mm)
    batch = PoseBatch.compute(data, theta[None])
    row, col, z, prim = _project(data, batch, image, round(spacing * 2) / 2)
    model = _zbuffer(row, col, z, image.mask.shape)
    on_palm = data.primitives.segment[prim] == _PALM
    palm = _zbuffer(row[on_palm], col[on_palm], z[on_palm], image.mask.shape)
    drawn = np.isfinite(model)
    hand = image.mask
    # both ways with a pixel of tolerance: outlines that differ by a pixel agree
    near_hand = ndimage.binary_dilation(hand, _SQUARE)
    near_model = ndimage.binary_dilation(drawn, _SQUARE)
    seen = image.scene if image.scene is not None else np.where(hand, image.depth, 0.0)
    model_on_data, hidden = _model_on_data(model, palm, near_hand, seen, s)
    data_on_model = float((hand & near_model).sum()) / max(float(hand.sum()), 1.0)
    # free space inside the model's outline (at the outline a pixel sees both)
    inner = ndimage.binary_erosion(drawn, _SQUARE)
    seen_there = np.where(inner, seen, 0.0)
    through = inner & (seen_there > 0) & (seen_there > model + s.free_space_margin_mm)
    free_space = float(through.sum()) / max(float((inner & (seen_there > 0)).sum()), 1.0)
    past_tips = _past_tips(batch, image, model, seen, s)
    distances = np.asarray(distances)
    explained = float((distances <= s.explained_mm).mean()) if len(distances) else 0.0
    verdict, reason = _verdict(model_on_data, data_on_model, free_space, past_tips, explained, s)
    return FitQuality(
        model_on_data, data_on_model, free_space, past_tips, explained, verdict, reason, hidden
    )


def _model_on_data(model, palm, near_hand, seen, s: QualitySettings) -> tuple[float, float]:
    """``model_on_data`` and ``hidden`` (see :class:`FitQuality`) from the model's and the
    palm's drawings: the model's silhouette off the hand mask is judged by what the sensor saw
    there. A nearer surface hides the model (a held object, the other hand): no evidence either
    way, left out. A surface at the palm's own depth is the hand the segmentation left out (a
    wrist cut short): on the data. Anything else (the background, or a finger over an
    unsegmented surface: an arm, an object) lies off the hand."""
    drawn = np.isfinite(model)
    off = drawn & ~near_hand & (seen > 0)
    hidden = off & (seen < model - s.free_space_margin_mm)
    palm_shown = np.isfinite(palm) & (palm <= model + _SAME_SURFACE_MM)
    beside = off & palm_shown & (np.abs(seen - model) <= s.free_space_margin_mm)
    judged = max(float((drawn & ~hidden).sum()), 1.0)
    on = float((drawn & near_hand).sum() + beside.sum())
    return on / judged, float(hidden.sum()) / max(float(drawn.sum()), 1.0)


def _past_tips(batch: PoseBatch, image, model, seen, s: QualitySettings) -> float:
    """The share of probes beyond the outstretched fingertips that land on a surface at the
    fingertip's depth (probes on the model's own silhouette, a curled finger's over its palm,
    do not count)."""
    joints = batch.joints()[0]
    frames = batch.frames[0]
    h, w = model.shape
    hits = total = 0
    for tip, seg in zip(_TIPS, _DISTAL, strict=True):
        direction = frames[seg, :3, 1]  # a phalanx's rest axis is y
        if abs(direction[2]) > s.max_tip_towards:
            continue  # a finger pointing at the camera (or away): its probes read nothing
        for along in s.tip_probes_mm:
            p = joints[tip] + along * direction
            z = -p[2]
            if z <= 1.0:
                continue
            col = int(np.floor(image.fx * p[0] / z + image.cx - image.u0 + 0.5))
            row = int(np.floor(image.fy * -p[1] / z + image.cy - image.v0 + 0.5))
            if not (0 <= row < h and 0 <= col < w) or np.isfinite(model[row, col]):
                continue
            total += 1
            hits += bool(seen[row, col] > 0 and abs(seen[row, col] - z) <= s.tip_depth_mm)
    return hits / total if total else 0.0


def judge(quality: FitQuality, settings: QualitySettings) -> tuple[str, str]:
    """The verdict and its reason of a quality's measures under (other) thresholds, the side's
    doubt (``side_ratio`` from ``side_margin`` on) included."""
    q = quality
    verdict, reason = _verdict(q.model_on_data, q.data_on_model, q.free_space, q.past_tips,
                               q.explained, settings)  # fmt: skip
    if verdict == "ok" and side_in_doubt(q.side_ratio, settings.side_margin):
        return "doubtful", (
            f"the other hand fits about as well (energy ratio {q.side_ratio:.2f}): "
            "the side is in doubt; say which hand it is"
        )
    return verdict, reason


def side_in_doubt(side_ratio: float, side_margin: float) -> bool:
    """Whether a fit's energy is not below ``side_margin`` of the other side's fit's (NaN, one
    side fitted: no doubt)."""
    return bool(side_ratio >= side_margin)


def _verdict(model_on_data, data_on_model, free_space, past_tips, explained, s) -> tuple:
    failed, doubtful = [], []
    if model_on_data < s.fail_model_on_data:
        failed.append(f"{100 * (1 - model_on_data):.0f} % of the model lies off the hand")
    elif model_on_data < s.min_model_on_data:
        doubtful.append(f"{100 * (1 - model_on_data):.0f} % of the model lies off the hand")
    if data_on_model < s.fail_data_on_model:
        failed.append(f"the model covers only {100 * data_on_model:.0f} % of the hand")
    elif data_on_model < s.min_data_on_model:
        doubtful.append(f"the model covers {100 * data_on_model:.0f} % of the hand")
    if explained < s.fail_explained:
        failed.append(f"only {100 * explained:.0f} % of the points lie on the model")
    elif explained < s.min_explained:
        doubtful.append(f"{100 * explained:.0f} % of the points lie on the model")
    if free_space > s.max_free_space:
        doubtful.append(f"the sensor sees through {100 * free_space:.0f} % of the model")
    if past_tips > s.max_past_tips:
        doubtful.append(
            f"the data continues past the fingertips ({100 * past_tips:.0f} % of the probes): "
            "the hand may be fitted to the wrong end of the arm"
        )
    if failed:
        return "failed", "; ".join(failed + doubtful)
    if doubtful:
        return "doubtful", "; ".join(doubtful)
    return "ok", "the model and the frame agree"
