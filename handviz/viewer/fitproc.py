"""The fitting process of the viewer (its ``main()``, started by ProcessFitRunner).

It reads jobs from stdin and writes results to stdout, each a pickle behind its 8-byte length:
first the model's geometry (JSON text), then ``(kind, points, depth, init, reset)`` per fit,
where ``depth`` is None or ``(depth image, mask, intrinsics)``; ``None`` ends it. The answer is
``(True, FitResult)`` or ``(False, message)``. A process of its own (not multiprocessing, which
would import the caller's main module again) keeps fits from holding the viewer's
interpreter lock.
"""

from __future__ import annotations

import pickle
import sys
from types import SimpleNamespace
from typing import BinaryIO


def write_message(stream: BinaryIO, obj: object) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(len(data).to_bytes(8, "little"))
    stream.write(data)
    stream.flush()


def read_message(stream: BinaryIO) -> object:
    head = stream.read(8)
    if len(head) < 8:
        raise EOFError("the other side closed the pipe")
    size = int.from_bytes(head, "little")
    data = stream.read(size)
    if len(data) < size:
        raise EOFError("the other side closed the pipe mid-message")
    return pickle.loads(data)


def serve(stdin: BinaryIO, stdout: BinaryIO) -> None:
    from handviz.fitting import Tracker, fit_frame
    from handviz.model import HandGeometry, HandModel

    model = HandModel(HandGeometry.model_validate_json(read_message(stdin)))
    tracker = None
    while True:
        try:
            message = read_message(stdin)
        except EOFError:
            return
        if message is None:
            return
        kind, points, depth, init, reset = message
        if depth is not None:
            depth = SimpleNamespace(depth=depth[0], mask=depth[1], intrinsics=depth[2])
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
