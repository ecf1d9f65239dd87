"""The energy terms of fitting, one module each, their sum, and the energy of a frame.

Each term (:class:`EnergyTerm`) has ``evaluate(batch, jacobian) -> Rows`` for a
:class:`~handviz.model.jacobians.PoseBatch` of M poses: residuals (M, R) and, if asked, their
linearisation (moment rows against the segments' Jacobian tables, or direct Jacobian rows). A
term's weight and robust loss are folded into its residuals, so the energy of a pose is the sum
of the squares of all of them (htrack's tracker/Energy pattern: one term a file, one sum).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np

from handviz.fitting.energies.collision import Collision, CollisionSettings
from handviz.fitting.energies.data_to_model import DataToModel, DataToModelSettings
from handviz.fitting.energies.joint_targets import JointTargets, JointTargetSettings
from handviz.fitting.energies.model_to_data import ModelToData, ModelToDataSettings
from handviz.fitting.energies.temporal import Temporal, TemporalSettings
from handviz.fitting.rows import Rows
from handviz.model.jacobians import ModelData, PoseBatch
from handviz.model.parameters import N_PARAMETERS

if TYPE_CHECKING:
    from handviz.fitting.observation import Observation
    from handviz.fitting.settings import FitSettings

__all__ = [
    "Collision",
    "CollisionSettings",
    "DataToModel",
    "DataToModelSettings",
    "Energy",
    "EnergyTerm",
    "JointTargetSettings",
    "JointTargets",
    "ModelToData",
    "ModelToDataSettings",
    "Temporal",
    "TemporalSettings",
    "build_energy",
]


class EnergyTerm(Protocol):
    """One term of the energy: its residuals for a batch of poses, and their linearisation."""

    name: str

    def evaluate(self, batch: PoseBatch, jacobian: bool) -> Rows: ...


class Energy:
    """The sum of energy terms for one model: residuals and Jacobians of M poses at once."""

    def __init__(self, data: ModelData, terms: Sequence[EnergyTerm]):
        self.data = data
        self.terms = list(terms)

    def _rows(self, thetas: np.ndarray, jacobian: bool) -> tuple[PoseBatch, list[Rows]]:
        batch = PoseBatch.compute(self.data, thetas)
        return batch, [term.evaluate(batch, jacobian) for term in self.terms]

    def residuals(self, thetas: np.ndarray) -> np.ndarray:
        """(M, R) all residuals of M poses (weights and robust losses folded in)."""
        _, rows = self._rows(np.atleast_2d(thetas), False)
        return np.concatenate([p.r for p in rows], axis=1)

    def cost(self, thetas: np.ndarray) -> np.ndarray:
        """(M,) the energy of each pose: the sum of squared residuals."""
        r = self.residuals(thetas)
        return (r * r).sum(axis=1)

    def linearize(self, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residuals (M, R), J^T J (M, 21, 21) and J^T r (M, 21): what Gauss-Newton needs."""
        batch, rows = self._rows(np.atleast_2d(thetas), True)
        r = np.concatenate([p.r for p in rows], axis=1)
        hess = np.zeros((batch.size, N_PARAMETERS, N_PARAMETERS))
        grad = np.zeros((batch.size, N_PARAMETERS))
        for p in rows:
            p.add_normal_equations(batch.tables, hess, grad)
        return r, hess, grad

    def jacobian(self, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (M, R) and the full Jacobian (M, R, 21) (for checks and other solvers)."""
        batch, rows = self._rows(np.atleast_2d(thetas), True)
        r = np.concatenate([p.r for p in rows], axis=1)
        return r, np.concatenate([p.jacobian(batch.tables) for p in rows], axis=1)


def build_energy(
    data: ModelData,
    obs: Observation,
    settings: FitSettings,
    previous: np.ndarray | None = None,
    before: np.ndarray | None = None,
    sample_stride: int = 1,
    wrist_cut: bool = True,
    targets: Mapping[str, Sequence[float]] | None = None,
) -> Energy:
    """The energy of a frame: data-to-model, and each other term whose weight is not zero; the
    temporal term with a ``previous`` pose (and ``before`` it); the joint-target term with
    ``targets`` (joint name -> world mm, a right hand's). ``sample_stride`` thins the
    model-to-data samples. ``wrist_cut=False`` keeps forearm points: the global search must, or
    a wrong pose could hide the points it cannot explain behind its wrist."""
    data_term = settings.data_to_model
    if not wrist_cut:
        data_term = dataclasses.replace(data_term, wrist_cut_mm=None)
    terms: list[EnergyTerm] = [DataToModel(obs.subset, data_term)]
    if settings.model_to_data.weight > 0:
        terms.append(ModelToData(data, obs.image, settings.model_to_data, stride=sample_stride))
    if settings.collision.weight > 0:
        terms.append(Collision(data, settings.collision))
    temporal = settings.temporal
    if previous is not None and (temporal.pose_weight > 0 or temporal.velocity_weight > 0):
        terms.append(Temporal(previous, before, temporal))
    if targets and settings.joint_targets.weight > 0:
        terms.append(JointTargets(targets, settings.joint_targets))
    return Energy(data, terms)
