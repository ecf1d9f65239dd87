"""The global search: starting poses, the hybrid search from them, and finger restarts.

The global search starts from sensible guesses: the hand's orientation from the principal axes
of the cloud (fingers along the longest, palm normal along the shortest, each sign), plus a
coarse grid of orientations inside the ranges, each with the fingers open and half closed and the
wrist placed so that the model sits just behind the cloud's centroid, as seen from the camera.
The hybrid (:mod:`handviz.fitting.solvers.hybrid`) screens them and runs the swarm; a few of its
best distinct particles then try each finger afresh, and the best is polished on the full energy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from handviz.fitting.energies import Energy, build_energy
from handviz.fitting.knobs import Knobs
from handviz.fitting.observation import Observation
from handviz.fitting.solvers import gauss_newton, hybrid_search
from handviz.fitting.solvers.hybrid import select_diverse
from handviz.model.jacobians import ModelData, PoseBatch
from handviz.model.parameters import INDEX, LOWER, N_PARAMETERS, UPPER

if TYPE_CHECKING:
    from handviz.fitting.settings import FitSettings


@dataclass(frozen=True)
class SearchSettings(Knobs):
    """The global search's starting poses, energies and finger restarts."""

    SIGNED = ("grid_yaw", "grid_roll", "half_closed_mcp_z_T")

    #: the search measures data-to-model on this many of the subset's points (its screening on
    #: half as many), and model-to-data on every sample_stride-th sample (coarse_sample_stride)
    search_points: int = 140
    sample_stride: int = 2
    coarse_sample_stride: int = 3
    #: orientations that agree best with the cloud's principal axes, of a pool of random ones
    principal_orientations: int = 32
    orientation_pool: int = 600
    #: the grid of orientations over the ranges (degrees, about 45 apart)
    grid_yaw: tuple[float, ...] = (-65.0, -22.0, 22.0, 65.0)
    grid_pitch: tuple[float, ...] = (20.0, 70.0, 115.0, 160.0)
    grid_roll: tuple[float, ...] = (-25.0, 15.0, 55.0, 95.0, 135.0, 175.0)
    #: from a segmentation's arm axis: the hand turned about it in steps of this (degrees)
    arm_roll_step_deg: float = 20.0
    #: every orientation with the fingers open and half closed: flexions at this fraction of
    #: their upper bounds, the thumb's abduction (degrees)
    half_closed_flexion: float = 0.4
    half_closed_mcp_z_T: float = -40.0
    #: the model's centre lies this far behind the visible surface, on average (mm)
    depth_behind_mm: float = 10.0
    #: the swarm's wrist-position box: this far around the starts' mean wrist (mm)
    position_span_mm: float = 120.0
    #: starts whose hand orientations differ by less than this share a basin (degrees)
    distinct_rotation_deg: float = 25.0
    #: this many of the swarm's best distinct particles try each finger afresh; the best wins
    finger_candidates: int = 4
    #: a finger tried afresh: its flexions at these fractions of their upper bounds, this many
    #: Gauss-Newton iterations, again while the best lowers the energy by restart_gain (a
    #: fraction), at most restart_passes times
    restart_flexions: tuple[float, ...] = (0.0, 0.45, 0.9)
    restart_iterations: int = 5
    restart_passes: int = 3
    restart_gain: float = 1e-3

    def check(self) -> None:
        for name in ("half_closed_flexion", "restart_flexions"):
            value = getattr(self, name)
            if not all(0.0 <= v <= 1.0 for v in np.atleast_1d(value)):
                self.fail(name, f"must be fractions of the upper bounds (0 to 1), got {value}")
        if self.arm_roll_step_deg <= 0:
            self.fail("arm_roll_step_deg", f"must be positive, got {self.arm_roll_step_deg}")

    @property
    def min_rotation_distance(self) -> float:
        """``distinct_rotation_deg`` as a distance of :func:`rotation_features`."""
        return 2 * np.sqrt(2) * np.sin(np.deg2rad(self.distinct_rotation_deg) / 2)


_ANGLES = [INDEX["yaw"], INDEX["pitch"], INDEX["roll"]]
_FLEX = [INDEX[n] for n in INDEX if n.startswith(("mcp_x", "pip", "dip"))]


def _principal_orientations(
    points: np.ndarray, rng: np.random.Generator, settings: SearchSettings
) -> np.ndarray:
    """Orientations (count, 3) inside the ranges whose finger axis (hand y) and palm normal
    (hand z) lie nearest the cloud's longest and shortest principal axes, either sign.

    Drawn from random orientations inside the ranges, so that none is clipped out of shape.
    """
    centred = points - points.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    long_axis, normal = vt[0], vt[2]
    lo, hi = LOWER[_ANGLES], UPPER[_ANGLES]
    angles = rng.uniform(lo, hi, size=(settings.orientation_pool, 3))
    mats = Rotation.from_euler("zxy", angles[:, [2, 0, 1]], degrees=True).as_matrix()
    # |cos| of the angles between the hand's axes and the principal ones: 1 is aligned
    along = np.abs(mats[:, :, 1] @ long_axis)
    facing = np.abs(mats[:, :, 2] @ normal)
    # a flat, elongated cloud says much about both; a fist about neither
    elongation = 1.0 - sv[1] / max(sv[0], 1e-9)
    flatness = 1.0 - sv[2] / max(sv[1], 1e-9)
    score = elongation * along + flatness * facing
    return angles[np.argsort(-score)[: settings.principal_orientations]]


def _grid_orientations(settings: SearchSettings) -> np.ndarray:
    """The grid over the ranges of yaw, pitch and roll."""
    axes = [np.array(a) for a in (settings.grid_yaw, settings.grid_pitch, settings.grid_roll)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _finger_sets(settings: SearchSettings) -> np.ndarray:
    open_hand = np.zeros(N_PARAMETERS)
    half = np.zeros(N_PARAMETERS)
    half[_FLEX] = settings.half_closed_flexion * UPPER[_FLEX]
    half[INDEX["mcp_z_T"]] = settings.half_closed_mcp_z_T
    return np.stack([open_hand, half])


def place_wrists(
    data: ModelData, thetas: np.ndarray, centroid: np.ndarray, settings: SearchSettings
) -> np.ndarray:
    """Set each pose's wrist so that its model centre lies just behind the cloud's centroid."""
    at_origin = thetas.copy()
    at_origin[:, :3] = 0.0
    centres = PoseBatch.compute(data, at_origin).transforms[:, :, :3, 3].mean(axis=1)
    ray = centroid / max(np.linalg.norm(centroid), 1e-9)
    out = thetas.copy()
    out[:, :3] = centroid + settings.depth_behind_mm * ray - centres
    return out


def starts_of(
    data: ModelData, obs: Observation, orient: np.ndarray, settings: SearchSettings
) -> np.ndarray:
    """Starting poses (O * F, 21): each orientation (O, 3) with each finger set, the wrist
    placed behind the cloud's centroid."""
    fingers = _finger_sets(settings)
    starts = np.repeat(fingers[None], len(orient), axis=0)  # (O, F, 21)
    starts[:, :, _ANGLES] = orient[:, None, :]
    return place_wrists(data, starts.reshape(-1, N_PARAMETERS), obs.centroid, settings)


def global_starts(
    data: ModelData, obs: Observation, rng: np.random.Generator, settings: SearchSettings
) -> np.ndarray:
    """Starting poses (N, 21) for the global search: orientations that agree with the cloud's
    principal axes, and a grid over the ranges, each with the open and the half-closed hand."""
    orient = np.concatenate(
        [_principal_orientations(obs.points, rng, settings), _grid_orientations(settings)]
    )
    return starts_of(data, obs, orient, settings)


def arm_orientations(arm_axis: np.ndarray, settings: SearchSettings | None = None) -> np.ndarray:
    """Orientations (N, 3: yaw, pitch, roll) inside the ranges whose finger axis (hand y) is
    ``arm_axis`` (world, wrist towards the fingers), turned about it every
    ``settings.arm_roll_step_deg``."""
    settings = settings or SearchSettings()
    y = np.asarray(arm_axis, dtype=float)
    y = y / max(np.linalg.norm(y), 1e-9)
    helper = np.array([0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    base = np.stack([x, y, np.cross(x, y)], axis=1)  # columns: the hand's x, y, z
    rolls = np.deg2rad(np.arange(0.0, 360.0, settings.arm_roll_step_deg))
    turns = Rotation.from_rotvec(rolls[:, None] * y[None]).as_matrix()
    roll, yaw, pitch = Rotation.from_matrix(turns @ base).as_euler("zxy", degrees=True).T
    angles = np.stack([yaw, pitch, roll], axis=1)
    inside = np.all((angles >= LOWER[_ANGLES]) & (angles <= UPPER[_ANGLES]), axis=1)
    return angles[inside]


def arm_starts(
    data: ModelData, obs: Observation, arm_axis: np.ndarray, settings: SearchSettings
) -> np.ndarray:
    """Starting poses (N, 21) along the segmentation's arm axis, open and half closed."""
    return starts_of(data, obs, arm_orientations(arm_axis, settings), settings)


def search_box(centre: np.ndarray, settings: SearchSettings) -> tuple[np.ndarray, np.ndarray]:
    """The finite box of the swarm: the ranges, and the wrist within a span of ``centre``."""
    lo, hi = LOWER.copy(), UPPER.copy()
    lo[:3] = centre - settings.position_span_mm
    hi[:3] = centre + settings.position_span_mm
    return lo, hi


_FINGER_GROUPS = [
    [INDEX[f"mcp_x_{f}"], INDEX[f"mcp_z_{f}"], INDEX[f"{'dip' if f == 'T' else 'pip'}_{f}"]]
    for f in "TIMRL"
]


def finger_restarts(
    energy: Energy, theta: np.ndarray, settings: FitSettings, together: bool = False
) -> tuple[np.ndarray, int]:
    """Try each finger afresh, open, half and fully flexed, the rest as found, and keep the
    best; again while that helps (a swarm settles the hand but can leave fingers in wrong
    basins, curled where they are straight). ``together``: the fingers' points hardly
    overlap, so every finger that found a better basin is also tried in one pose with the
    others (a fit from nothing may have several wrong; tracking rarely more than one).

    Returns the pose and the Gauss-Newton iterations performed."""
    s, solver = settings.search, settings.least_squares
    keep = 1.0 - s.restart_gain  # a candidate must lower the cost below this fraction
    cost = float(energy.cost(theta[None])[0])
    done = 0
    n_flex = len(s.restart_flexions)
    for _ in range(s.restart_passes):
        candidates = []
        for group in _FINGER_GROUPS:
            flex = [group[0], group[2]]
            for fraction in s.restart_flexions:
                c = theta.copy()
                c[flex] = fraction * UPPER[flex]
                candidates.append(c)
        res = gauss_newton(
            energy, np.array(candidates), LOWER, UPPER, solver, iterations=s.restart_iterations
        )
        done += res.iterations
        per_finger = res.costs.reshape(len(_FINGER_GROUPS), n_flex)
        better = per_finger.min(axis=1) < cost * keep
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
                energy, combined[None], LOWER, UPPER, solver, iterations=s.restart_iterations
            )
            done += both.iterations
            if both.costs[0] < trial_cost:
                trial, trial_cost = both.thetas[0], float(both.costs[0])
        if trial_cost >= cost * keep:
            break
        theta, cost = trial, trial_cost
    return theta, done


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
    one; starts along it all go on past the rigid stage (the fingers' axis is known there, so
    the rigid cost says little about which roll is right).

    Returns the pose, its energy (without a temporal term), the Gauss-Newton iterations
    performed and convergence.
    """
    s = settings.search
    rng = np.random.default_rng(settings.seed)

    def sparser(n_points: int) -> Observation:
        stride = max(int(np.ceil(len(obs.subset) / n_points)), 1)
        return Observation(obs.points, obs.subset[::stride], obs.image)

    search_energy = build_energy(
        data, sparser(s.search_points), settings, sample_stride=s.sample_stride, wrist_cut=False
    )
    coarse_energy = build_energy(
        data,
        sparser(s.search_points // 2),
        settings,
        sample_stride=s.coarse_sample_stride,
        wrist_cut=False,
    )
    starts = global_starts(data, obs, rng, s)
    if extra_starts is not None:
        starts = np.concatenate([np.atleast_2d(extra_starts), starts])
    lo, hi = search_box(starts[:, :3].mean(axis=0), s)
    along_arm = np.zeros(len(starts), bool)
    if arm_axis is not None:
        arm = arm_starts(data, obs, arm_axis, s)
        starts = np.concatenate([starts, arm])
        along_arm = np.concatenate([along_arm, np.ones(len(arm), bool)])
    found = hybrid_search(
        search_energy,
        starts,
        lo,
        hi,
        rng,
        settings.hybrid,
        settings.swarm,
        settings.least_squares,
        coarse_energy=coarse_energy,
        keep=along_arm,
        features=rotation_features,
        min_distance=s.min_rotation_distance,
    )
    # the swarm settles the hand but may leave fingers in wrong basins, and its winner need
    # not be the pose whose fingers, tried afresh, explain the points best: try a few
    pick = select_diverse(
        found.candidate_costs,
        rotation_features(found.candidates),
        max(s.finger_candidates, 1),
        s.min_rotation_distance,
    )
    theta, cost, more = found.theta, np.inf, 0
    for candidate in found.candidates[pick]:
        fixed, iterations = finger_restarts(search_energy, candidate, settings, together=True)
        more += iterations
        fixed_cost = float(search_energy.cost(fixed[None])[0])
        if fixed_cost < cost:
            theta, cost = fixed, fixed_cost
    energy = build_energy(data, obs, settings)
    final = gauss_newton(energy, theta[None], LOWER, UPPER, settings.least_squares)
    iterations = found.iterations + more + final.iterations
    return final.thetas[0], float(final.costs[0]), iterations, bool(final.converged[0])
