"""The export panel: the posed mesh (GLB, OBJ) and the pose JSON, downloaded by the browser."""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np
import viser

from handviz.model import HandModel
from handviz.model.mesh import export_mesh
from handviz.viewer.pose import pose_document


def export_bytes(model: HandModel, theta: np.ndarray, kind: str) -> tuple[str, bytes]:
    """(filename, content) of one export: "glb", "obj" or "json"."""
    if kind == "json":
        return "pose.json", json.dumps(pose_document(theta), indent=2).encode()
    return f"hand.{kind}", export_mesh(model.mesh(theta), kind)


class ExportPanel:
    def __init__(
        self,
        gui: viser.GuiApi,
        model: HandModel,
        theta: Callable[[], np.ndarray],
        notify: Callable[[viser.ClientHandle | None, str, str], None],
    ):
        self.model = model
        self._theta = theta
        self._notify = notify
        gui.add_markdown("The current pose, as the browser's download:")
        self.buttons = {}
        for kind, label in (
            ("glb", "Mesh (GLB)"),
            ("obj", "Mesh (OBJ)"),
            ("json", "Pose (JSON)"),
        ):
            button = gui.add_button(label, icon=viser.Icon.DOWNLOAD)
            button.on_click(lambda event, kind=kind: self._send(event, kind))
            self.buttons[kind] = button

    def _send(self, event: viser.GuiEvent, kind: str) -> None:
        if event.client is None:
            return
        try:
            name, data = export_bytes(self.model, self._theta(), kind)
        except Exception as exc:  # an export that fails says so; the viewer stays up
            self._notify(event.client, f"Export {kind} failed", str(exc))
            return
        event.client.send_file_download(name, data, save_immediately=True)
