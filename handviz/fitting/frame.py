"""Fitting one frame: from an initial pose (Gauss-Newton) or from nothing (the hybrid search).

The global search starts from sensible guesses: the hand's orientation from the principal axes
of the cloud (fingers along the longest, palm normal along the shortest, each sign), plus a
coarse grid of orientations inside the ranges, each with the fingers open and half closed and the
wrist placed so that the model sits just behind the cloud's centroid, as seen from the camera.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from handviz.fitting.energies import Collision, DataToModel, Energy, ModelToData, Temporal
from handviz.fitting.energies.data_to_model import (
    FOREARM_COST_MM,
    beyond_wrist,
    nearest_distance,
)
from handviz.fitting.observation import ImageEvidence, Observation
from handviz.fitting.results import FitError, FitResult
from handviz.fitting.settings import FitSettings
from handviz.fitting.solvers import gauss_newton, hybrid_search
from handviz.fitting.solvers.hybrid import RIGID, select_diverse
from handviz.model import HandModel
from handviz.model.jacobians import ModelData, PoseBatch, model_data
from handviz.model.parameters import (
    INDEX,
    LOWER,
    N_PARAMETERS,
    UPPER,
    ParameterError,
    prepare_theta,
)

#: how far behind the visible surface the model's centre lies, on average (mm)
_DEPTH_BEHIND = 10.0
#: the swarm's wrist-position box: this far around the start's wrist (mm)
_POSITION_SPAN = 120.0


def image_evidence(depth: object, stride: int = 1) -> ImageEvidence | None:
    """The caller's segmented depth image as ImageEvidence (None stays None).

    Accepts ImageEvidence itself, or an object with ``depth`` (H, W) camera Z in mm, ``mask``
    (H, W) and ``intrinsics`` (``fx fy cx cy`` attributes or a 4-sequence), and optionally
    ``scene`` (H, W), the whole frame's depth.
    """
    if depth is None or isinstance(depth, ImageEvidence):
        return depth
    try:
        image, mask, intr = depth.depth, depth.mask, depth.intrinsics
    except AttributeError:
        raise FitError(
            "depth must be a segmented depth image with .depth, .mask and .intrinsics, "
            f"got {type(depth).__name__}"
        ) from None
    scene = getattr(depth, "scene", None)
    return ImageEvidence.from_image(image, mask, intr, stride=stride, scene=scene)


def observe(points: np.ndarray, depth: object, settings: FitSettings) -> Observation:
    return Observation.build(
        points,
        image_evidence(depth, settings.image_stride),
        max_points=settings.max_points,
        min_points=settings.min_points,
        frame_points=settings.frame_points,
        cloud_pixel_mm=settings.cloud_pixel_mm,
        seed=settings.seed,
    )


def build_energy(
    data: ModelData,
    obs: Observation,
    settings: FitSettings,
    previous: np.ndarray | None = None,
    before: np.ndarray | None = None,
    sample_stride: int = 1,
    wrist_cut: bool = True,
) -> Energy:
    """The energy of a frame. ``wrist_cut=False`` keeps forearm points: the global search must,
    or a wrong pose could hide the points it cannot explain behind its wrist."""
    cut = settings.wrist_cut_mm if wrist_cut else None
    terms = [DataToModel(obs.subset, settings.huber_mm, wrist_cut_mm=cut)]
    if settings.model_to_data_weight > 0:
        terms.append(
            ModelToData(
                data,
                obs.image,
                weight=settings.model_to_data_weight,
                margin_mm=settings.free_space_margin_mm,
                stride=sample_stride,
            )
        )
    if settings.collision_weight > 0:
        terms.append(Collision(data, settings.collision_weight, settings.collision_margin_mm))
    if previous is not None and (
        settings.temporal_pose_weight > 0 or settings.temporal_velocity_weight > 0
    ):
        terms.append(
            Temporal(
                previous, before, settings.temporal_pose_weight, settings.temporal_velocity_weight
            )
        )
    return Energy(data, terms)


def as_initial_pose(init: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
    """An initial pose as a 21-array, clamped into the ranges (a start needs not be valid)."""
    try:
        theta, _ = prepare_theta(init, clamp=True)
    except ParameterError as exc:
        raise FitError(f"initial pose: {exc}") from None
    return theta


# -- global search ----------------------------------------------------------------------------

_ANGLES = [INDEX["yaw"], INDEX["pitch"], INDEX["roll"]]
_FLEX = [INDEX[n] for n in INDEX if n.startswith(("mcp_x", "pip", "dip"))]


def _principal_orientations(
    points: np.ndarray, rng: np.random.Generator, count: int = 32, pool: int = 600
) -> np.ndarray:
    """Orientations (count, 3) inside the ranges whose finger axis (hand y) and palm normal
    (hand z) lie nearest the cloud's longest and shortest principal axes, either sign.

    Drawn from random orientations inside the ranges, so that none is clipped out of shape.
    """
    centred = points - points.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    long_axis, normal = vt[0], vt[2]
    lo, hi = LOWER[_ANGLES], UPPER[_ANGLES]
    angles = rng.uniform(lo, hi, size=(pool, 3))
    mats = Rotation.from_euler("zxy", angles[:, [2, 0, 1]], degrees=True).as_matrix()
    # |cos| of the angles between the hand's axes and the principal ones: 1 is aligned
    along = np.abs(mats[:, :, 1] @ long_axis)
    facing = np.abs(mats[:, :, 2] @ normal)
    # a flat, elongated cloud says much about both; a fist about neither
    elongation = 1.0 - sv[1] / max(sv[0], 1e-9)
    flatness = 1.0 - sv[2] / max(sv[1], 1e-9)
    score = elongation * along + flatness * facing
    return angles[np.argsort(-score)[:count]]


def _grid_orientations() -> np.ndarray:
    """A grid over the ranges of yaw, pitch and roll (about 45 degrees apart)."""
    yaw = np.array([-65.0, -22.0, 22.0, 65.0])
    pitch = np.array([20.0, 70.0, 115.0, 160.0])
    roll = np.array([-25.0, 15.0, 55.0, 95.0, 135.0, 175.0])
    return np.stack(np.meshgrid(yaw, pitch, roll, indexing="ij"), axis=-1).reshape(-1, 3)


def _finger_sets() -> np.ndarray:
    open_hand = np.zeros(N_PARAMETERS)
    half = np.zeros(N_PARAMETERS)
    half[_FLEX] = 0.4 * UPPER[_FLEX]
    half[INDEX["mcp_z_T"]] = -40.0
    return np.stack([open_hand, half])


def place_wrists(data: ModelData, thetas: np.ndarray, centroid: np.ndarray) -> np.ndarray:
    """Set each pose's wrist so that its model centre lies just behind the cloud's centroid."""
    at_origin = thetas.copy()
    at_origin[:, :3] = 0.0
    centres = PoseBatch.compute(data, at_origin).transforms[:, :, :3, 3].mean(axis=1)
    ray = centroid / max(np.linalg.norm(centroid), 1e-9)
    out = thetas.copy()
    out[:, :3] = centroid + _DEPTH_BEHIND * ray - centres
    return out


def starts_of(data: ModelData, obs: Observation, orient: np.ndarray) -> np.ndarray:
    """Starting poses (O * F, 21): each orientation (O, 3) with each finger set, the wrist
    placed behind the cloud's centroid."""
    fingers = _finger_sets()
    starts = np.repeat(fingers[None], len(orient), axis=0)  # (O, F, 21)
    starts[:, :, _ANGLES] = orient[:, None, :]
    return place_wrists(data, starts.reshape(-1, N_PARAMETERS), obs.centroid)


def global_starts(data: ModelData, obs: Observation, rng: np.random.Generator) -> np.ndarray:
    """Starting poses (N, 21) for the global search: orientations that agree with the cloud's
    principal axes, and a grid over the ranges, each with the open and the half-closed hand."""
    orient = np.concatenate([_principal_orientations(obs.points, rng), _grid_orientations()])
    return starts_of(data, obs, orient)


#: rolls of the hand about the arm's axis tried from a segmentation's arm axis (degrees)
_ARM_ROLLS = np.arange(0.0, 360.0, 20.0)


def arm_orientations(arm_axis: np.ndarray) -> np.ndarray:
    """Orientations (N, 3: yaw, pitch, roll) inside the ranges whose finger axis (hand y) is
    ``arm_axis`` (world, wrist towards the fingers), turned about it every 20 degrees."""
    y = np.asarray(arm_axis, dtype=float)
    y = y / max(np.linalg.norm(y), 1e-9)
    helper = np.array([0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    base = np.stack([x, y, np.cross(x, y)], axis=1)  # columns: the hand's x, y, z
    turns = Rotation.from_rotvec(np.deg2rad(_ARM_ROLLS)[:, None] * y[None]).as_matrix()
    roll, yaw, pitch = Rotation.from_matrix(turns @ base).as_euler("zxy", degrees=True).T
    angles = np.stack([yaw, pitch, roll], axis=1)
    inside = np.all((angles >= LOWER[_ANGLES]) & (angles <= UPPER[_ANGLES]), axis=1)
    return angles[inside]


def arm_starts(data: ModelData, obs: Observation, arm_axis: np.ndarray) -> np.ndarray:
    """Starting poses (N, 21) along the segmentation's arm axis, open and half closed."""
    return starts_of(data, obs, arm_orientations(arm_axis))


def search_box(centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The finite box of the swarm: the ranges, and the wrist within a span of ``centre``."""
    lo, hi = LOWER.copy(), UPPER.copy()
    lo[:3] = centre - _POSITION_SPAN
    hi[:3] = centre + _POSITION_SPAN
    return lo, hi


_FINGER_GROUPS = [
    [INDEX[f"mcp_x_{f}"], INDEX[f"mcp_z_{f}"], INDEX[f"{'dip' if f == 'T' else 'pip'}_{f}"]]
    for f in "TIMRL"
]
#: a finger's flexions tried afresh (fractions of their upper bounds)
_FINGER_FLEXIONS = (0.0, 0.45, 0.9)


def finger_restarts(
    energy: Energy,
    theta: np.ndarray,
    settings: FitSettings,
    iterations: int = 5,
    passes: int = 3,
    together: bool = False,
) -> tuple[np.ndarray, int]:
    """Try each finger afresh, open, half and fully flexed, the rest as found, and keep the
    best; again while that helps (a swarm settles the hand but can leave fingers in wrong
    basins, curled where they are straight). ``together``: the fingers' points hardly
    overlap, so every finger that found a better basin is also tried in one pose with the
    others (a fit from nothing may have several wrong; tracking rarely more than one)."""
    cost = float(energy.cost(theta[None])[0])
    done = 0
    n_flex = len(_FINGER_FLEXIONS)
    for _ in range(passes):
        candidates = []
        for group in _FINGER_GROUPS:
            flex = [group[0], group[2]]
            for fraction in _FINGER_FLEXIONS:
                c = theta.copy()
                c[flex] = fraction * UPPER[flex]
                candidates.append(c)
        res = gauss_newton(
            energy, np.array(candidates), LOWER, UPPER, iterations, settings.tolerance
        )
        done += res.iterations
        per_finger = res.costs.reshape(len(_FINGER_GROUPS), n_flex)
        better = per_finger.min(axis=1) < cost * (1.0 - 1e-3)
        if not better.any():
            break
        best = int(np.argmin(res.costs))
        trial, trial_cost = res.thetas[best], float(res.costs[best])
        if together and better.sum() > 1:
            combined = theta.copy()
            for g in np.flatnonzero(better):
                pick = g * n_flex + int(np.argmin(per_finger[g]))
                combined[_FINGER_GROUPS[g]] = res.thetas[pick, _FINGER_GROUPS[g]]
            both = gauss_newton(
                energy, combined[None], LOWER, UPPER, iterations, settings.tolerance
            )
            done += both.iterations
            if both.costs[0] < trial_cost:
                trial, trial_cost = both.thetas[0], float(both.costs[0])
        if trial_cost >= cost * (1.0 - 1e-3):
            break
        theta, cost = trial, trial_cost
    return theta, done


#: starts whose hand orientations differ by less than about 25 degrees share a basin
_DISTINCT_ROTATION = 2 * np.sqrt(2) * np.sin(np.deg2rad(25.0) / 2)


def rotation_features(thetas: np.ndarray) -> np.ndarray:
    """(N, 9) the palm rotations, flattened: their distance is 2 sqrt(2) sin(angle / 2)."""
    rot = Rotation.from_euler(
        "zxy", thetas[:, [INDEX["roll"], INDEX["yaw"], INDEX["pitch"]]], degrees=True
    )
    return rot.as_matrix().reshape(-1, 9)


def global_search(
    data: ModelData,
    obs: Observation,
    settings: FitSettings,
    extra_starts: np.ndarray | None = None,
    arm_axis: np.ndarray | None = None,
) -> tuple[np.ndarray, float, int, bool]:
    """The hybrid search on a sparser subset of the points, polished on the full subset.

    ``arm_axis``: the forearm's direction (world, towards the fingers) if the segmentation saw
    one; starts along it all go on past the rigid stage.

    Returns the pose, its energy (without a temporal term), iterations and convergence.
    """
    rng = np.random.default_rng(settings.seed)

    def sparser(n_points: int) -> Observation:
        stride = max(int(np.ceil(len(obs.subset) / n_points)), 1)
        return Observation(obs.points, obs.subset[::stride], obs.image)

    search_energy = build_energy(
        data, sparser(settings.search_points), settings, sample_stride=2, wrist_cut=False
    )
    rigid_energy = build_energy(
        data, sparser(settings.search_points // 2), settings, sample_stride=3, wrist_cut=False
    )
    starts = global_starts(data, obs, rng)
    if extra_starts is not None:
        starts = np.concatenate([np.atleast_2d(extra_starts), starts])
    lo, hi = search_box(starts[:, :3].mean(axis=0))
    along_arm = np.zeros(len(starts), bool)
    if arm_axis is not None:
        arm = arm_starts(data, obs, arm_axis)
        starts = np.concatenate([starts, arm])
        along_arm = np.concatenate([along_arm, np.ones(len(arm), bool)])
    # successive halving on the coarse energy: every start a rigid step or two, the better
    # part a few steps in all parameters; the right basin, with its fingers still wrong,
    # often ranks poorly after the rigid steps alone
    screen = 0
    if settings.screen_iterations and len(starts) > settings.starts:
        res = gauss_newton(
            rigid_energy,
            starts,
            lo,
            hi,
            settings.rigid_iterations,
            settings.tolerance,
            free=RIGID,
        )
        # the best by rigid cost, and every start along the arm (the fingers' axis is known
        # there, so the rigid cost says little about which roll is right)
        ranked = np.argsort(np.where(along_arm, -np.inf, res.costs))
        starts = res.thetas[ranked[: max(settings.starts, int(along_arm.sum()))]]
        res = gauss_newton(
            rigid_energy, starts, lo, hi, settings.screen_iterations, settings.tolerance
        )
        starts = res.thetas[np.argsort(res.costs)[: settings.screen_keep]]
        screen = settings.rigid_iterations + settings.screen_iterations
    found = hybrid_search(
        search_energy,
        starts,
        lo,
        hi,
        rng,
        particles=settings.particles,
        generations=settings.generations,
        steps_per_generation=settings.steps_per_generation,
        start_iterations=settings.start_iterations,
        refine_iterations=0,
        tolerance=settings.tolerance,
        features=rotation_features,
        min_distance=_DISTINCT_ROTATION,
        rigid_energy=rigid_energy,
        keep_after_rigid=settings.starts,
        rigid_iterations=0 if screen else settings.rigid_iterations,
    )
    # the swarm settles the hand but may leave fingers in wrong basins, and its winner need
    # not be the pose whose fingers, tried afresh, explain the points best: try a few
    pick = select_diverse(
        found.candidate_costs,
        rotation_features(found.candidates),
        max(settings.finger_candidates, 1),
        _DISTINCT_ROTATION,
    )
    theta, cost, more = found.theta, np.inf, 0
    for candidate in found.candidates[pick]:
        fixed, iterations = finger_restarts(search_energy, candidate, settings, together=True)
        more += iterations
        fixed_cost = float(search_energy.cost(fixed[None])[0])
        if fixed_cost < cost:
            theta, cost = fixed, fixed_cost
    energy = build_energy(data, obs, settings)
    final = gauss_newton(
        energy, theta[None], LOWER, UPPER, settings.refine_iterations, settings.tolerance
    )
    iterations = screen + found.iterations + more + final.iterations
    return final.thetas[0], float(final.costs[0]), iterations, bool(final.converged[0])


# -- results ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Residuals:
    """Distances of a frame's points to the fitted model, and which lie beyond the wrist."""

    distance: np.ndarray  # (P,) mm, absolute
    forearm: np.ndarray  # (P,) bool

    @property
    def hand(self) -> np.ndarray:
        """The distances of the points on the hand side of the wrist (what is reported)."""
        return self.distance[~self.forearm] if (~self.forearm).any() else self.distance

    def for_checks(self) -> np.ndarray:
        """Every point, those beyond the wrist counted at the forearm's cost: a wrong pose
        cannot look good by putting points behind its wrist."""
        return np.where(self.forearm, FOREARM_COST_MM, self.distance)


def residual_stats(
    data: ModelData, theta: np.ndarray, points: np.ndarray, wrist_cut_mm: float | None = None
) -> Residuals:
    """The distances of the points to the model in pose ``theta``."""
    batch = PoseBatch.compute(data, theta[None])
    dist = np.abs(nearest_distance(batch, points)[0])
    if wrist_cut_mm is None:
        return Residuals(dist, np.zeros(len(dist), bool))
    return Residuals(dist, beyond_wrist(batch, points, wrist_cut_mm)[0])


def is_failure(residuals: Residuals, settings: FitSettings) -> bool:
    """A fit that explains the points badly: mean residual or share of far points too high."""
    d = residuals.for_checks()
    return bool(
        d.mean() > settings.failure_residual_mm
        or (d > settings.outlier_mm).mean() > settings.failure_outlier_share
    )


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
    res = residuals or residual_stats(data, theta, obs.points, settings.wrist_cut_mm)
    dist = res.hand
    joints = PoseBatch.compute(data, theta[None]).joints()[0]
    return FitResult(
        theta=theta,
        joints=joints,
        residual_mean_mm=float(dist.mean()),
        residual_median_mm=float(np.median(dist)),
        iterations=int(iterations),
        time_ms=(time.perf_counter() - started) * 1e3,
        converged=bool(solver_converged and not is_failure(res, settings)),
        scale=data.scale,
        recovered=recovered,
        energy=float(energy),
        extra={"forearm_points": int(res.forearm.sum())},
    )


def fit_frame(
    points: np.ndarray,
    model: HandModel,
    *,
    depth: object = None,
    init: Mapping[str, float] | Sequence[float] | np.ndarray | None = None,
    settings: FitSettings | None = None,
) -> FitResult:
    """Fit the 21 parameters to one frame's points (P, 3), world mm.

    ``depth``: the segmented depth image with intrinsics (for the model-to-data term); without
    it the term uses an image made from the points. ``init``: a starting pose (mapping or 21
    values); None searches globally. Raises FitError for an empty or tiny point cloud.
    """
    started = time.perf_counter()
    settings = settings or FitSettings()
    data = model_data(model)
    obs = observe(points, depth, settings)
    if init is not None:
        theta0 = as_initial_pose(init)
        energy = build_energy(data, obs, settings)
        res = gauss_newton(
            energy, theta0[None], LOWER, UPPER, settings.refine_iterations, settings.tolerance
        )
        theta, cost, iters, conv = res.thetas[0], res.costs[0], res.iterations, res.converged[0]
    else:
        arm_axis = getattr(depth, "arm_axis", None)
        theta, cost, iters, conv = global_search(data, obs, settings, arm_axis=arm_axis)
    return make_result(
        data,
        theta,
        obs,
        settings,
        iterations=iters,
        started=started,
        solver_converged=bool(conv),
        energy=float(cost),
    )
