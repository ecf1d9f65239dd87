"""The export panel: the posed mesh (GLB, OBJ) and the pose JSON, downloaded by the browser."""

from __future__ import annotations

import json

import numpy as np
import viser

from handviz.model import HandModel
from handviz.model.mesh import export_mesh
from handviz.viewer.context import Panel, ViewerContext
from handviz.viewer.pose import pose_document


def export_bytes(model: HandModel, theta: np.ndarray, kind: str) -> tuple[str, bytes]:
    """(filename, content) of one export: "glb", "obj" or "json"."""
    if kind == "json":
        return "pose.json", json.dumps(pose_document(theta), indent=2).encode()
    return f"hand.{kind}", export_mesh(model.mesh(theta), kind)


class ExportPanel(Panel):
    """Downloads of the current pose: the posed mesh and the pose file."""

    title = "Export"
    help = (
        "The current pose as your browser's download: the posed mesh (GLB for Blender or a "
        "web page, OBJ) or the pose file (JSON, the body of POST /fk). **Try:** press "
        "*Mesh (GLB)* and open it in any glTF viewer."
    )

    def __init__(self, ctx: ViewerContext):
        super().__init__(ctx)
        self.buttons = {}
        for kind, label in (
            ("glb", "Mesh (GLB)"),
            ("obj", "Mesh (OBJ)"),
            ("json", "Pose (JSON)"),
        ):
            button = ctx.gui.add_button(label, icon=viser.Icon.DOWNLOAD)
            button.on_click(lambda event, kind=kind: self._send(event, kind))
            self.buttons[kind] = button

    def _send(self, event: viser.GuiEvent, kind: str) -> None:
        if event.client is None:
            return
        try:
            name, data = export_bytes(self.ctx.model, self.ctx.store.theta, kind)
        except Exception as exc:  # an export that fails says so; the viewer stays up
            self.ctx.notify(event.client, f"Export {kind} failed", str(exc))
            return
        event.client.send_file_download(name, data, save_immediately=True)
