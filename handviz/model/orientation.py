"""The palm's orientation: the seed's Euler angles to a rotation and back, inside their ranges.

The palm turns by ``G = Ry(pitch) Rx(yaw) Rz(roll)`` (spec section 2: the static z-x-y order,
SciPy's ``Rotation.from_euler("zxy", [roll, yaw, pitch])``). Not every rotation has angles
inside the ranges (yaw -90..90, pitch 0..180, roll -45..180): :func:`palm_angles` gives the
exact angles where they exist and otherwise the reachable orientation nearest to the one asked
(the smallest rotation between them), which is what a user dragging the palm, or an animation
between two keys, should get.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize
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
    roll, yaw, pitch = rotations.as_euler("zxy", degrees=True).reshape(-1, 3).T
    # the z-x-y decomposition has two solutions (yaw, pitch, roll) and
    # (180 - yaw, pitch + 180, roll + 180); either may be the one inside the ranges
    first = _wrapped(np.stack([yaw, pitch, roll], axis=-1))
    second = _wrapped(np.stack([180.0 - yaw, pitch + 180.0, roll + 180.0], axis=-1))
    first_ok = np.all(first <= _HI + _TOLERANCE, axis=-1)
    second_ok = np.all(second <= _HI + _TOLERANCE, axis=-1)
    angles = np.where(first_ok[:, None], first, second)
    return np.minimum(angles, _HI), first_ok | second_ok


def palm_angles(rotation: Rotation | np.ndarray) -> tuple[np.ndarray, float]:
    """The angles (yaw, pitch, roll, degrees, inside their ranges) of the reachable palm
    orientation nearest to ``rotation`` (a SciPy Rotation or a 3x3 matrix), and the angle in
    degrees between the two (0 where the orientation is reachable)."""
    if not isinstance(rotation, Rotation):
        rotation = Rotation.from_matrix(np.asarray(rotation, dtype=float))
    exact, reachable = _exact(rotation)
    if reachable[0]:
        return exact[0], 0.0

    def gap(angles: np.ndarray) -> float:
        return float((palm_rotation(*angles).inv() * rotation).magnitude())

    # the nearest point of the box: from the box's corners and centre, and from the clipped
    # solutions, a bounded local search; keep the best
    roll, yaw, pitch = rotation.as_euler("zxy", degrees=True)
    starts = [np.clip(_wrapped([yaw, pitch, roll]), _LO, _HI)]
    starts.append(np.clip(_wrapped([180.0 - yaw, pitch + 180.0, roll + 180.0]), _LO, _HI))
    starts += [np.array([y, p, r], dtype=float) for y in (-90, 0, 90) for p in (0, 90, 180)
               for r in (-45, 60, 180)]  # fmt: skip
    starts = sorted(starts, key=gap)[:4]
    best = None
    for x0 in starts:
        res = minimize(gap, x0, method="L-BFGS-B", bounds=list(zip(_LO, _HI, strict=True)))
        if best is None or res.fun < best.fun:
            best = res
    return np.clip(best.x, _LO, _HI), float(np.degrees(best.fun))


def palm_angles_batch(rotations: Rotation) -> tuple[np.ndarray, np.ndarray]:
    """:func:`palm_angles` of a stack of N rotations: angles (N, 3) and gaps (N,) in degrees.

    The reachable ones are converted at once; each unreachable one takes a bounded search
    (a few hundred milliseconds here), so a batch costs what its unreachable rotations cost.
    """
    angles, reachable = _exact(rotations)
    gaps = np.zeros(len(angles))
    for i in np.flatnonzero(~reachable):
        angles[i], gaps[i] = palm_angles(rotations[int(i)])
    return angles, gaps
