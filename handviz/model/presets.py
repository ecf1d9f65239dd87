"""Named poses (presets): the fingers of an open hand, a fist, pointing, a pinch, OK.

A preset sets the 15 finger parameters (the ones it does not name are 0). Applied to a pose it
keeps that pose's wrist (the viewer's preset buttons); as a pose of its own (``"fist"`` wherever a
pose is taken: ``HandModel.forward("fist")``, ``{"theta": "fist"}`` over REST, ``handviz mesh
--pose fist``) the wrist is at the origin in the rest orientation. Pinch and OK bring the thumb
tip to the index tip (within 15 mm).
"""

from __future__ import annotations

import numpy as np

from handviz.model.fingers import COUPLED_FINGERS
from handviz.model.parameters import FINGER_ANGLES, INDEX, N_PARAMETERS, ParameterError

#: The presets' finger parameters (degrees), by name.
PRESETS: dict[str, dict[str, float]] = {
    "open hand": {
        "mcp_z_T": -40,
        "mcp_z_I": -12,
        "mcp_z_R": 10,
        "mcp_z_L": 20,
    },
    "fist": {
        "mcp_x_T": 60,
        "mcp_z_T": -5,
        "dip_T": 45,
        **{f"mcp_x_{f}": 90 for f in COUPLED_FINGERS},
        **{f"pip_{f}": 110 for f in COUPLED_FINGERS},
    },
    "pointing": {
        "mcp_x_T": 60,
        "mcp_z_T": -5,
        "dip_T": 45,
        **{f"mcp_x_{f}": 90 for f in "MRL"},
        **{f"pip_{f}": 110 for f in "MRL"},
    },
    "pinch": {
        "mcp_x_T": 53,
        "mcp_z_T": -6,
        "dip_T": 19,
        "mcp_x_I": 61,
        "mcp_z_I": -26,
        "pip_I": 55,
        "mcp_x_M": 30,
        "pip_M": 40,
        "mcp_x_R": 35,
        "pip_R": 45,
        "mcp_x_L": 40,
        "pip_L": 50,
    },
    "OK": {
        "mcp_x_T": 53,
        "mcp_z_T": -8,
        "dip_T": 27,
        "mcp_x_I": 56,
        "mcp_z_I": -24,
        "pip_I": 77,
        "mcp_z_M": 2,
        "mcp_z_R": 8,
        "mcp_z_L": 15,
    },
}


def _key(name: str) -> str:
    return name.strip().lower().replace("_", " ").replace("-", " ")


_BY_KEY = {_key(name): name for name in PRESETS}


def preset_name(name: str) -> str:
    """The preset's own name for ``name`` (case, ``_`` and ``-`` do not matter: ``open_hand``)."""
    found = _BY_KEY.get(_key(name))
    if found is None:
        raise ParameterError(
            f"unknown preset {name!r}; a pose given by name is one of the presets: "
            f"{', '.join(PRESETS)}"
        )
    return found


def preset_theta(name: str, current: np.ndarray | None = None) -> np.ndarray:
    """``current`` (default: the rest pose at the origin) with its finger parameters replaced
    by the preset's."""
    values = PRESETS[preset_name(name)]
    theta = np.zeros(N_PARAMETERS) if current is None else np.array(current, dtype=float)
    theta[FINGER_ANGLES] = 0.0
    for k, v in values.items():
        theta[INDEX[k]] = v
    return theta
