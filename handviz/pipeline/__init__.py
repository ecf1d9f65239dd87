"""Segmentation and fitting joined: a depth frame in, a fit out; whole recordings and fit files;
annotations (ground-truth poses a person set), their propagation by tracking, and their export.

The one place where ``handviz.depth`` (find the hand in a frame) meets ``handviz.fitting`` (fit
the model to the hand's points); neither of those knows the other. ``handviz.cluster`` runs
this pipeline on many processes or machines, ``handviz fit`` from the command line;
``handviz annotate`` edits, propagates and exports annotations.

    from handviz.pipeline import fit_depth_frame, fit_recording, write_fit_file
    from handviz.pipeline import Annotations, propagate, export_annotated
"""

from handviz.pipeline.annotations import (
    STATES,
    Annotation,
    AnnotationError,
    Annotations,
    FittedPose,
    annotations_path,
    annotations_place,
)
from handviz.pipeline.export import export_annotated
from handviz.pipeline.frame import fit_depth_frame, fit_segment, hand_pixel, segmented_depth
from handviz.pipeline.propagation import Propagation, propagate, propagate_all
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
    "STATES",
    "Annotation",
    "AnnotationError",
    "Annotations",
    "FittedPose",
    "FrameFit",
    "GroundTruth",
    "Propagation",
    "Truth",
    "annotations_path",
    "annotations_place",
    "export_annotated",
    "fit_depth_frame",
    "fit_frames",
    "fit_recording",
    "fit_segment",
    "hand_pixel",
    "iter_fits",
    "propagate",
    "propagate_all",
    "segmented_depth",
    "summarize",
    "write_fit_file",
]
