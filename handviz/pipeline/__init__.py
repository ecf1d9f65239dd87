"""Segmentation and fitting joined: a depth frame in, a fit out; whole recordings and fit files.

The one place where ``handviz.depth`` (find the hand in a frame) meets ``handviz.fitting`` (fit
the model to the hand's points); neither of those knows the other. ``handviz.cluster`` runs
this pipeline on many processes or machines, ``handviz fit`` from the command line.

    from handviz.pipeline import fit_depth_frame, fit_recording, write_fit_file
"""

from handviz.pipeline.frame import fit_depth_frame, fit_segment, hand_pixel, segmented_depth
from handviz.pipeline.recording import (
    FILE_VERSION,
    FrameFit,
    fit_frames,
    fit_recording,
    iter_fits,
    summarize,
    write_fit_file,
)
from handviz.pipeline.truth import GroundTruth, Truth

__all__ = [
    "FILE_VERSION",
    "FrameFit",
    "fit_depth_frame",
    "fit_frames",
    "fit_recording",
    "fit_segment",
    "hand_pixel",
    "GroundTruth",
    "Truth",
    "iter_fits",
    "segmented_depth",
    "summarize",
    "write_fit_file",
]
