"""Keyframe animations of the hand: poses over time, their file, and their exports.

The layer above the model (the depth input, the viewer and the commands use it)::

    from handviz.animation import Animation, load_animation, save_animation

    anim = Animation(times=[0, 1.5, 3], thetas=["open hand", {"pitch": 90}, "fist"], fps=30)
    anim.sample(1.2)                  # (21,) the pose at 1.2 s, inside every range
    anim.sample(np.linspace(0, 3, 91))  # (91, 21): N times at once
    anim.frame_times(), anim.frames()   # k / fps from 0 to anim.duration, and their poses
    anim.with_key(2.0, pose), anim.without_key(1), anim.with_settings(fps=60, side="left")
    save_animation(anim, "a.json"); load_animation("a.json") == anim

* :class:`Animation` (keyframes.py): immutable; ``times`` (K,) and ``thetas`` (K, 21) are the
  keys in time order (read-only arrays), ``fps``, ``side`` ("right" or "left"), ``duration``
  (the last key's time; an animation starts at 0), ``len()`` the number of keys. Between keys
  the palm turns by slerp (the short way) written back as in-range Euler angles, the wrist and
  fingers follow a shape-preserving cubic; outside the keys the end keys hold; at a key's time
  its pose exactly. Bad keys raise :class:`AnimationError` (a ValueError) naming the key
  (``.key`` is its index as given) and the problem.
* The file (file.py): JSON ``{"version": 1, "fps": 30, "side": "right", "keys": [{"t": 0.0,
  "theta": {...}}, ...]}``; :func:`load_animation`, :func:`save_animation` (atomic),
  :func:`parse_animation` (a file's content, e.g. an upload) and :func:`animation_json` (the
  text saved), :func:`animation_from_dict` / :func:`animation_to_dict` for the same object over
  other channels (REST, the viewer).
* Exports: samples.py ``save_samples(anim, path)``, the poses at the frames as ``.npz``
  (``theta`` (N, 21), ``times`` (N,), ``fps``, ``side``, ``parameter_names``) or ``.json``,
  ``samples_bytes(anim, ".npz")`` the same file's content;
  gltf.py ``animation_glb(anim, model=None) -> bytes`` and ``save_glb(anim, path, model=None)``,
  an animated GLB (16 nodes, one per primitive), ``sample_times(anim)`` its sample times (the
  frames and the keys) and ``node_transforms(anim, times, model=None)`` the nodes' transforms.
* Commands (commands.py): ``handviz mesh --animation FILE --out X.glb``, ``handviz animation
  FILE [--out X.npz|X.json]``; ``handviz synth --animation FILE`` is the depth layer's.
"""

from handviz.animation.file import (
    animation_from_dict,
    animation_json,
    animation_to_dict,
    load_animation,
    parse_animation,
    save_animation,
)
from handviz.animation.keyframes import DEFAULT_FPS, Animation, AnimationError, PoseLike

__all__ = [
    "DEFAULT_FPS",
    "Animation",
    "AnimationError",
    "PoseLike",
    "animation_from_dict",
    "animation_json",
    "animation_to_dict",
    "load_animation",
    "parse_animation",
    "save_animation",
]
