"""The fitting process of the viewer (its ``main()``, started by ProcessFitRunner).

It reads jobs from stdin and writes results to stdout, each a pickle behind its 8-byte length:
first the model's geometry (JSON text), then ``(kind, points, depth, init, reset)`` per fit,
where ``depth`` is None or a segmented depth image packed by :func:`pack_depth`; ``None`` ends
it. The answer is
``(True, FitResult)`` or ``(False, message)``. A process of its own (not multiprocessing, which
would import the caller's main module again) keeps fits from holding the viewer's
interpreter lock.
"""

from __future__ import annotations

import pickle
import sys
from typing import Any, BinaryIO

import numpy as np

from handviz.fitting.observation import SCENE_MARGIN, SegmentedDepth
from handviz.model.parameters import N_PARAMETERS


def write_message(stream: BinaryIO, obj: object) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(len(data).to_bytes(8, "little"))
    stream.write(data)
    stream.flush()


def pack_depth(depth: Any) -> tuple | None:
    """A segmented depth image for the pipe: image, mask, intrinsics, arm axis, and of the
    whole frame's depth only the window around the hand that the fit reads."""
    if depth is None:
        return None
    scene, window = getattr(depth, "scene", None), None
    if scene is not None and depth.mask.any():
        rows, cols = np.nonzero(depth.mask)
        v0, u0 = max(int(rows.min()) - SCENE_MARGIN, 0), max(int(cols.min()) - SCENE_MARGIN, 0)
        v1, u1 = int(rows.max()) + SCENE_MARGIN + 1, int(cols.max()) + SCENE_MARGIN + 1
        window = (np.array(scene[v0:v1, u0:u1]), v0, u0)
    axis = getattr(depth, "arm_axis", None)
    return (depth.depth, depth.mask, depth.intrinsics, axis, window)


def unpack_depth(packed: tuple | None) -> SegmentedDepth | None:
    """What :func:`pack_depth` packed, the frame's depth zero outside the window."""
    if packed is None:
        return None
    image, mask, intrinsics, axis, window = packed
    scene = None
    if window is not None:
        crop, v0, u0 = window
        scene = np.zeros(mask.shape, dtype=crop.dtype)
        scene[v0 : v0 + crop.shape[0], u0 : u0 + crop.shape[1]] = crop
    return SegmentedDepth(image, mask, intrinsics, axis, scene)


def read_message(stream: BinaryIO) -> object:
    head = stream.read(8)
    if len(head) < 8:
        raise EOFError("the other side closed the pipe")
    size = int.from_bytes(head, "little")
    data = stream.read(size)
    if len(data) < size:
        raise EOFError("the other side closed the pipe mid-message")
    return pickle.loads(data)


def warm_up(model: Any, fit_frame: Any) -> None:
    """One small fit from a pose, before the first job: it loads the compiled kernels (from
    numba's cache, or compiling them on a fresh install: about 5 s) while nobody waits."""
    theta = np.zeros(N_PARAMETERS)
    theta[:3] = (0.0, -60.0, -500.0)
    joints = model.forward_batch(theta[None])[0]
    points = np.repeat(joints, 3, axis=0) + np.random.default_rng(0).normal(size=(60, 3))
    fit_frame(points, model, init=theta)


def serve(stdin: BinaryIO, stdout: BinaryIO) -> None:
    from handviz.fitting import Tracker, fit_frame
    from handviz.model import HandGeometry, HandModel

    model = HandModel(HandGeometry.model_validate_json(read_message(stdin)))
    warm_up(model, fit_frame)
    tracker = None
    while True:
        try:
            message = read_message(stdin)
        except EOFError:
            return
        if message is None:
            return
        kind, points, depth, init, reset = message
        depth = unpack_depth(depth)
        try:
            if kind == "track":
                if tracker is None or reset:
                    tracker = Tracker(model)
                answer = (True, tracker.update(points, depth))
            else:
                answer = (True, fit_frame(points, model, depth=depth, init=init))
        except Exception as exc:  # a frame that cannot be fitted: say why, keep serving
            answer = (False, str(exc) or type(exc).__name__)
        write_message(stdout, answer)


def main() -> None:
    # results go to the real stdout; anything the fitting code prints goes to stderr
    out = sys.stdout.buffer
    sys.stdout = sys.stderr
    serve(sys.stdin.buffer, out)
