"""Depth input: frames and cameras, segmentation, recordings, sources, a synthetic Kinect.

Uses the model (``handviz.model``) and nothing else of ours. The live sensors' drivers are
imported only when such a source is opened.
"""

from handviz.depth.camera import (
    KINECT_V1,
    SR305,
    Intrinsics,
    backproject,
    camera_to_world,
    downsample,
    project,
    world_to_camera,
)
from handviz.depth.frames import DepthFrame
from handviz.depth.recordings import (
    SENSORS,
    Recording,
    RecordingError,
    open_recording,
    save_recording,
)
from handviz.depth.segmentation import (
    HandSegment,
    SegmentationError,
    SegmentationParams,
    segment_hand,
)
from handviz.depth.sources import (
    FrameSource,
    PlaybackSource,
    SourceError,
    SyntheticSource,
    open_source,
)
from handviz.depth.synthetic import MOTIONS, KinectNoise, render_depth, synthesize

__all__ = [
    "KINECT_V1",
    "MOTIONS",
    "SENSORS",
    "SR305",
    "DepthFrame",
    "FrameSource",
    "HandSegment",
    "Intrinsics",
    "KinectNoise",
    "PlaybackSource",
    "Recording",
    "RecordingError",
    "SegmentationError",
    "SegmentationParams",
    "SourceError",
    "SyntheticSource",
    "backproject",
    "camera_to_world",
    "downsample",
    "open_recording",
    "open_source",
    "project",
    "render_depth",
    "save_recording",
    "segment_hand",
    "synthesize",
    "world_to_camera",
]
