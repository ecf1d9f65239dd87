"""Splitting a recording into overlapping chunks, and stitching the chunks' fits together.

Chunk k owns the frames ``[core_start, stop)``; it starts ``overlap`` frames earlier (a global
fit there, then tracking), so that tracking has settled by the first frame it owns. Stitching
keeps each frame's fit from the chunk that owns it and drops the warm-up copies, except where
the two disagree (mean joint distance over ``agree_mm``): there the better fit wins (lower mean
residual; a fit beats a frame without one).

A chunk whose warm-up ends on a different pose than the previous chunk's, and not a better one
(:func:`needs_repair`), started from a wrong global fit; the driver fits it again, tracking on
from the previous chunk's last pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handviz.cluster.task import ChunkResult
from handviz.pipeline import FrameFit

#: two fits of one frame whose joints differ by less than this on average agree (mm)
AGREE_MM = 5.0


@dataclass(frozen=True)
class Chunk:
    """Frames ``[start, stop)`` are fitted; ``[core_start, stop)`` are this chunk's to keep."""

    start: int
    core_start: int
    stop: int

    @property
    def warmup(self) -> int:
        return self.core_start - self.start

    @property
    def owned(self) -> int:
        return self.stop - self.core_start


def plan_chunks(n_frames: int, chunk_frames: int | None, overlap: int = 0) -> list[Chunk]:
    """Chunks of at most ``chunk_frames`` owned frames (None or 0: one chunk), as equal as they
    can be (400 frames in chunks of 300 are two of 200, not 300 and 100, which would leave a
    worker idle), each starting ``overlap`` frames earlier."""
    if n_frames < 1:
        raise ValueError(f"a recording needs at least one frame, got {n_frames}")
    if chunk_frames is not None and chunk_frames < 0:
        raise ValueError(f"--chunk-frames must not be negative, got {chunk_frames}")
    if overlap < 0:
        raise ValueError(f"--overlap must not be negative, got {overlap}")
    count = -(-n_frames // (chunk_frames or n_frames))  # ceil
    bounds = [n_frames * k // count for k in range(count + 1)]
    return [Chunk(max(0, a - overlap), a, b) for a, b in zip(bounds, bounds[1:], strict=False)]


def disagree(a: FrameFit, b: FrameFit, agree_mm: float) -> bool:
    if a.fit is None or b.fit is None:
        return (a.fit is None) != (b.fit is None)
    return float(np.linalg.norm(a.fit.joints - b.fit.joints, axis=1).mean()) > agree_mm


def needs_repair(owner: FrameFit, warmup: FrameFit, agree_mm: float = AGREE_MM) -> bool:
    """True if a chunk's warm-up ends away from the previous chunk's fit of the same frame and
    not better than it: its global fit found another pose, which tracking would carry on."""
    if owner.fit is None or not disagree(owner, warmup, agree_mm):
        return False
    return warmup.fit is None or warmup.fit.residual_mean_mm >= owner.fit.residual_mean_mm


def _better(owner: FrameFit, other: FrameFit) -> FrameFit:
    if owner.fit is None or other.fit is None:
        return owner if other.fit is None else other
    return other if other.fit.residual_mean_mm < owner.fit.residual_mean_mm else owner


def stitch(
    chunks: list[Chunk], results: list[ChunkResult], agree_mm: float = AGREE_MM
) -> tuple[list[FrameFit], int]:
    """One fit per frame, in order, from the chunks' results (same order as ``chunks``).

    Returns the frames and how many overlap frames the warm-up fit replaced.
    """
    frames: list[FrameFit] = []
    replaced = 0
    for k, (chunk, result) in enumerate(zip(chunks, results, strict=True)):
        if [f.index for f in result.frames] != list(range(chunk.start, chunk.stop)):
            raise ValueError(f"{result.path}: chunk [{chunk.start}, {chunk.stop}) incomplete")
        owned = result.frames[chunk.warmup :]
        if k + 1 < len(chunks):
            nxt, nxt_result = chunks[k + 1], results[k + 1]
            warm = {f.index: f for f in nxt_result.frames[: nxt.warmup]}
            for i, own in enumerate(owned):
                other = warm.get(own.index)
                if other is not None and disagree(own, other, agree_mm):
                    best = _better(own, other)
                    replaced += best is other
                    owned[i] = best
        frames.extend(owned)
    return frames, replaced
