"""Inverse kinematics: the pose, inside the ranges, whose joints come nearest to given positions.

:func:`solve_ik` takes targets for any of the 20 joints (``JOINT_NAMES``, the wrist included) in
world millimetres and a start pose, and moves only the free parameters: by default the fingers
that carry the targets (a target on ``I_tip`` or ``I_dip`` frees ``mcp_x_I``, ``mcp_z_I``,
``pip_I``; the DIP follows 2/3 of the PIP as everywhere), the palm's six (x, y, z, yaw, pitch,
roll) for a target on the wrist, and, with ``move_hand=True``, the palm too whenever the fingers
alone cannot reach. A finger's MCP joint is fixed to the palm: only moving the hand moves it.

Method: damped least squares (Levenberg-Marquardt) inside the box of the ranges, on the analytic
Jacobian tables (:mod:`handviz.model.jacobians`; the iteration is compiled,
:mod:`handviz.model.ik_kernels`). Parameters on a bound that the descent pushes outwards are
held there, and steps are clipped into the box, so no pose ever leaves the ranges. The damping
is a scaled identity: a degree weighs like the arc it gives at the end of a ``_LEVER_MM`` lever,
a millimetre of wrist translation like itself; no step moves more than ``_MAX_STEP_MM`` so
measured. Where the full Hessian (J^T J plus the residuals times the joints' exact second
derivatives) is positive definite the step is Newton's, else Gauss-Newton's: a target out of
reach leaves a large residual, where Gauss-Newton alone converges slowly.

Far starts: the box makes local minima. A path from a far start can end against a bound where
every descent points out of the box; a target out of reach has minima on several faces (behind
the finger: curled towards it, or stretched straight); and a palm turned the wrong way is a poor
start for every finger. So when the first solve, from the start pose, does not reach every
target, the solver ranks a grid of finger poses that includes the bounds (and, when the palm's
orientation is free, a grid of palm orientations) by how near they already put the targets,
solves again from the best few, and keeps the best result; the start pose's wins ties, so a
drag stays continuous. Unreachable targets thus end at the best reach the free parameters allow
(a finger then points at its target).

Left hands: the tables are the right hand's. A left hand posed with theta is the right hand
posed with theta mirrored about the wrist's plane x = theta.x (spec, "Left hands"); mirrored
about the start's wrist instead, the left problem is the right problem with the targets mirrored
(``x -> 2 x0 - x``) and the wrist's x mapped by the same ``x -> 2 x0 - x``.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from handviz.model.fingers import FINGER_TABLE, JOINT_NAMES, finger_of
from handviz.model.jacobians import kernel_constants
from handviz.model.kinematics import chain_constants, joint_positions, rot_x, rot_y, rot_z
from handviz.model.parameters import (
    INDEX,
    LOWER,
    N_PARAMETERS,
    ORIENTATION,
    PARAMETER_NAMES,
    PARAMETERS,
    POSITION,
    UPPER,
    ParameterError,
    as_theta_array,
    check_theta,
    theta_to_mapping,
)

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

    from handviz.model.hand import HandModel

#: A degree of any angle weighs, in the damping, like the motion it gives at this lever (mm).
_LEVER_MM = 50.0
#: The longest step of one iteration, in mm of motion (a degree at the lever counts as its arc).
_MAX_STEP_MM = 20.0
#: The palm's six parameters (x, y, z, yaw, pitch, roll).
PALM_PARAMETERS: tuple[str, ...] = PARAMETER_NAMES[POSITION] + PARAMETER_NAMES[ORIENTATION]
_PALM = np.array([INDEX[name] for name in PALM_PARAMETERS])
_ANGLES = np.array([p.unit == "deg" for p in PARAMETERS])
_JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}
#: Finger poses the restarts rank, as fractions of each range (the same for all three).
_SEED_FRACTIONS = (0.0, 0.5, 1.0)
#: Palm orientations the restarts rank when the orientation is free (degrees).
_YAWS, _PITCHES, _ROLLS = (-60, 0, 60), (20, 90, 160), (-20, 70, 160)
#: How many of the ranked starts are solved, at most, after the start pose: with the palm fixed
#: (a finger's seeds), and with its orientation free (palm orientations; the first that reaches
#: ends the search, so the larger number costs only where the first ones fail).
_FINGER_RESTARTS, _PALM_RESTARTS = 4, 8
#: A restart replaces the start pose's solution only if it comes nearer by this much (mm).
_BETTER_MM = 1e-4


class IKError(ValueError):
    """Targets or weights that cannot be solved for; names the joint (and coordinate)."""

    def __init__(self, message: str, joint: str | None = None):
        super().__init__(message)
        self.joint = joint


@dataclass(frozen=True)
class IKResult:
    """What :func:`solve_ik` found.

    ``theta``: the pose (21 values in the seed's order, degrees and mm, inside the ranges).
    ``reach``: per target joint, its distance in mm from its target in that pose (by the
    model's forward kinematics). ``positions``: where those joints are. ``iterations``: the
    Levenberg-Marquardt iterations performed in all, over every start and stage. ``converged``:
    the solve that gave ``theta`` stopped because every target was within ``tolerance`` or at a
    stationary point inside the box (no step brings the targets nearer; for unreachable targets
    the best reach), not because it ran out of iterations. ``free``: the parameters that were
    allowed to move (with ``move_hand``, the palm's if it was needed). ``starts``: the starts
    solved from (1 when the start pose sufficed).
    """

    theta: np.ndarray
    reach: dict[str, float]
    positions: dict[str, np.ndarray]
    iterations: int
    converged: bool
    free: tuple[str, ...]
    starts: int
    tolerance: float

    @property
    def reached(self) -> bool:
        """Whether every target is within ``tolerance`` (mm)."""
        return all(d <= self.tolerance for d in self.reach.values())

    @property
    def theta_dict(self) -> dict[str, float]:
        return theta_to_mapping(self.theta)

    def as_dict(self) -> dict:
        """JSON-ready: the pose by name, reach and positions per joint, and the counters."""
        return {
            "theta": self.theta_dict,
            "reach": dict(self.reach),
            "positions": {name: p.tolist() for name, p in self.positions.items()},
            "reached": self.reached,
            "iterations": self.iterations,
            "converged": self.converged,
            "free": list(self.free),
            "starts": self.starts,
            "tolerance": self.tolerance,
        }


# -- input ---------------------------------------------------------------------------------------


def _targets(targets: Mapping[str, Sequence[float]]) -> tuple[tuple[str, ...], np.ndarray]:
    if not isinstance(targets, Mapping):
        raise IKError(
            f"targets must map joint names to (x, y, z) positions in mm, "
            f"got {type(targets).__name__}"
        )
    if not targets:
        raise IKError("no targets: give at least one joint and its (x, y, z) position in mm")
    names, points = [], []
    for name, value in targets.items():
        if name not in _JOINT_INDEX:
            raise IKError(
                f"unknown joint {name!r}; the {len(JOINT_NAMES)} joints are: "
                f"{', '.join(JOINT_NAMES)}",
                str(name),
            )
        points.append(_point(value, f"target of {name!r}", name))
        names.append(name)
    return tuple(names), np.array(points)


def _point(value: object, what: str, joint: str) -> np.ndarray:
    """Three finite coordinates (mm) as an array, or an IKError naming ``what`` and the axis."""
    try:
        point = None if isinstance(value, str | bytes) else np.array(value, dtype=float)
    except (TypeError, ValueError):
        point = None
    if point is None or point.shape != (3,):
        raise IKError(f"{what} must be 3 numbers (x, y, z) in mm, got {value!r}", joint)
    for axis, v in zip("xyz", point, strict=True):
        if not math.isfinite(v):
            raise IKError(f"{what} has {axis} = {v}; coordinates must be finite (mm)", joint)
    return point


def _sqrt_weights(weights: Mapping[str, float] | None, names: tuple[str, ...]) -> np.ndarray:
    if weights is None:
        return np.ones(len(names))
    if not isinstance(weights, Mapping):
        raise IKError(
            f"weights must map target joint names to numbers, got {type(weights).__name__}"
        )
    for name, w in weights.items():
        if name not in names:
            raise IKError(f"weight given for {name!r}, which has no target", str(name))
        if isinstance(w, bool) or not isinstance(w, int | float | np.integer | np.floating):
            raise IKError(f"weight of {name!r} must be a number, got {w!r}", name)
        if not (math.isfinite(w) and w > 0):
            raise IKError(f"weight of {name!r} must be positive and finite, got {w}", name)
    return np.sqrt([float(weights.get(name, 1.0)) for name in names])


def default_free(joints: Iterable[str]) -> tuple[str, ...]:
    """The parameters a solve for targets on ``joints`` moves by default: the three of each
    finger that carries one, and the palm's six for the wrist; in the seed's order."""
    free = set()
    for name in joints:
        finger = finger_of(name)
        free.update(PALM_PARAMETERS if finger is None else finger.parameters)
    return tuple(name for name in PARAMETER_NAMES if name in free)


def _free_mask(free: Iterable[str] | None, names: tuple[str, ...]) -> np.ndarray:
    if free is None:
        free = default_free(names)
    elif (
        isinstance(free, str | bytes) or not isinstance(free, Iterable) or isinstance(free, Mapping)
    ):
        raise ParameterError(f"free must be a list of parameter names, got {free!r}")
    mask = np.zeros(N_PARAMETERS, bool)
    for name in free:
        if name not in INDEX:
            raise ParameterError(
                f"unknown parameter {name!r} in free; the {N_PARAMETERS} names are: "
                f"{', '.join(PARAMETER_NAMES)}",
                str(name),
            )
        mask[INDEX[name]] = True
    if not mask.any():
        raise ParameterError("free is empty: no parameter may move")
    return mask


def _start(theta0, what: str = "start pose") -> np.ndarray:
    theta = as_theta_array(theta0).copy()
    try:
        check_theta(theta)
    except ParameterError as exc:
        raise ParameterError(f"{what}: {exc}", exc.parameter, exc.value) from None
    return theta


# -- the solver ----------------------------------------------------------------------------------


class _Hand:
    """What the solver needs of one hand's geometry, computed once per model object."""

    def __init__(self, model: HandModel):
        self.k = chain_constants(model.geometry)
        self.kin = kernel_constants(self.k)
        lever = _LEVER_MM * model.geometry.scale
        self.damping = np.where(_ANGLES, (math.pi / 180.0 * lever) ** 2, 1.0)
        self.max_step = _MAX_STEP_MM * model.geometry.scale
        grid = np.array(np.meshgrid(*[_SEED_FRACTIONS] * 3, indexing="ij")).reshape(3, -1).T
        #: (S, 21) the seed grid: every finger on the same fractions of its three ranges
        self.seeds = np.zeros((len(grid), N_PARAMETERS))
        #: (5, 21) each finger's three parameters
        self.finger_masks = np.zeros((len(FINGER_TABLE), N_PARAMETERS), bool)
        for f, finger in enumerate(FINGER_TABLE):
            for k, name in enumerate(finger.parameters):
                c = INDEX[name]
                self.seeds[:, c] = LOWER[c] + grid[:, k] * (UPPER[c] - LOWER[c])
                self.finger_masks[f, c] = True


_HANDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _hand(model: HandModel) -> _Hand:
    hand = _HANDS.get(model)
    if hand is None:
        hand = _HANDS[model] = _Hand(model)
    return hand


@dataclass
class _Problem:
    hand: _Hand
    joints: np.ndarray  # (K,) JOINT_NAMES indices
    targets: np.ndarray  # (K, 3) right-hand targets
    sqrt_w: np.ndarray  # (K,)
    tolerance: float
    max_iterations: int
    restarts: bool
    iterations: int = 0
    starts: int = 0

    def solve(self, thetas: np.ndarray, columns: np.ndarray, rows: np.ndarray) -> tuple:
        """Solve from each row of ``thetas`` (in place) for the targets ``rows``, moving
        ``columns``, until one start reaches them; each start's status and final cost (+inf
        for starts not run). Counts the iterations and starts."""
        from handviz.model.ik_kernels import solve_starts

        b = thetas.shape[0]
        iterations, status, costs = np.empty(b, np.int64), np.empty(b, np.int64), np.empty(b)
        solve_starts(
            thetas, columns, LOWER, UPPER, self.hand.damping[columns], self.joints[rows],
            self.targets[rows], self.sqrt_w[rows], self.tolerance, self.max_iterations,
            self.hand.max_step, self.hand.kin, True, iterations, status, costs,
        )  # fmt: skip
        ran = np.isfinite(costs)
        self.iterations += int(iterations.sum())
        self.starts += int(ran.sum())
        return status, costs

    def group(self, theta: np.ndarray, columns: np.ndarray, rows: np.ndarray) -> int:
        """Solve for the targets ``rows`` moving ``columns`` from ``theta`` (in place), with
        restarts if that does not reach; returns the status of the solve kept."""
        from handviz.model.ik_kernels import REACHED

        first = theta[None].copy()
        status, costs = self.solve(first, columns, rows)
        if status[0] == REACHED or not self.restarts:
            theta[:] = first[0]
            return int(status[0])
        starts = self.ranked_starts(theta, columns, rows)
        more_status, more_costs = self.solve(starts, columns, rows)
        best = int(np.argmin(more_costs))
        if math.sqrt(more_costs[best]) < math.sqrt(costs[0]) - _BETTER_MM:
            theta[:] = starts[best]
            return int(more_status[best])
        theta[:] = first[0]
        return int(status[0])

    def ranked_starts(self, theta: np.ndarray, columns: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Starts for a restart, best first (``_FINGER_RESTARTS`` or ``_PALM_RESTARTS``).

        Each finger with targets takes poses of the seed grid over its free parameters (the
        others as in ``theta``). With the palm fixed, the k-th start puts each such finger on
        its k-th nearest seed. With the palm's orientation free, the palm also goes through a
        grid of orientations (at the wrist's target, if it has one and x, y, z are free), each
        with every finger on its nearest seed there, ranked by the total cost."""
        free = np.zeros(N_PARAMETERS, bool)
        free[columns] = True
        joints, targets, w2 = self.joints[rows], self.targets[rows], self.sqrt_w[rows] ** 2
        owner = np.array([_finger_index(JOINT_NAMES[j], free) for j in joints])
        fingers = [f for f in range(len(FINGER_TABLE)) if (owner == f).any()]
        seeds = np.where(free, self.hand.seeds, theta)  # (S, 21)
        if not free[ORIENTATION].any():
            world = joint_positions(seeds, self.hand.k)[:, joints]  # (S, K, 3)
            cost = ((world - targets) ** 2).sum(-1) * w2  # (S, K)
            out = np.repeat(theta[None], _FINGER_RESTARTS, axis=0)
            for f in fingers:
                order = np.argsort(cost[:, owner == f].sum(1))[:_FINGER_RESTARTS]
                cols = free & self.hand.finger_masks[f]
                out[: len(order), cols] = seeds[order][:, cols]
            return out
        grids = [
            values if free[ORIENTATION][k] else (theta[ORIENTATION][k],)
            for k, values in enumerate((_YAWS, _PITCHES, _ROLLS))
        ]
        angles = np.array(np.meshgrid(*grids, indexing="ij"), float).reshape(3, -1).T
        palms = np.repeat(theta[None], len(angles), axis=0)  # (C, 21)
        palms[:, ORIENTATION] = angles
        wrist = np.flatnonzero(joints == _JOINT_INDEX["wrist"])
        if len(wrist) and free[POSITION].all():
            palms[:, POSITION] = targets[wrist[0]]
        seeds[:, _PALM] = 0.0  # the joints in the palm's frame
        local = joint_positions(seeds, self.hand.k)[:, joints]  # (S, K, 3)
        yaw, pitch, roll = np.deg2rad(angles).T
        turn = (rot_y(pitch) @ rot_x(yaw) @ rot_z(roll))[:, :3, :3]  # G = T5 T6 T7, (C, 3, 3)
        world = np.einsum("cij,skj->cski", turn, local) + palms[:, None, None, POSITION]
        cost = (((world - targets) ** 2).sum(-1) * w2).transpose(0, 2, 1)  # (C, K, S)
        total = cost[:, owner < 0, 0].sum(1)  # targets no free finger moves
        choice = np.zeros((len(palms), len(FINGER_TABLE)), int)
        for f in fingers:
            per_seed = cost[:, owner == f].sum(1)  # (C, S)
            choice[:, f] = per_seed.argmin(1)
            total += per_seed.min(1)
        order = np.argsort(total)[:_PALM_RESTARTS]
        out = palms[order]
        for f in fingers:
            cols = free & self.hand.finger_masks[f]
            out[:, cols] = seeds[choice[order, f]][:, cols]
        return out


def _finger_index(joint: str, free: np.ndarray) -> int:
    """The index of the finger carrying ``joint`` if any of its parameters is free, else -1."""
    finger = finger_of(joint)
    if finger is None or not any(free[INDEX[n]] for n in finger.parameters):
        return -1
    return FINGER_TABLE.index(finger)


def _solve_right(problem: _Problem, theta: np.ndarray, free: np.ndarray) -> int:
    """Solve in place; returns the status of the solve kept (the worst over the groups)."""
    from handviz.model.ik_kernels import LIMIT, REACHED, STATIONARY

    rows_all = np.arange(len(problem.joints))
    if free[_PALM].any():
        return problem.group(theta, np.flatnonzero(free), rows_all)
    # the palm fixed: every finger is a problem of its own (at most three parameters)
    statuses = []
    owner = np.array([_finger_index(JOINT_NAMES[j], free) for j in problem.joints])
    for f, finger in enumerate(FINGER_TABLE):
        rows = np.flatnonzero(owner == f)
        if len(rows):
            columns = np.array([INDEX[n] for n in finger.parameters if free[INDEX[n]]])
            statuses.append(problem.group(theta, columns, rows))
    if not statuses:  # nothing free moves a target
        return STATIONARY
    if LIMIT in statuses:
        return LIMIT
    return REACHED if all(s == REACHED for s in statuses) else STATIONARY


def solve_ik(
    model: HandModel,
    targets: Mapping[str, Sequence[float]],
    theta0,
    weights: Mapping[str, float] | None = None,
    free: Iterable[str] | None = None,
    move_hand: bool = False,
    *,
    tolerance: float = 0.01,
    max_iterations: int = 100,
    restarts: bool = True,
) -> IKResult:
    """A pose inside the ranges whose joints reach ``targets`` (or come nearest), from ``theta0``.

    ``targets``: joint name (``JOINT_NAMES``) -> world position (x, y, z) in mm. ``theta0``: the
    start pose (any pose shape: 21 values, a name-keyed mapping, a preset's name); it must lie
    inside the ranges. ``weights``: joint name -> positive weight of its target (default 1).
    ``free``: the names of the parameters that may move (default :func:`default_free` of the
    targets); all others keep their values exactly. ``move_hand``: if the free parameters
    cannot reach every target, free the palm's six as well and solve again from there.
    ``tolerance``: mm; a target is reached (and the solver stops) within it. ``max_iterations``:
    per start. ``restarts``: whether to try ranked starts when the start pose does not reach.

    Raises :class:`IKError` for bad targets or weights (naming the joint and coordinate) and
    :class:`~handviz.model.parameters.ParameterError` for a bad start pose or ``free`` (naming
    the parameter); both are ValueErrors.
    """
    names, points = _targets(targets)
    sqrt_w = _sqrt_weights(weights, names)
    mask = _free_mask(free, names)
    theta = _start(theta0)
    number = int | float | np.integer | np.floating
    if (
        isinstance(tolerance, bool)
        or not isinstance(tolerance, number)
        or not (math.isfinite(tolerance) and tolerance > 0)
    ):
        raise ValueError(f"tolerance must be a positive, finite number of mm, got {tolerance!r}")
    if (
        isinstance(max_iterations, bool)
        or not isinstance(max_iterations, int)
        or max_iterations < 1
    ):
        raise ValueError(f"max_iterations must be a positive integer, got {max_iterations!r}")
    x0 = theta[0]
    right_targets = points.copy()
    if model.is_left:
        right_targets[:, 0] = 2.0 * x0 - right_targets[:, 0]
    problem = _Problem(
        _hand(model), np.array([_JOINT_INDEX[n] for n in names]), right_targets, sqrt_w,
        float(tolerance), max_iterations, bool(restarts),
    )  # fmt: skip
    status = _solve_right(problem, theta, mask)
    from handviz.model.ik_kernels import LIMIT, REACHED

    if move_hand and status != REACHED and not mask[_PALM].all():
        mask[_PALM] = True
        status = _solve_right(problem, theta, mask)
    if model.is_left:
        theta[0] = 2.0 * x0 - theta[0]
    pose = model.forward(theta)
    positions = {n: pose.joint_array[_JOINT_INDEX[n]].copy() for n in names}
    reach = {n: float(np.linalg.norm(positions[n] - p)) for n, p in zip(names, points, strict=True)}
    return IKResult(
        theta=theta,
        reach=reach,
        positions=positions,
        iterations=problem.iterations,
        converged=status != LIMIT,
        free=tuple(PARAMETER_NAMES[i] for i in np.flatnonzero(mask)),
        starts=problem.starts,
        tolerance=float(tolerance),
    )


# -- the palm from a world rotation --------------------------------------------------------------


class PalmPlacement(NamedTuple):
    """What :func:`place_palm` set: the pose, and how far (degrees) its palm's orientation is
    from the one asked (0 where that orientation is inside the ranges)."""

    theta: np.ndarray
    gap_deg: float


def place_palm(
    model: HandModel,
    theta,
    rotation: Rotation | np.ndarray | None = None,
    position: Sequence[float] | None = None,
) -> PalmPlacement:
    """The pose ``theta`` with its palm turned to ``rotation`` and its wrist moved to
    ``position``; the fingers keep their angles.

    ``rotation``: the palm frame's world orientation, as ``model.forward(theta).frames["palm"]``
    holds it (a SciPy Rotation or a 3x3 matrix; from a viewer's quaternion,
    ``Rotation.from_quat(wxyz, scalar_first=True)``). An orientation outside the ranges goes to
    the nearest reachable one (:func:`handviz.model.orientation.palm_angles`). For a left hand
    the frame is the left palm's (``S G S``). ``position``: the wrist's world position (x, y,
    z) in mm, the same for both sides. ``None`` leaves either as it is.
    """
    from scipy.spatial.transform import Rotation

    from handviz.model.orientation import palm_angles

    out = _start(theta, "pose")
    gap = 0.0
    if rotation is not None:
        if not isinstance(rotation, Rotation):
            try:
                matrix = np.array(rotation, dtype=float)
            except (TypeError, ValueError):
                matrix = np.empty(0)
            if matrix.shape != (3, 3) or not np.isfinite(matrix).all():
                raise ValueError(
                    f"rotation must be a 3x3 matrix of finite numbers, got {rotation!r}"
                )
            if (
                not np.allclose(matrix @ matrix.T, np.eye(3), atol=1e-6)
                or np.linalg.det(matrix) < 0
            ):
                raise ValueError("rotation must be a proper rotation matrix (orthonormal, det +1)")
            rotation = Rotation.from_matrix(matrix)
        if model.is_left:  # the left palm's frame is S G S (spec, "Left hands")
            mirror = np.diag([-1.0, 1.0, 1.0])
            rotation = Rotation.from_matrix(mirror @ rotation.as_matrix() @ mirror)
        angles, gap = palm_angles(rotation)
        out[ORIENTATION] = angles
    if position is not None:
        wrist = _point(position, "position", "wrist")
        out[POSITION] = wrist
    return PalmPlacement(out, float(gap))
