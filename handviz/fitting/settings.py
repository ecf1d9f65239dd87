"""The knobs of fitting in one frozen object, with defaults tuned on synthetic Kinect data."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace


@dataclass(frozen=True)
class FitSettings:
    """Weights, budgets and thresholds of fitting. ``FitSettings().replace(...)`` for variants."""

    # -- observation -------------------------------------------------------------------------
    #: a frame's points are first thinned to at most this many (a seeded random subset); the
    #: residuals reported are over these
    frame_points: int = 2000
    #: data-to-model uses at most this many points of a frame (a seeded random subset)
    max_points: int = 400
    #: fewer points than this is no hand: a FitError
    min_points: int = 30
    #: the model-to-data term reads every image_stride-th pixel of a depth image
    image_stride: int = 2
    #: pixel size (mm) of the image built from a bare point cloud for the model-to-data term
    cloud_pixel_mm: float = 4.0

    # -- energy ------------------------------------------------------------------------------
    #: Huber threshold of the data-to-model residual (mm)
    huber_mm: float = 4.0
    #: points farther than this beyond the wrist, along the hand, are forearm: data-to-model
    #: and the reported residuals leave them out (mm; None keeps every point)
    wrist_cut_mm: float | None = 0.0
    #: weight of model-to-data against data-to-model (each is a mean over its samples)
    model_to_data_weight: float = 0.5
    #: a model surface in front of the observed one by more than this is in free space (mm)
    free_space_margin_mm: float = 4.0
    #: temporal smoothness weights (per mm^2 or deg^2, relative to the data mean)
    temporal_pose_weight: float = 0.002
    temporal_velocity_weight: float = 0.002
    #: finger-finger collision weight and the overlap allowed before it acts (mm)
    collision_weight: float = 0.2
    collision_margin_mm: float = 1.0

    # -- local solver (damped Gauss-Newton with bounds) ------------------------------------
    track_iterations: int = 6
    refine_iterations: int = 25
    #: stop when the cost falls by less than this fraction in an iteration
    tolerance: float = 1e-4

    # -- global search (particle swarm with Gauss-Newton steps) ----------------------------
    #: of the starting poses (about 260 orientation hypotheses x finger sets), aligned rigidly
    #: on half the search points, this many go on to a full alignment before the swarm (the
    #: rigid cost, with the fingers still wrong, ranks the right basin poorly: keep many)
    starts: int = 160
    #: Gauss-Newton iterations of the rigid alignment
    rigid_iterations: int = 2
    #: with screen_iterations > 0, the kept starts first take this many iterations in all
    #: parameters on the coarse points, and the best screen_keep of them go on
    screen_iterations: int = 3
    screen_keep: int = 64
    #: Gauss-Newton iterations of the full alignment before the swarm
    start_iterations: int = 4
    #: the swarm: the best distinct starts after it
    particles: int = 24
    generations: int = 4
    #: Gauss-Newton steps each particle takes in each generation of the hybrid
    steps_per_generation: int = 4
    #: this many of the swarm's best distinct particles try each finger afresh; the best wins
    finger_candidates: int = 4
    #: the search measures data-to-model on this many of the subset's points
    search_points: int = 140

    # -- tracking --------------------------------------------------------------------------
    #: a fit whose mean data-to-model residual exceeds this is a failure (mm)
    failure_residual_mm: float = 9.0
    #: ... or whose share of points farther than ``outlier_mm`` from the model exceeds this
    failure_outlier_share: float = 0.25
    outlier_mm: float = 15.0
    #: ... or, in tracking, whose mean residual jumps to this many times the recent mean (and
    #: above 4 mm): a sudden jump is a lost hand, a slow rise a hard pose
    failure_jump: float = 2.0
    #: the global search's pose replaces the tracked one if its energy is below this fraction
    recovery_gain: float = 0.7
    #: tracking tries each finger afresh when more than finger_check_share of the points are
    #: farther than finger_check_mm from the model (a finger left curled where it opened
    #: leaves its points near the next finger, not far)
    finger_check_mm: float = 8.0
    finger_check_share: float = 0.04

    # -- scale calibration -----------------------------------------------------------------
    scale_range: tuple[float, float] = (0.75, 1.3)

    #: seed of every random choice (subsets, swarm), so that results repeat
    seed: int = 0

    def replace(self, **changes) -> FitSettings:
        return replace(self, **changes)

    def as_dict(self) -> dict:
        return asdict(self)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, int | float) and not isinstance(value, bool) and value < 0:
                raise ValueError(f"fit setting {f.name} must not be negative, got {value}")
        if self.image_stride < 1:
            raise ValueError(
                f"fit setting image_stride must be at least 1, got {self.image_stride}"
            )
        if self.min_points < 4:
            raise ValueError(f"fit setting min_points must be at least 4, got {self.min_points}")
        lo, hi = self.scale_range
        if not 0.2 < lo < hi < 5.0:
            raise ValueError(f"fit setting scale_range needs 0.2 < lo < hi < 5, got {lo, hi}")
