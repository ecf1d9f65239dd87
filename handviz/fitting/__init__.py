"""Fitting the 21 parameters to depth point clouds: energies, solvers, one frame, tracking.

from handviz.fitting import fit_frame, Tracker, FitResult, FitSettings
"""

from handviz.fitting.calibration import calibrate_scale
from handviz.fitting.frame import fit_frame
from handviz.fitting.observation import SegmentedDepth
from handviz.fitting.results import FitError, FitResult
from handviz.fitting.settings import FitSettings
from handviz.fitting.tracker import Tracker

__all__ = [
    "FitError",
    "FitResult",
    "FitSettings",
    "SegmentedDepth",
    "Tracker",
    "calibrate_scale",
    "fit_frame",
]
