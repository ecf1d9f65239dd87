"""The palm's orientation: the seed's Euler angles to a rotation and back, inside their ranges.

The palm turns by ``G = Ry(pitch) Rx(yaw) Rz(roll)`` (spec section 2: the static z-x-y order,
SciPy's ``Rotation.from_euler("zxy", [roll, yaw, pitch])``). Not every rotation has angles
inside the ranges (yaw -90..90, pitch 0..180, roll -45..180): :func:`palm_angles` gives the
exact angles where they exist and otherwise the reachable orientation nearest to the one asked
(the smallest rotation between them), which is what a user dragging the palm, or an animation
between two keys, should get.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from handviz.model.parameters import INDEX, LOWER, ORIENTATION, UPPER

_LO, _HI = LOWER[ORIENTATION], UPPER[ORIENTATION]  # yaw, pitch, roll
_YPR = [INDEX["yaw"], INDEX["pitch"], INDEX["roll"]]
assert _YPR == list(range(ORIENTATION.start, ORIENTATION.stop))


def palm_rotation(
    yaw: float | np.ndarray, pitch: float | np.ndarray, roll: float | np.ndarray
) -> Rotation:
    """The palm's rotation G = Ry(pitch) Rx(yaw) Rz(roll) of angles in degrees (numbers, or
    arrays of one shape (N,) for a stack of N rotations)."""
    return Rotation.from_euler("zxy", np.stack([roll, yaw, pitch], axis=-1), degrees=True)


# degrees: the decomposition's rounding at a bound (pitch 0 comes back as -1e-15 or so) is inside
_TOLERANCE = 1e-6


def _wrapped(angles: np.ndarray) -> np.ndarray:
    """Angles (yaw, pitch, roll) moved by whole turns into [lower, lower + 360), where a lower
    bound missed by rounding stays at the bound."""
    shifted = np.mod(np.asarray(angles, dtype=float) - _LO + _TOLERANCE, 360.0) - _TOLERANCE
    return _LO + np.maximum(shifted, 0.0)


def _exact(rotations: Rotation) -> tuple[np.ndarray, np.ndarray]:
    """The angles (N, 3) of rotations (a stack of N) where they are inside the ranges, and which
    (N,) are."""
    with warnings.catch_warnings():  # at yaw +-90 either solution is one of the two below
        warnings.filterwarnings("ignore", "Gimbal lock detected", UserWarning)
        roll, yaw, pitch = rotations.as_euler("zxy", degrees=True).reshape(-1, 3).T
    # the z-x-y decomposition has two solutions (yaw, pitch, roll) and
    # (180 - yaw, pitch + 180, roll + 180); either may be the one inside the ranges
    first = _wrapped(np.stack([yaw, pitch, roll], axis=-1))
    second = _wrapped(np.stack([180.0 - yaw, pitch + 180.0, roll + 180.0], axis=-1))
    first_ok = np.all(first <= _HI + _TOLERANCE, axis=-1)
    second_ok = np.all(second <= _HI + _TOLERANCE, axis=-1)
    angles = np.where(first_ok[:, None], first, second)
    return np.minimum(angles, _HI), first_ok | second_ok


def exact_palm_angles(rotation: Rotation) -> np.ndarray | None:
    """The angles (yaw, pitch, roll) inside the ranges that give ``rotation`` exactly, or
    None where it is not reachable (no search for the nearest)."""
    angles, reachable = _exact(Rotation.concatenate([rotation]))
    return angles[0] if reachable[0] else None


def palm_angles(rotation: Rotation | np.ndarray) -> tuple[np.ndarray, float]:
    """The angles (yaw, pitch, roll, degrees, inside their ranges) of the reachable palm
    orientation nearest to ``rotation`` (a SciPy Rotation or a 3x3 matrix), and the angle in
    degrees between the two (0 where the orientation is reachable)."""
    if not isinstance(rotation, Rotation):
        rotation = Rotation.from_matrix(np.asarray(rotation, dtype=float))
    angles, gaps = palm_angles_batch(Rotation.concatenate([rotation]))
    return angles[0], float(gaps[0])


def palm_angles_batch(rotations: Rotation) -> tuple[np.ndarray, np.ndarray]:
    """:func:`palm_angles` of a stack of N rotations at once: angles (N, 3) and gaps (N,)."""
    angles, reachable = _exact(rotations)
    gaps = np.zeros(len(angles))
    if not reachable.all():
        far = rotations[~reachable]
        angles[~reachable] = _nearest(far.as_quat().reshape(-1, 4)[:, [3, 0, 1, 2]])
        gaps[~reachable] = np.degrees(
            (palm_rotation(*angles[~reachable].T).inv() * far).magnitude()
        )
    return angles, gaps


# -- the nearest reachable orientation ----------------------------------------------------------
# An unreachable rotation's nearest reachable one has angles on a face of the box of ranges: away
# from yaw = +-90 (the box's faces) the angles map a neighbourhood onto a neighbourhood, so no
# inner point is nearest. On a face one angle is fixed, and with the half-angles a, b of the
# other two the dot of the quaternion with the target's is bilinear, u(a)^T M v(b) with
# u(a) = (cos a, sin a): for each a the best b is in closed form; a is taken on a grid, then by
# golden-section search around the grid's best. Quaternions here are (w, x, y, z).

_HALF_LO, _HALF_HI = np.radians(_LO) / 2, np.radians(_HI) / 2
_AXIS = (1, 2, 3)  # yaw turns about x, pitch about y, roll about z (components of w, x, y, z)
_PRODUCT = (1, 0, 2)  # G = Ry(pitch) Rx(yaw) Rz(roll): the angles in the product's order
_BASIS = np.eye(4)  # 1, i, j, k
_GRID_STEPS = 400
_GOLDEN_STEPS = 60


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of quaternions (..., 4)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def _best_half_angle(a: np.ndarray, b: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The phi in [lo, hi] (narrower than pi) that maximises |a cos(phi) + b sin(phi)|."""
    peak = np.arctan2(b, a)
    peak = peak + np.pi * np.round(((lo + hi) / 2 - peak) / np.pi)  # the peak nearest the middle
    at_lo = np.abs(a * np.cos(lo) + b * np.sin(lo)) >= np.abs(a * np.cos(hi) + b * np.sin(hi))
    return np.where((peak >= lo) & (peak <= hi), peak, np.where(at_lo, lo, hi))


def _face(targets: np.ndarray, fixed: int, half: float) -> tuple[np.ndarray, int, int]:
    """M (N, 2, 2) of the face where angle ``fixed`` (0 yaw, 1 pitch, 2 roll) has the half-angle
    ``half``, and the free angles (a, b) in the product's order."""
    a, b = (k for k in _PRODUCT if k != fixed)
    turn = np.zeros(4)
    turn[0], turn[_AXIS[fixed]] = np.cos(half), np.sin(half)
    m = np.empty((len(targets), 2, 2))
    for i in range(2):
        for j in range(2):
            factor = {fixed: turn, a: _BASIS[_AXIS[a] * i], b: _BASIS[_AXIS[b] * j]}
            q = _qmul(_qmul(factor[_PRODUCT[0]], factor[_PRODUCT[1]]), factor[_PRODUCT[2]])
            m[:, i, j] = targets @ q
    return m, a, b


def _on_face(m: np.ndarray, alpha: np.ndarray, b: int) -> tuple[np.ndarray, np.ndarray]:
    """For half-angles ``alpha`` (N, S) of the face's first free angle: the best half-angle of
    the second and the |dot| there, each (N, S)."""
    w = np.einsum("nsi,nij->nsj", np.stack([np.cos(alpha), np.sin(alpha)], axis=-1), m)
    beta = _best_half_angle(w[..., 0], w[..., 1], _HALF_LO[b], _HALF_HI[b])
    return beta, np.abs(w[..., 0] * np.cos(beta) + w[..., 1] * np.sin(beta))


def _nearest(targets: np.ndarray) -> np.ndarray:
    """The angles (N, 3), degrees, nearest to unreachable target quaternions (N, 4)."""
    n = len(targets)
    best, best_dot = np.zeros((n, 3)), np.full(n, -1.0)
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    for fixed in range(3):
        for half in (_HALF_LO[fixed], _HALF_HI[fixed]):
            m, a, b = _face(targets, fixed, half)
            grid = np.linspace(_HALF_LO[a], _HALF_HI[a], _GRID_STEPS)
            k = np.argmax(_on_face(m, np.broadcast_to(grid, (n, len(grid))), b)[1], axis=1)
            step = grid[1] - grid[0]
            lo = np.maximum(grid[k] - step, _HALF_LO[a])
            hi = np.minimum(grid[k] + step, _HALF_HI[a])
            for _ in range(_GOLDEN_STEPS):
                c, d = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
                dots = _on_face(m, np.stack([c, d], axis=-1), b)[1]
                keep_left = dots[:, 0] >= dots[:, 1]
                hi, lo = np.where(keep_left, d, hi), np.where(keep_left, lo, c)
            alpha = (lo + hi) / 2
            beta, dot = (v[:, 0] for v in _on_face(m, alpha[:, None], b))
            better = dot > best_dot
            best[better, fixed], best[better, a], best[better, b] = (
                half,
                alpha[better],
                beta[better],
            )
            best_dot[better] = dot[better]
    return np.clip(np.degrees(2.0 * best), _LO, _HI)
