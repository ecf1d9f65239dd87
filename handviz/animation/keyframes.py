"""Keyframe animations of the hand: full poses at times, and every pose between them.

An :class:`Animation` is its keys (each a full pose, the 21 parameters, at a time in seconds),
the frame rate it is played and exported at, and the hand's side. It starts at t = 0 and lasts
until its last key (:attr:`Animation.duration`). Sampling at any times (N at once) gives poses
inside every range:

* the palm's orientation turns by spherical linear interpolation (slerp) between the two
  neighbouring keys, the short way round: SciPy's ``Slerp`` turns by the rotation vector of the
  relative rotation, at most 180 degrees, so a key's quaternion and its negative (the same
  rotation) give the same path. The rotation is then written back as the seed's Euler angles
  inside their ranges (``orientation.palm_angles_batch``): exact where the orientation is
  reachable, else the reachable orientation nearest to it;
* the wrist position and the 15 finger angles follow a piecewise cubic Hermite interpolant with
  shape-preserving slopes (SciPy's ``PchipInterpolator``): smooth (C1) and through every key,
  and between two keys it runs monotonically from one to the other, so it never leaves the
  interval of their two values. Values between keys inside a range stay inside it; a natural or
  Catmull-Rom spline would overshoot (a finger closing from 0 to 90 degrees and holding there
  would bend past 90 first).

Before the first key the pose is the first key's, after the last the last key's; at a key's
time it is that key's pose exactly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from functools import cached_property

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.spatial.transform import Slerp

from handviz.model.hand import SIDES, Side
from handviz.model.orientation import palm_angles_batch, palm_rotation
from handviz.model.parameters import (
    FINGER_ANGLES,
    LOWER,
    N_PARAMETERS,
    ORIENTATION,
    POSITION,
    UPPER,
    ParameterError,
    as_theta_array,
    check_theta,
)

#: a pose as any boundary takes it: name-keyed, 21 numbers in the seed's order, or a preset's name
PoseLike = Mapping[str, float] | Sequence[float] | np.ndarray | str

DEFAULT_FPS = 30.0
# the parameters that follow the cubic: the wrist position and the finger angles
_CUBIC = np.r_[np.arange(N_PARAMETERS)[POSITION], np.arange(N_PARAMETERS)[FINGER_ANGLES]]


class AnimationError(ValueError):
    """An animation that cannot be used. Names the key (its index as given, and its time) and
    the problem; ``key`` is that index (None for the animation as a whole)."""

    def __init__(self, message: str, key: int | None = None):
        super().__init__(message)
        self.key = key


def key_label(index: int, t: object = None) -> str:
    """How an error names a key: ``key 2 (t = 0.5 s)``."""
    if isinstance(t, int | float) and not isinstance(t, bool) and math.isfinite(t):
        return f"key {index} (t = {t:g} s)"
    return f"key {index}"


def _key_time(index: int, t: object) -> float:
    if isinstance(t, bool) or not isinstance(t, int | float | np.integer | np.floating):
        raise AnimationError(
            f"{key_label(index)}: its time must be a number of seconds, got "
            f"{type(t).__name__} {t!r}",
            index,
        )
    if not (math.isfinite(t) and t >= 0):
        raise AnimationError(
            f"{key_label(index)}: its time must be finite and >= 0 s, got {t!r}", index
        )
    return float(t)


def _key_theta(index: int, t: float, theta: PoseLike) -> np.ndarray:
    try:
        arr = as_theta_array(theta)
        check_theta(arr)
    except ParameterError as exc:
        raise AnimationError(f"{key_label(index, t)}: {exc}", index) from None
    return arr


def check_fps(fps: object) -> float:
    """The frame rate as a float; an :class:`AnimationError` unless a positive finite number."""
    ok = isinstance(fps, int | float | np.integer | np.floating) and not isinstance(fps, bool)
    if not (ok and math.isfinite(fps) and fps > 0):
        raise AnimationError(f"fps must be a positive number of frames per second, got {fps!r}")
    return float(fps)


def check_side(side: object) -> Side:
    if side not in SIDES:
        raise AnimationError(f"side must be one of {', '.join(map(repr, SIDES))}, got {side!r}")
    return side  # type: ignore[return-value]


class Animation:
    """Keys (poses at times), a frame rate and a side; immutable (edits return a new one).

    ``times`` are seconds (finite, >= 0, distinct; in any order, the keys are kept sorted),
    ``thetas`` one pose per time in any shape a pose is taken in (a name-keyed mapping with
    missing names 0, 21 numbers in the seed's order, a preset's name; or a (K, 21) array), each
    inside the ranges. A bad key raises :class:`AnimationError` naming it by its index as
    given and its time.
    """

    def __init__(
        self,
        times: Sequence[float] | np.ndarray,
        thetas: Sequence[PoseLike] | np.ndarray,
        fps: float = DEFAULT_FPS,
        side: Side = "right",
    ):
        times, thetas = list(times), list(thetas)
        if not times:
            raise AnimationError("an animation needs at least one key, it has none")
        if len(times) != len(thetas):
            raise AnimationError(f"{len(times)} key times but {len(thetas)} poses")
        t = np.array([_key_time(i, v) for i, v in enumerate(times)])
        th = np.array([_key_theta(i, t[i], v) for i, v in enumerate(thetas)])
        self.fps = check_fps(fps)
        self.side = check_side(side)
        order = np.argsort(t, kind="stable")
        same = np.flatnonzero(np.diff(t[order]) == 0)
        if same.size:
            a, b = sorted(int(order[k]) for k in (same[0], same[0] + 1))
            raise AnimationError(
                f"keys {a} and {b} are both at t = {t[a]:g} s; two keys cannot share a time", b
            )
        self._times, self._thetas = t[order], th[order]
        self._times.setflags(write=False)
        self._thetas.setflags(write=False)

    # -- the keys ------------------------------------------------------------------------------
    @property
    def times(self) -> np.ndarray:
        """The keys' times (K,), seconds, increasing (read-only)."""
        return self._times

    @property
    def thetas(self) -> np.ndarray:
        """The keys' poses (K, 21) in the seed's order (read-only)."""
        return self._thetas

    def __len__(self) -> int:
        return len(self._times)

    @property
    def duration(self) -> float:
        """Seconds from 0 to the last key."""
        return float(self._times[-1])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Animation):
            return NotImplemented
        return (
            self.fps == other.fps
            and self.side == other.side
            and np.array_equal(self._times, other._times)
            and np.array_equal(self._thetas, other._thetas)
        )

    __hash__ = None  # type: ignore[assignment]  (equal by value, and not hashable like arrays)

    def __repr__(self) -> str:
        return (
            f"Animation({len(self)} keys over {self.duration:g} s, {self.fps:g} fps, {self.side})"
        )

    def with_key(self, t: float, theta: PoseLike) -> Animation:
        """A copy with a key at ``t`` (replacing the key already there, if any)."""
        t = _key_time(len(self), t)
        keep = self._times != t
        return Animation([*self._times[keep], t], [*self._thetas[keep], theta], self.fps, self.side)

    def without_key(self, index: int) -> Animation:
        """A copy without the key at ``index`` (in time order); the last key cannot go."""
        if not -len(self) <= index < len(self):
            raise AnimationError(f"no key {index}: the animation has {len(self)}", index)
        if len(self) == 1:
            raise AnimationError("the only key cannot be removed: an animation needs one", index)
        keep = np.arange(len(self)) != index % len(self)
        return Animation(self._times[keep], self._thetas[keep], self.fps, self.side)

    def with_settings(self, fps: float | None = None, side: Side | None = None) -> Animation:
        """A copy with another frame rate or side (the same keys)."""
        return Animation(
            self._times,
            self._thetas,
            self.fps if fps is None else fps,
            self.side if side is None else side,
        )

    # -- sampling ------------------------------------------------------------------------------
    def frame_times(self) -> np.ndarray:
        """The frames' times (n,) at ``fps`` from 0 to the duration: ``k / fps`` for
        ``k = 0 .. floor(duration * fps)``."""
        n = math.floor(self.duration * self.fps + 1e-9) + 1
        return np.arange(n) / self.fps

    def frames(self) -> np.ndarray:
        """The poses (n, 21) at :meth:`frame_times`."""
        return self.sample(self.frame_times())

    def sample(self, times: float | Sequence[float] | np.ndarray) -> np.ndarray:
        """The poses at ``times`` (seconds, any shape): an array of shape ``times.shape + (21,)``
        (one pose (21,) for one time), every value inside its range."""
        t = np.asarray(times, dtype=float)
        if not np.isfinite(t).all():
            raise ValueError("sampling times must be finite seconds")
        flat = np.clip(t.reshape(-1), self._times[0], self._times[-1])
        out = np.empty((flat.size, N_PARAMETERS))
        if len(self) == 1:
            out[:] = self._thetas[0]
        else:
            out[:, _CUBIC] = self._cubic(flat)
            out[:, ORIENTATION] = palm_angles_batch(self._slerp(flat))[0]
        # at a key's time the key itself: its own Euler angles even where two sets of angles in
        # range give its rotation (yaw = +-90), and no rounding
        k = np.minimum(np.searchsorted(self._times, flat), len(self) - 1)
        at_key = self._times[k] == flat
        out[at_key] = self._thetas[k[at_key]]
        # the interpolants stay inside; this only removes rounding at a bound
        np.clip(out, LOWER, UPPER, out=out)
        return out.reshape(*t.shape, N_PARAMETERS)

    @cached_property
    def _cubic(self) -> PchipInterpolator:
        return PchipInterpolator(self._times, self._thetas[:, _CUBIC], axis=0, extrapolate=False)

    @cached_property
    def _slerp(self) -> Slerp:
        return Slerp(self._times, palm_rotation(*self._thetas[:, ORIENTATION].T))
