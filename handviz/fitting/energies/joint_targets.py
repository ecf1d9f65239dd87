"""Joint targets: soft pulls of chosen joints towards given world positions.

A person's correction of a fit (a fingertip dragged where it belongs): residuals
``weight * (joint - target)`` per coordinate, in mm. The weight is small beside the data's, so
where the data says where a joint is, the data wins; where it says little (an occluded finger,
points that fit two poses), the target holds. The Jacobian rows are the joints' own
(:meth:`~handviz.model.jacobians.PoseBatch.joint_jacobians`) times the weight.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from handviz.fitting.knobs import Knobs
from handviz.fitting.rows import Rows
from handviz.model.fingers import JOINT_NAMES
from handviz.model.jacobians import PoseBatch
from handviz.model.parameters import N_PARAMETERS

_JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}


@dataclass(frozen=True)
class JointTargetSettings(Knobs):
    """The joint-target term's weight, per mm of a joint's distance from its target (the data
    term's mean squared distance is the unit: a joint 10 mm off costs (10 weight)^2).

    A finger holds a few percent of a hand's points, so its share of the data term is about
    0.03 d^2: at 0.06 (0.0036 d^2) a finger the data sees stays on its points (a target 20 mm
    off moves it 1.5 mm in tests/fitting), while a finger without points follows its target.
    """

    weight: float = 0.06


def joint_targets(targets: Mapping[str, Sequence[float]]) -> tuple[tuple[str, ...], np.ndarray]:
    """Targets as (joint names, (K, 3) world mm), checked: FitError names a bad joint or
    coordinate."""
    from handviz.fitting.results import FitError  # results imports the energies

    if not isinstance(targets, Mapping):
        raise FitError(
            "targets must map joint names to (x, y, z) positions in mm, "
            f"got {type(targets).__name__}"
        )
    names, points = [], []
    for name, value in targets.items():
        if name not in _JOINT_INDEX:
            raise FitError(
                f"target for unknown joint {name!r}; the joints are: {', '.join(JOINT_NAMES)}"
            )
        try:
            point = None if isinstance(value, str | bytes) else np.array(value, dtype=float)
        except (TypeError, ValueError):
            point = None
        if point is None or point.shape != (3,):
            raise FitError(f"target of {name!r} must be 3 numbers (x, y, z) in mm, got {value!r}")
        for axis, v in zip("xyz", point, strict=True):
            if not math.isfinite(v):
                raise FitError(f"target of {name!r} has {axis} = {v}; coordinates must be finite")
        names.append(name)
        points.append(point)
    return tuple(names), np.array(points).reshape(-1, 3)


class JointTargets:
    """weight * (joint - target) for each target joint, three residuals a joint."""

    name = "joint_targets"

    def __init__(
        self, targets: Mapping[str, Sequence[float]], settings: JointTargetSettings | None = None
    ):
        s = settings or JointTargetSettings()
        self.names, self.targets = joint_targets(targets)
        self.joints = np.array([_JOINT_INDEX[n] for n in self.names], dtype=np.int64)
        self.weight = float(s.weight)

    def evaluate(self, batch: PoseBatch, jacobian: bool) -> Rows:
        r = self.weight * (batch.joints()[:, self.joints] - self.targets)  # (M, K, 3)
        r = r.reshape(batch.size, -1)
        if not jacobian:
            return Rows(r)
        rows = batch.joint_jacobians()[:, self.joints].reshape(batch.size, -1, N_PARAMETERS)
        return Rows(r, direct=self.weight * rows)
