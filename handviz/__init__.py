"""handviz: the cylinder-cuboid hand with 21 pose parameters (25 DOF, DIP = 2/3 PIP)."""

__version__ = "0.1.0"
__all__ = ["PARAMETERS", "HandModel", "__version__"]


def __getattr__(name: str):
    # the model is imported on first use: `handviz --help` and `import handviz.cli` stay light
    if name in ("PARAMETERS", "HandModel"):
        from handviz import model

        return getattr(model, name)
    raise AttributeError(f"module 'handviz' has no attribute {name!r}")
