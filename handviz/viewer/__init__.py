"""The viser web viewer and pose editor: scene, pose, playback, fitting, teaching, export."""

from handviz.viewer.app import ViewerApp
from handviz.viewer.backends import Backends, discover

__all__ = ["Backends", "ViewerApp", "discover"]
