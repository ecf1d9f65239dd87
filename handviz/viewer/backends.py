"""The other capabilities the viewer calls, in one object that tests replace.

The viewer opens recordings and live sources and cuts the hand out of frames with
handviz.depth, and fits in a process of its own with handviz.fitting
(:class:`handviz.viewer.fitproc.ProcessFitRunner`). ``Backends()`` holds the real ones; tests
pass stand-ins (tests/viewer/fakes.py) so the viewer's own logic runs without them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from handviz.depth.recordings import open_recording
from handviz.depth.segmentation import HandSegment, segment_hand
from handviz.depth.sources import open_source
from handviz.viewer.fitjobs import RunnerFactory
from handviz.viewer.fitproc import ProcessFitRunner


@dataclass
class Backends:
    """open_recording(path) -> Recording, open_source(name) -> FrameSource,
    segment_hand(frame) -> HandSegment, fit_runner(model, on_event) -> FitRunner."""

    open_recording: Callable[[str], Any] = open_recording
    open_source: Callable[[str], Any] = open_source
    segment_hand: Callable[[Any], HandSegment] = segment_hand
    fit_runner: RunnerFactory = ProcessFitRunner
