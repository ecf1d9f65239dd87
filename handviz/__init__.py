"""handviz: the cylinder-cuboid hand with 21 pose parameters (25 DOF, DIP = 2/3 PIP)."""

from handviz.model import PARAMETERS, HandModel

__version__ = "0.1.0"
__all__ = ["PARAMETERS", "HandModel", "__version__"]
