"""Keyframe animations of the hand: poses over time, their file, and their exports.

An :class:`Animation` holds full poses at times (its keys), a frame rate and a side, and gives
the pose at any time (:meth:`Animation.sample`, N times at once): the palm by slerp, the wrist
position and the fingers by a shape-preserving cubic, always inside the ranges. Files are JSON
(:mod:`handviz.animation.file`); exports are the sampled poses (.npz, .json) and an animated
glTF binary (:mod:`handviz.animation.gltf`). Uses the model; the depth input, the viewer and
the commands use it.
"""

from handviz.animation.file import (
    animation_from_dict,
    animation_to_dict,
    load_animation,
    save_animation,
)
from handviz.animation.keyframes import DEFAULT_FPS, Animation, AnimationError, PoseLike

__all__ = [
    "DEFAULT_FPS",
    "Animation",
    "AnimationError",
    "PoseLike",
    "animation_from_dict",
    "animation_to_dict",
    "load_animation",
    "save_animation",
]
