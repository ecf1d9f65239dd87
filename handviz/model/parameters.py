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

from handviz.model.fingers import COUPLED_FINGERS, FINGERS  # noqa: F401 (re-exported)


@dataclass(frozen=True)
class Parameter:
    """One pose parameter: its seed name and symbol, unit, range (``None`` = unbounded)."""

    name: str
    #: the seed's symbol (LaTeX, as printed in its section 4.2.3.1)
    symbol: str
    unit: str
    min: float | None
    max: float | None
    group: str
    meaning: str

    @property
    def range_text(self) -> str:
        lo = "-inf" if self.min is None else f"{self.min:g}"
        hi = "inf" if self.max is None else f"{self.max:g}"
        return f"[{lo}, {hi}] {self.unit}"


_ = None  # unbounded
P = Parameter
#: The 21 parameters in the seed's order; ranges from its Table 4-1 (spec section 1). The
#: thumb's third parameter is its IP flexion, which the seed calls ``dip_T``.
PARAMETERS: tuple[Parameter, ...] = (
    # name, the seed's symbol, unit, min, max, group, meaning
    P("x",       r"x",        "mm",  _,     _,     "wrist position", "wrist position x (world)"),
    P("y",       r"y",        "mm",  _,     _,     "wrist position", "wrist position y (world)"),
    P("z",       r"z",        "mm",  _,     _,     "wrist position", "wrist position z (world)"),
    P("yaw",     r"yaw",      "deg", -90.0, 90.0,  "wrist rotation", "palm rotation about wrist x"),
    P("pitch",   r"pitch",    "deg", 0.0,   180.0, "wrist rotation", "palm rotation about wrist y"),
    P("roll",    r"roll",     "deg", -45.0, 180.0, "wrist rotation", "palm rotation about wrist z"),
    P("mcp_x_T", r"mcp\_x_T", "deg", 0.0,   90.0,  "thumb",          "thumb MCP flexion"),
    P("mcp_z_T", r"mcp\_z_T", "deg", -90.0, 0.0,   "thumb",          "thumb MCP abduction"),
    P("dip_T",   r"dip_T",    "deg", 0.0,   90.0,  "thumb",          "thumb IP flexion"),
    P("mcp_x_I", r"mcp\_x_I", "deg", 0.0,   90.0,  "index",          "index MCP flexion"),
    P("mcp_z_I", r"mcp\_z_I", "deg", -30.0, 0.0,   "index",          "index MCP abduction"),
    P("pip_I",   r"pip_I",    "deg", 0.0,   120.0, "index",          "index PIP flexion"),
    P("mcp_x_M", r"mcp\_x_M", "deg", 0.0,   95.0,  "middle",         "middle MCP flexion"),
    P("mcp_z_M", r"mcp\_z_M", "deg", -5.0,  5.0,   "middle",         "middle MCP abduction"),
    P("pip_M",   r"pip_M",    "deg", 0.0,   120.0, "middle",         "middle PIP flexion"),
    P("mcp_x_R", r"mcp\_x_R", "deg", 0.0,   95.0,  "ring",           "ring MCP flexion"),
    P("mcp_z_R", r"mcp\_z_R", "deg", 0.0,   25.0,  "ring",           "ring MCP abduction"),
    P("pip_R",   r"pip_R",    "deg", 0.0,   120.0, "ring",           "ring PIP flexion"),
    P("mcp_x_L", r"mcp\_x_L", "deg", 0.0,   95.0,  "little",         "little MCP flexion"),
    P("mcp_z_L", r"mcp\_z_L", "deg", 0.0,   30.0,  "little",         "little MCP abduction"),
    P("pip_L",   r"pip_L",    "deg", 0.0,   120.0, "little",         "little PIP flexion"),
)  # fmt: skip
del _, P

PARAMETER_NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETERS)
N_PARAMETERS = len(PARAMETERS)
INDEX: dict[str, int] = {name: i for i, name in enumerate(PARAMETER_NAMES)}
#: The three kinds of parameters, as slices of a pose: the wrist position (mm), the palm's
#: orientation (yaw, pitch, roll) and the 15 finger angles.
POSITION = slice(0, 3)
ORIENTATION = slice(3, 6)
FINGER_ANGLES = slice(6, N_PARAMETERS)

#: Lower and upper bounds as arrays in the seed's order (+-inf where unbounded).
LOWER = np.array([-np.inf if p.min is None else p.min for p in PARAMETERS])
UPPER = np.array([np.inf if p.max is None else p.max for p in PARAMETERS])
# The same with the largest float for unbounded ends: one comparison then also rejects inf and NaN.
_LO_CHECK = np.where(np.isfinite(LOWER), LOWER, -np.finfo(float).max)
_HI_CHECK = np.where(np.isfinite(UPPER), UPPER, np.finfo(float).max)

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
            f"the {N_PARAMETERS} names are: {', '.join(PARAMETER_NAMES)}",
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


def as_theta_array(theta: Mapping[str, object] | Sequence[float] | np.ndarray | str) -> np.ndarray:
    """Any pose shape (a mapping, 21 numbers, or a preset's name) as a float array of the 21
    parameters; no range check."""
    if isinstance(theta, Mapping):
        return theta_from_mapping(theta)
    if isinstance(theta, str):
        from handviz.model.presets import preset_theta  # presets are poses by name

        return preset_theta(theta)
    if isinstance(theta, bytes):
        raise ParameterError(f"a pose is a mapping or {N_PARAMETERS} numbers, not bytes {theta!r}")
    if not isinstance(theta, np.ndarray):
        theta = list(theta)
        for name, v in zip(PARAMETER_NAMES, theta, strict=False):
            _as_float(name, v)
    try:
        arr = np.asarray(theta, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"a pose must be {N_PARAMETERS} numbers: {exc}") from None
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
        raise ParameterError(
            f"poses must be an (N, {N_PARAMETERS}) array of numbers: {exc}"
        ) from None
    if arr.ndim != 2 or arr.shape[1] != N_PARAMETERS:
        raise ParameterError(f"poses must be an (N, {N_PARAMETERS}) array, got shape {arr.shape}")
    if clamp:
        return clamp_theta(arr)
    check_theta(arr)
    return arr, []
