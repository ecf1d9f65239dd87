"""The result of fitting one frame, and the error for a frame that cannot be fitted."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from handviz.model.geometry import JOINT_NAMES
from handviz.model.parameters import PARAMETER_NAMES


class FitError(ValueError):
    """A frame that cannot be fitted (no or too few points, bad input); says why."""


@dataclass(frozen=True)
class FitResult:
    """One fitted frame: the pose (seed order, degrees and mm, inside the ranges) and its quality.

    ``residual_*_mm`` are the absolute data-to-model distances of all the frame's points to the
    fitted model; ``converged`` says the solver reached its tolerance and the fit passed the
    failure check; ``recovered`` that tracking lost the hand and found it again by global search.
    """

    theta: np.ndarray  # (21,)
    joints: np.ndarray  # (20, 3) world mm, in JOINT_NAMES order
    residual_mean_mm: float
    residual_median_mm: float
    iterations: int
    time_ms: float
    converged: bool
    scale: float = 1.0
    recovered: bool = False
    #: the energy the solver minimised (sum of the terms), for comparisons between fits
    energy: float = float("nan")
    extra: dict = field(default_factory=dict)

    @property
    def theta_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(PARAMETER_NAMES, self.theta, strict=True)}

    @property
    def joint_dict(self) -> dict[str, list[float]]:
        return {n: [float(c) for c in p] for n, p in zip(JOINT_NAMES, self.joints, strict=True)}

    def to_json(self, index: int | None = None) -> dict:
        """The per-frame object of the fit file (``handviz fit``)."""
        out: dict = {} if index is None else {"index": int(index)}
        out.update(
            theta={n: round(v, 4) for n, v in self.theta_dict.items()},
            joints={n: [round(c, 3) for c in p] for n, p in self.joint_dict.items()},
            residual_mm={
                "mean": round(float(self.residual_mean_mm), 3),
                "median": round(float(self.residual_median_mm), 3),
            },
            time_ms=round(float(self.time_ms), 2),
            converged=bool(self.converged),
            iterations=int(self.iterations),
            scale=round(float(self.scale), 4),
            recovered=bool(self.recovered),
        )
        return out
