"""The per-pixel classes of depth images: what the optional ``labels`` of a recording hold,
what the random scenes draw and what the pixel classifier tells apart."""

from __future__ import annotations

LABEL_CLASSES: tuple[str, ...] = ("background", "hand", "arm", "body", "object")
BACKGROUND, HAND, ARM, BODY, OBJECT = range(len(LABEL_CLASSES))
