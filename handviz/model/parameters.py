"""The 21 pose parameters of the seed, in its order, with units and ranges.

A pose crosses every boundary of the project in one shape: the 21 values in this order, degrees
and mm, or the same values keyed by name. This module converts between the two, checks values
against the documented ranges and clamps them. The DIP coupling of the four fingers lives here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Parameter:
    """One pose parameter: its seed name, unit, range (``None`` = unbounded) and meaning."""

    name: str
    unit: str
    min: float | None
    max: float | None
    meaning: str
    group: str

    @property
    def range_text(self) -> str:
        lo = "-inf" if self.min is None else f"{self.min:g}"
        hi = "inf" if self.max is None else f"{self.max:g}"
        return f"[{lo}, {hi}] {self.unit}"


def _finger(f: str, label: str, mcp_x: float, mcp_z: tuple[float, float], third: str) -> list:
    third_max = 90.0 if f == "T" else 120.0
    third_meaning = "IP flexion" if f == "T" else "PIP flexion"
    return [
        Parameter(f"mcp_x_{f}", "deg", 0.0, mcp_x, f"{label} MCP flexion", label),
        Parameter(f"mcp_z_{f}", "deg", mcp_z[0], mcp_z[1], f"{label} MCP abduction", label),
        Parameter(f"{third}_{f}", "deg", 0.0, third_max, f"{label} {third_meaning}", label),
    ]


PARAMETERS: tuple[Parameter, ...] = tuple(
    [
        Parameter("x", "mm", None, None, "wrist position x (world)", "wrist position"),
        Parameter("y", "mm", None, None, "wrist position y (world)", "wrist position"),
        Parameter("z", "mm", None, None, "wrist position z (world)", "wrist position"),
        Parameter(
            "yaw", "deg", -90.0, 90.0, "global rotation about the wrist x axis", "wrist rotation"
        ),
        Parameter(
            "pitch", "deg", 0.0, 180.0, "global rotation about the wrist y axis", "wrist rotation"
        ),
        Parameter(
            "roll", "deg", -45.0, 180.0, "global rotation about the wrist z axis", "wrist rotation"
        ),
    ]
    + _finger("T", "thumb", 90.0, (-90.0, 0.0), "dip")
    + _finger("I", "index", 90.0, (-30.0, 0.0), "pip")
    + _finger("M", "middle", 95.0, (-5.0, 5.0), "pip")
    + _finger("R", "ring", 95.0, (0.0, 25.0), "pip")
    + _finger("L", "little", 95.0, (0.0, 30.0), "pip")
)

PARAMETER_NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETERS)
N_PARAMETERS = len(PARAMETERS)
INDEX: dict[str, int] = {name: i for i, name in enumerate(PARAMETER_NAMES)}

#: Lower and upper bounds as arrays in the seed's order (+-inf where unbounded).
LOWER = np.array([-np.inf if p.min is None else p.min for p in PARAMETERS])
UPPER = np.array([np.inf if p.max is None else p.max for p in PARAMETERS])
# The same with the largest float for unbounded ends: one comparison then also rejects inf and NaN.
_LO_CHECK = np.where(np.isfinite(LOWER), LOWER, -np.finfo(float).max)
_HI_CHECK = np.where(np.isfinite(UPPER), UPPER, np.finfo(float).max)

FINGERS: tuple[str, ...] = ("T", "I", "M", "R", "L")
#: Fingers whose DIP follows the PIP (the thumb's IP is a parameter of its own).
COUPLED_FINGERS: tuple[str, ...] = ("I", "M", "R", "L")
#: The seed's kinematic constraint: DIP flexion = 2/3 of PIP flexion for I, M, R, L.
DIP_PER_PIP = 2.0 / 3.0


def dip_from_pip(pip: float | np.ndarray) -> float | np.ndarray:
    """The derived DIP flexion (degrees) of an index, middle, ring or little finger."""
    return DIP_PER_PIP * pip


class ParameterError(ValueError):
    """A pose value that cannot be used; names the parameter, the value and the rule broken."""

    def __init__(self, message: str, parameter: str | None = None, value: object = None):
        super().__init__(message)
        self.parameter = parameter
        self.value = value


def _as_float(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ParameterError(
            f"parameter '{name}' must be a number, got {type(value).__name__} {value!r}",
            name,
            value,
        )
    return float(value)


def theta_from_mapping(mapping: Mapping[str, object]) -> np.ndarray:
    """A name-keyed pose as a 21-array in the seed's order; missing names are 0."""
    unknown = [k for k in mapping if k not in INDEX]
    if unknown:
        raise ParameterError(
            f"unknown parameter name(s) {', '.join(map(repr, unknown))}; "
            f"the 21 names are: {', '.join(PARAMETER_NAMES)}",
            unknown[0],
        )
    theta = np.zeros(N_PARAMETERS)
    for name, value in mapping.items():
        theta[INDEX[name]] = _as_float(name, value)
    return theta


def theta_to_mapping(theta: Sequence[float] | np.ndarray) -> dict[str, float]:
    """A 21-array in the seed's order as a name-keyed dict of floats."""
    arr = as_theta_array(theta)
    return {name: float(v) for name, v in zip(PARAMETER_NAMES, arr, strict=True)}


def as_theta_array(theta: Mapping[str, object] | Sequence[float] | np.ndarray) -> np.ndarray:
    """Either pose shape (mapping or length-21 sequence) as a float 21-array; no range check."""
    if isinstance(theta, Mapping):
        return theta_from_mapping(theta)
    if isinstance(theta, str | bytes):
        raise ParameterError(f"a pose must be a mapping or 21 numbers, got a string {theta!r}")
    if not isinstance(theta, np.ndarray):
        theta = list(theta)
        for name, v in zip(PARAMETER_NAMES, theta, strict=False):
            _as_float(name, v)
    try:
        arr = np.asarray(theta, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"a pose must be 21 numbers: {exc}") from None
    if arr.shape != (N_PARAMETERS,):
        raise ParameterError(
            f"a pose must have {N_PARAMETERS} values in the seed's order "
            f"({', '.join(PARAMETER_NAMES)}), got shape {arr.shape}"
        )
    return arr


def _violation(name: str, value: float, row: int | None = None) -> ParameterError:
    p = PARAMETERS[INDEX[name]]
    where = "" if row is None else f" (pose {row})"
    if not math.isfinite(value):
        return ParameterError(
            f"parameter '{name}'{where} is {value}, it must be finite; range {p.range_text}",
            name,
            value,
        )
    return ParameterError(
        f"parameter '{name}'{where} = {value:g} {p.unit} is out of its range {p.range_text}",
        name,
        value,
    )


def check_theta(theta: np.ndarray) -> None:
    """Raise ParameterError for the first value (or pose, for an (N, 21) array) not allowed."""
    arr = np.asarray(theta, dtype=float)
    ok = (arr >= _LO_CHECK) & (arr <= _HI_CHECK)  # False for NaN and +-inf too
    if ok.all():
        return
    bad = ~ok
    if arr.ndim == 1:
        i = int(np.argmax(bad))
        raise _violation(PARAMETER_NAMES[i], float(arr[i]))
    row, i = (int(k) for k in np.argwhere(bad)[0])
    raise _violation(PARAMETER_NAMES[i], float(arr[row, i]), row)


def clamp_theta(theta: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Clamp into the ranges; returns the clamped copy and the names that were changed.

    Not-finite values are not clamped (there is no nearest valid value): they raise.
    For an (N, 21) array the names are those clamped in any pose.
    """
    arr = np.asarray(theta, dtype=float)
    if not np.isfinite(arr).all():
        check_theta(arr)  # raises with the name of the first not-finite value
    clamped = np.clip(arr, LOWER, UPPER)
    changed = clamped != arr
    if arr.ndim > 1:
        changed = changed.reshape(-1, N_PARAMETERS).any(axis=0)
    return clamped, [PARAMETER_NAMES[i] for i in np.flatnonzero(changed)]


def prepare_theta(
    theta: Mapping[str, object] | Sequence[float] | np.ndarray, clamp: bool = False
) -> tuple[np.ndarray, list[str]]:
    """Convert, then check or clamp: the one entry point used before forward kinematics."""
    arr = as_theta_array(theta)
    if clamp:
        return clamp_theta(arr)
    check_theta(arr)
    return arr, []


def prepare_thetas(thetas: np.ndarray | Sequence, clamp: bool = False) -> tuple[np.ndarray, list]:
    """The batch form of :func:`prepare_theta` for an (N, 21) array."""
    try:
        arr = np.asarray(thetas, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"poses must be an (N, 21) array of numbers: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != N_PARAMETERS:
        raise ParameterError(f"poses must be an (N, {N_PARAMETERS}) array, got shape {arr.shape}")
    if clamp:
        return clamp_theta(arr)
    check_theta(arr)
    return arr, []
