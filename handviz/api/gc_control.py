"""The cyclic garbage collector around the service: paused during large batches, the startup heap
frozen out of its reach."""

from __future__ import annotations

import gc
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_lock = threading.Lock()
_pausers = 0
_was_enabled = True


@contextmanager
def gc_paused() -> Iterator[None]:
    """No cyclic garbage collection while a large batch is decoded, computed and encoded.

    A 10,000-pose batch makes some 200,000 small lists (in, and out by ``tolist()``); each one
    counts towards the collector's thresholds, so it would walk the whole heap again and again
    (3 to 6 times the batch's own cost, measured). They hold only floats: no cycles to find.
    A counter keeps overlapping batches in threads from turning it back on early.
    """
    global _pausers, _was_enabled
    with _lock:
        if _pausers == 0:
            _was_enabled = gc.isenabled()
            gc.disable()
        _pausers += 1
    try:
        yield
    finally:
        with _lock:
            _pausers -= 1
            if _pausers == 0 and _was_enabled:
                gc.enable()


def freeze_heap() -> None:
    """Move everything allocated so far out of the collector's reach, so that full collections
    under load walk only what requests allocate."""
    gc.collect()
    gc.freeze()
