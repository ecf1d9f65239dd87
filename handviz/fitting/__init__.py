"""Fitting the 21 parameters to depth point clouds: energies, solvers, one frame, tracking.

from handviz.fitting import fit_frame, Tracker, FitResult, FitSettings
"""

from handviz.fitting.calibration import calibrate_scale
from handviz.fitting.frame import fit_frame
from handviz.fitting.recording import fit_recording, write_fit_file
from handviz.fitting.results import FitError, FitResult
from handviz.fitting.settings import FitSettings
from handviz.fitting.tracker import Tracker

__all__ = [
    "FitError",
    "FitResult",
    "FitSettings",
    "Tracker",
    "calibrate_scale",
    "fit_frame",
    "fit_recording",
    "write_fit_file",
]
