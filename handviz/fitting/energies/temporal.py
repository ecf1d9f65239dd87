"""Temporal smoothness: stay near the previous pose and keep its velocity.

Residuals sqrt(w_p) (theta - theta_prev) and sqrt(w_v) (theta - 2 theta_prev + theta_before),
per parameter in its own unit (mm or degrees); the Jacobian is a constant diagonal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handviz.fitting.knobs import Knobs
from handviz.fitting.rows import Rows
from handviz.model.jacobians import PoseBatch
from handviz.model.parameters import N_PARAMETERS


@dataclass(frozen=True)
class TemporalSettings(Knobs):
    """The temporal term's weights (per mm^2 or deg^2, relative to the data mean)."""

    pose_weight: float = 0.002
    velocity_weight: float = 0.002


class Temporal:
    name = "temporal"

    def __init__(
        self,
        previous: np.ndarray,
        before: np.ndarray | None = None,
        settings: TemporalSettings | None = None,
    ):
        s = settings or TemporalSettings()
        self.previous = np.asarray(previous, dtype=float)
        targets, weights = [self.previous], [s.pose_weight]
        if before is not None and s.velocity_weight > 0:
            targets.append(2.0 * self.previous - np.asarray(before, dtype=float))
            weights.append(s.velocity_weight)
        self.targets = np.stack(targets)  # (T, 21)
        self.roots = np.sqrt(np.array(weights))[:, None]  # (T, 1)
        eye = np.eye(N_PARAMETERS)[None]
        self._rows = (eye * self.roots[:, :, None]).reshape(-1, N_PARAMETERS)

    def evaluate(self, batch: PoseBatch, jacobian: bool) -> Rows:
        r = ((batch.thetas[:, None, :] - self.targets[None]) * self.roots).reshape(batch.size, -1)
        return Rows(r, direct=self._rows[None] if jacobian else None)
