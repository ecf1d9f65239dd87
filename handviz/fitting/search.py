"""The global search: starting poses, the hybrid search from them, and finger restarts.

The global search starts from sensible guesses: the hand's orientation from the principal axes
of the cloud (fingers along the longest, palm normal along the shortest, each sign), plus a
coarse grid of orientations inside the ranges, each with the fingers open and half closed and the
wrist placed so that the model sits just behind the cloud's centroid, as seen from the camera.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from handviz.fitting.energies import Energy, build_energy
from handviz.fitting.observation import Observation
from handviz.fitting.solvers import gauss_newton, hybrid_search
from handviz.fitting.solvers.hybrid import RIGID, select_diverse
from handviz.model.jacobians import ModelData, PoseBatch
from handviz.model.parameters import INDEX, LOWER, N_PARAMETERS, UPPER

if TYPE_CHECKING:
    from handviz.fitting.settings import FitSettings

#: how far behind the visible surface the model's centre lies, on average (mm)
_DEPTH_BEHIND = 10.0
#: the swarm's wrist-position box: this far around the start's wrist (mm)
_POSITION_SPAN = 120.0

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
