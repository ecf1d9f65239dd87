"""The knobs of fitting in one frozen object, composed of each part's own settings, with
defaults tuned on synthetic Kinect data.

Every part owns its settings and their defaults: the energy terms (``DataToModelSettings`` ...
in :mod:`handviz.fitting.energies`), the solvers (``LeastSquaresSettings``, ``SwarmSettings``,
``HybridSettings`` in :mod:`handviz.fitting.solvers`), the observation, the global search and the
failure check in their modules; tracking and calibration, whose modules build a whole
FitSettings, here. Variants::

    FitSettings().replace(swarm=SwarmSettings(particles=8))  # a whole part
    FitSettings().replace(swarm={"particles": 8}, seed=3)  # some fields of a part
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

from handviz.fitting.energies import (
    CollisionSettings,
    DataToModelSettings,
    JointTargetSettings,
    ModelToDataSettings,
    TemporalSettings,
)
from handviz.fitting.knobs import Knobs
from handviz.fitting.observation import ObservationSettings
from handviz.fitting.quality import QualitySettings
from handviz.fitting.results import FailureSettings
from handviz.fitting.search import SearchSettings
from handviz.fitting.solvers import HybridSettings, LeastSquaresSettings, SwarmSettings

__all__ = [
    "CalibrationSettings",
    "CollisionSettings",
    "DataToModelSettings",
    "FailureSettings",
    "FitSettings",
    "HybridSettings",
    "JointTargetSettings",
    "LeastSquaresSettings",
    "ModelToDataSettings",
    "ObservationSettings",
    "QualitySettings",
    "SearchSettings",
    "SwarmSettings",
    "TemporalSettings",
    "TrackingSettings",
]


@dataclass(frozen=True)
class TrackingSettings(Knobs):
    """Tracking a stream of frames (:class:`handviz.fitting.Tracker`)."""

    #: Gauss-Newton iterations from the previous pose, with model-to-data on every
    #: sample_stride-th sample
    iterations: int = 6
    sample_stride: int = 2
    #: a fit whose mean residual (the hand's points, as reported) jumps to this many times the
    #: recent mean of the same (and above jump_floor_mm) is lost: a sudden jump is a lost
    #: hand, a slow rise a hard pose
    jump: float = 2.0
    jump_floor_mm: float = 4.0
    #: the recent mean takes in each frame's mean residual with this weight
    recent_weight: float = 0.3
    #: the global search's pose replaces the tracked one if its energy is below this fraction
    recovery_gain: float = 0.7
    #: each finger is tried afresh when more than finger_check_share of the points are farther
    #: than finger_check_mm from the model (a finger left curled where it opened leaves its
    #: points near the next finger, not far)
    finger_check_mm: float = 8.0
    finger_check_share: float = 0.04
    #: a fit whose quality verdict is not ok searches anew, but not again for this many frames
    #: (a hard pose can stay doubtful for a while: tracking must keep its speed)
    doubtful_retry_frames: int = 15

    def check(self) -> None:
        if not 0.0 < self.recent_weight <= 1.0:
            self.fail("recent_weight", f"must lie in (0, 1], got {self.recent_weight}")


@dataclass(frozen=True)
class CalibrationSettings(Knobs):
    """Calibrating the hand's scale (:func:`handviz.fitting.calibrate_scale`)."""

    #: the golden-section search's interval of scales, and its steps
    scale_range: tuple[float, float] = (0.75, 1.3)
    steps: int = 10

    def check(self) -> None:
        if len(self.scale_range) != 2:
            self.fail("scale_range", f"must be two numbers (lo, hi), got {self.scale_range}")
        lo, hi = self.scale_range
        if not 0.2 < lo < hi < 5.0:
            self.fail("scale_range", f"needs 0.2 < lo < hi < 5, got {lo, hi}")


@dataclass(frozen=True)
class FitSettings:
    """Weights, budgets and thresholds of fitting, one part each."""

    observation: ObservationSettings = field(default_factory=ObservationSettings)
    data_to_model: DataToModelSettings = field(default_factory=DataToModelSettings)
    model_to_data: ModelToDataSettings = field(default_factory=ModelToDataSettings)
    collision: CollisionSettings = field(default_factory=CollisionSettings)
    temporal: TemporalSettings = field(default_factory=TemporalSettings)
    joint_targets: JointTargetSettings = field(default_factory=JointTargetSettings)
    least_squares: LeastSquaresSettings = field(default_factory=LeastSquaresSettings)
    swarm: SwarmSettings = field(default_factory=SwarmSettings)
    hybrid: HybridSettings = field(default_factory=HybridSettings)
    search: SearchSettings = field(default_factory=SearchSettings)
    failure: FailureSettings = field(default_factory=FailureSettings)
    quality: QualitySettings = field(default_factory=QualitySettings)
    tracking: TrackingSettings = field(default_factory=TrackingSettings)
    calibration: CalibrationSettings = field(default_factory=CalibrationSettings)
    #: seed of every random choice (subsets, swarm), so that results repeat
    seed: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            part = _part_type(f)
            if part is not None and not isinstance(getattr(self, f.name), part):
                raise TypeError(
                    f"fit setting {f.name} must be a {part.__name__}, "
                    f"got {type(getattr(self, f.name)).__name__}"
                )
        if self.seed < 0:
            raise ValueError(f"fit setting seed must not be negative, got {self.seed}")

    def replace(self, **changes: object) -> FitSettings:
        """A variant: each change is a part's settings object, or a mapping of some of its
        fields to new values (the others stay), or the seed."""
        parts = {f.name: f for f in fields(self)}
        out = {}
        for name, value in changes.items():
            if name not in parts:
                raise TypeError(f"no fit setting {name!r}; the parts are {sorted(parts)}")
            if isinstance(value, Mapping) and _part_type(parts[name]) is not None:
                current = getattr(self, name)
                known = {f.name for f in fields(current)}
                unknown = sorted(set(value) - known)
                if unknown:
                    raise TypeError(
                        f"no fit setting {name}.{unknown[0]}; {name} has {sorted(known)}"
                    )
                value = dataclasses.replace(current, **value)
            out[name] = value
        return dataclasses.replace(self, **out)

    def as_dict(self) -> dict:
        """Every setting, one object a part (JSON: what a fit file's summary records)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, object]) -> FitSettings:
        """The settings of :meth:`as_dict` (parts or fields left out keep their defaults)."""
        return cls().replace(**values)


def _part_type(f: dataclasses.Field) -> type | None:
    """The settings class of a part's field (None for the seed)."""
    factory = f.default_factory
    return factory if isinstance(factory, type) and issubclass(factory, Knobs) else None
