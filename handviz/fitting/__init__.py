"""Fitting the 21 parameters to depth point clouds: energies, solvers, one frame, tracking.

from handviz.fitting import fit_frame, Tracker, FitResult, FitSettings
"""

from handviz.fitting.frame import fit_frame
from handviz.fitting.results import FitError, FitResult
from handviz.fitting.settings import FitSettings

__all__ = ["FitError", "FitResult", "FitSettings", "fit_frame"]
