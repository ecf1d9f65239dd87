"""What a fit comes to: the residuals of a pose, the failure check, the FitResult of a frame, and
the error for a frame that cannot be fitted."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from handviz.fitting.energies.data_to_model import (
    DataToModelSettings,
    beyond_wrist,
    nearest_distance,
)
from handviz.fitting.knobs import Knobs
from handviz.fitting.quality import FitQuality, measure_quality, side_in_doubt
from handviz.model.geometry import JOINT_NAMES
from handviz.model.jacobians import ModelData, PoseBatch
from handviz.model.parameters import LOWER, PARAMETER_NAMES, UPPER

if TYPE_CHECKING:
    from handviz.fitting.observation import Observation
    from handviz.fitting.settings import FitSettings


class FitError(ValueError):
    """A frame that cannot be fitted (no or too few points, bad input); says why."""


@dataclass(frozen=True)
class FitResult:
    """One fitted frame: the pose (seed order, degrees and mm, inside the ranges) and its quality.

    ``residual_*_mm`` are the absolute distances to the fitted model of the frame's points as
    the fit saw them: thinned to at most ``ObservationSettings.frame_points`` (a seeded subset),
    those beyond the wrist left out (the forearm's, ``extra["forearm_points"]`` of them, as
    data-to-model leaves them out). ``iterations`` counts the Gauss-Newton iterations performed,
    over every stage; ``converged`` says the solver reached its tolerance and the fit passed the
    failure check; ``recovered`` that tracking lost the hand and found it again by global search.
    ``quality`` says how far to trust the fit, measured on the whole frame
    (:mod:`handviz.fitting.quality`): its measures and a verdict, ok, doubtful or failed, with
    the reason in words. ``side`` is the hand fitted, right or left.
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
    quality: FitQuality | None = None
    side: str = "right"

    @property
    def verdict(self) -> str:
        """ok, doubtful or failed (failed without a quality measured)."""
        return self.quality.verdict if self.quality is not None else "failed"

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
            side=self.side,
        )
        if self.quality is not None:
            out["quality"] = self.quality.as_dict()
        return out


@dataclass(frozen=True)
class FailureSettings(Knobs):
    """When a fit explains its points badly (then it is not ``converged``; tracking searches)."""

    #: the mean residual exceeds this (mm) ...
    residual_mm: float = 9.0
    #: ... or the share of points farther than outlier_mm from the model exceeds this
    outlier_share: float = 0.25
    outlier_mm: float = 15.0


@dataclass(frozen=True)
class Residuals:
    """Distances of a frame's points to the fitted model, and which lie beyond the wrist."""

    distance: np.ndarray  # (P,) mm, absolute
    forearm: np.ndarray  # (P,) bool
    #: what a point beyond the wrist counts in the checks (mm)
    forearm_cost_mm: float

    @property
    def hand(self) -> np.ndarray:
        """The distances of the points on the hand side of the wrist (what is reported)."""
        return self.distance[~self.forearm] if (~self.forearm).any() else self.distance

    def for_checks(self) -> np.ndarray:
        """Every point, those beyond the wrist counted at the forearm's cost: a wrong pose
        cannot look good by putting points behind its wrist."""
        return np.where(self.forearm, self.forearm_cost_mm, self.distance)


def residual_stats(
    data: ModelData, theta: np.ndarray, points: np.ndarray, settings: DataToModelSettings
) -> Residuals:
    """The distances of the points to the model in pose ``theta``, the forearm's points told
    apart as the data-to-model term tells them (``settings.wrist_cut_mm``)."""
    batch = PoseBatch.compute(data, theta[None])
    dist = np.abs(nearest_distance(batch, points)[0])
    cut = settings.wrist_cut_mm
    forearm = np.zeros(len(dist), bool) if cut is None else beyond_wrist(batch, points, cut)[0]
    return Residuals(dist, forearm, settings.forearm_cost_mm)


def is_failure(residuals: Residuals, settings: FailureSettings) -> bool:
    """A fit that explains the points badly: mean residual or share of far points too high."""
    d = residuals.for_checks()
    return bool(
        d.mean() > settings.residual_mm or (d > settings.outlier_mm).mean() > settings.outlier_share
    )


_RANK = {"ok": 0, "doubtful": 1, "failed": 2}


def trust(result: FitResult) -> tuple[int, float]:
    """What orders fits of one frame, most trusted first: the verdict, then the energy (the
    energies of two fits of the same points are comparable)."""
    return (_RANK[result.verdict], result.energy)


def most_trusted(fits: Sequence[FitResult], side_margin: float) -> FitResult:
    """The most trusted of fits of one frame (:func:`trust`). Where they are a right and a left
    hand, the kept one's quality records its energy over the other's (``side_ratio``); if it is
    ok and that ratio is not below ``side_margin``, the side is in doubt (a flat hand seen from
    the front looks much like the other hand seen from the back; a hand whose other side
    explains the points as well but is doubtful is no better settled), and the kept fit says
    so: doubtful, with both energies in its reason."""
    ranked = sorted(fits, key=trust)
    best = ranked[0]
    rival = next((f for f in ranked[1:] if f.side != best.side), None)
    if rival is None or best.quality is None:
        return best
    ratio = best.energy / rival.energy if rival.energy > 0 else float("nan")
    quality = replace(best.quality, side_ratio=ratio)
    if best.verdict == "ok" and side_in_doubt(ratio, side_margin):
        also = "" if rival.verdict == "ok" else f", though the {rival.side} fit is {rival.verdict}"
        reason = (
            f"the {best.side} and the {rival.side} hand fit about equally well (energies "
            f"{best.energy:.3g} and {rival.energy:.3g}{also}): the side is in doubt; say which "
            "hand it is"
        )
        quality = replace(quality, verdict="doubtful", reason=reason)
    return replace(best, quality=quality)


def make_result(
    data: ModelData,
    theta: np.ndarray,
    obs: Observation,
    settings: FitSettings,
    *,
    iterations: int,
    started: float,
    solver_converged: bool,
    energy: float,
    recovered: bool = False,
    residuals: Residuals | None = None,
) -> FitResult:
    """The result of a fit; ``residuals`` of ``theta`` if already measured."""
    theta = np.clip(theta, LOWER, UPPER)  # the solver keeps to the box; make it exact
    res = residuals or residual_stats(data, theta, obs.points, settings.data_to_model)
    dist = res.hand
    joints = PoseBatch.compute(data, theta[None]).joints()[0]
    quality = measure_quality(data, theta, obs.image, dist, settings.quality)
    return FitResult(
        theta=theta,
        joints=joints,
        residual_mean_mm=float(dist.mean()),
        residual_median_mm=float(np.median(dist)),
        iterations=int(iterations),
        time_ms=(time.perf_counter() - started) * 1e3,
        converged=bool(solver_converged and not is_failure(res, settings.failure)),
        scale=data.scale,
        recovered=recovered,
        energy=float(energy),
        extra={"forearm_points": int(res.forearm.sum())},
        quality=quality,
    )
