"""The viser web viewer and pose editor: scene, pose, playback, view, fitting, teaching, export.

``ViewerApp`` and ``Backends`` are imported on first use: the fitting process imports
``handviz.viewer.fitproc`` and should not pay for viser.
"""

from __future__ import annotations

__all__ = ["Backends", "ViewerApp"]


def __getattr__(name: str):
    if name == "ViewerApp":
        from handviz.viewer.app import ViewerApp

        return ViewerApp
    if name == "Backends":
        from handviz.viewer.backends import Backends

        return Backends
    raise AttributeError(f"module 'handviz.viewer' has no attribute {name!r}")
