"""An animation's poses sampled at its frames, as a file: ``.npz`` or ``.json``.

Both hold ``times`` (N,) in seconds, ``k / fps`` from 0 to the duration, and ``theta``, the N
poses: in the ``.npz`` an (N, 21) array in the seed's order (with ``parameter_names``), in the
``.json`` one name-keyed object per pose. Both also hold ``fps`` and ``side``.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from handviz.animation.keyframes import Animation
from handviz.files import write_atomic
from handviz.model.parameters import PARAMETER_NAMES, theta_to_mapping

SAMPLE_FORMATS = (".npz", ".json")


def samples_to_dict(animation: Animation) -> dict:
    """The sampled poses as the ``.json`` file's object."""
    times = animation.frame_times()
    return {
        "fps": animation.fps,
        "side": animation.side,
        "times": times.tolist(),
        "theta": [theta_to_mapping(theta) for theta in animation.sample(times)],
    }


def _npz_bytes(animation: Animation) -> bytes:
    times = animation.frame_times()
    out = io.BytesIO()
    np.savez_compressed(
        out,
        theta=animation.sample(times),
        times=times,
        fps=np.float64(animation.fps),
        side=np.str_(animation.side),
        parameter_names=np.array(PARAMETER_NAMES),
    )
    return out.getvalue()


def samples_bytes(animation: Animation, suffix: str) -> bytes:
    """The content of the sampled poses' file of that suffix (``.npz`` or ``.json``), e.g. for a
    download."""
    suffix = suffix.lower()
    if suffix == ".npz":
        return _npz_bytes(animation)
    if suffix == ".json":
        return (json.dumps(samples_to_dict(animation)) + "\n").encode()
    raise ValueError(f"sampled poses are written as {' or '.join(SAMPLE_FORMATS)}, not {suffix!r}")


def save_samples(animation: Animation, path: str | Path) -> Path:
    """Write the poses at the animation's frames to ``path`` (``.npz`` or ``.json``, by its
    suffix) atomically; returns the path."""
    path = Path(path)
    try:
        data = samples_bytes(animation, path.suffix)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return write_atomic(path, data)
