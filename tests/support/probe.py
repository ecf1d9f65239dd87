"""A protocol-level viser client for load tests and benchmarks (not a viewer).

It connects to the viewer's websocket like a browser tab (subprotocol ``viser-v1.1.1``), keeps
the GUI values and scene-update times it receives, and can move a slider the way a tab does
(a ``GuiUpdateMessage``). Rendering nothing, it costs a fraction of a browser tab, so ten of
them fit on a small machine beside a real one.

Wire format of a server frame (viser 1.1.1, ``infra._message_producer``): 8 bytes msgpack size,
8 bytes compressed size, zstd-compressed msgpack ``{"messages": [...], "timestampSec": t,
"binaryBufferLengths": [...]}``, then the binary buffers, each aligned to 8 bytes.
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field

import msgspec
import viser
import zstandard
from viser import _messages
from websockets.sync.client import connect


@dataclass
class SceneUpdate:
    time: float  # time.perf_counter() on receipt
    props: dict


@dataclass
class ProbeState:
    gui_labels: dict[str, str] = field(default_factory=dict)  # uuid -> label
    gui_values: dict[str, object] = field(default_factory=dict)  # uuid -> value
    scene_updates: dict[str, list[SceneUpdate]] = field(default_factory=lambda: defaultdict(list))
    frames: int = 0
    bytes: int = 0
    notifications: list[str] = field(default_factory=list)


def decode_frame(data: bytes) -> list[dict]:
    """The messages of one server frame (binary buffers are left out, their sizes kept)."""
    n_comp = int.from_bytes(data[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(
        data[16 : 16 + n_comp], max_output_size=int.from_bytes(data[0:8], "little")
    )
    return msgspec.msgpack.decode(inner)["messages"]


class Probe:
    """One protocol-level client in a background thread."""

    def __init__(self, url: str, keep_scene_props: bool = False):
        ws_url = url.replace("http://", "ws://").rstrip("/")
        self._ws = connect(
            ws_url,
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,
            open_timeout=20,
        )
        self._keep_props = keep_scene_props
        self.state = ProbeState()
        self._lock = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._receive, name="viser-probe", daemon=True)
        self._thread.start()
        # viser counts a connection as a client (events carry it) from its first camera report
        self._send(
            _messages.ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0),
                position=(0.0, 0.0, 500.0),
                fov=1.3,
                near=5.0,
                far=20000.0,
                image_height=480,
                image_width=640,
                look_at=(0.0, 0.0, 0.0),
                up_direction=(0.0, 1.0, 0.0),
            )
        )

    def _receive(self) -> None:
        try:
            for data in self._ws:
                now = time.perf_counter()
                messages = decode_frame(data)
                with self._lock:
                    s = self.state
                    s.frames += 1
                    s.bytes += len(data)
                    for m in messages:
                        self._apply(s, m, now)
                    self._lock.notify_all()
        except Exception:
            pass  # closed
        finally:
            with self._lock:
                self._closed = True
                self._lock.notify_all()

    def _apply(self, s: ProbeState, m: dict, now: float) -> None:
        kind = m.get("type", "")
        if kind.startswith("Gui") and "uuid" in m and "props" in m:
            label = m["props"].get("label")
            if label is not None:
                s.gui_labels[m["uuid"]] = label
            if "value" in m:
                s.gui_values[m["uuid"]] = m["value"]
        elif kind == "GuiUpdateMessage" and "value" in m["updates"]:
            s.gui_values[m["uuid"]] = m["updates"]["value"]
        elif kind == "SceneNodeUpdateMessage":
            props = m["updates"] if self._keep_props else {k: None for k in m["updates"]}
            s.scene_updates[m["name"]].append(SceneUpdate(now, props))
        elif kind == "NotificationMessage":
            s.notifications.append(f"{m['props'].get('title')}: {m['props'].get('body')}")

    # -- reading ----------------------------------------------------------------------------
    def uuid_of(self, label: str) -> str:
        with self._lock:
            for uuid, text in self.state.gui_labels.items():
                if text == label:
                    return uuid
        raise KeyError(f"no GUI element labelled {label!r} received")

    def value(self, label: str) -> object:
        uuid = self.uuid_of(label)
        with self._lock:
            return self.state.gui_values.get(uuid)

    def wait(self, predicate, timeout: float = 10.0) -> bool:
        """Wait until ``predicate(self)`` holds (checked whenever a frame arrives)."""
        end = time.monotonic() + timeout
        with self._lock:
            while True:
                try:
                    if predicate(self):
                        return True
                except KeyError:
                    pass
                left = end - time.monotonic()
                if left <= 0 or self._closed:
                    return False
                self._lock.wait(min(left, 0.2))

    def updates_of(self, node: str) -> list[SceneUpdate]:
        with self._lock:
            return list(self.state.scene_updates.get(node, []))

    # -- acting like a tab ------------------------------------------------------------------
    def set_value(self, label: str, value: object) -> float:
        """Move a GUI input as a tab does; returns the send time (perf_counter)."""
        uuid = self.uuid_of(label)
        with self._lock:
            self.state.gui_values[uuid] = value  # as a tab's own widget shows it at once
        return self._send(_messages.GuiUpdateMessage(uuid, {"value": value}))

    def click(self, label: str) -> float:
        """Press a button."""
        return self._send(_messages.GuiUpdateMessage(self.uuid_of(label), {"value": True}))

    def drag(
        self,
        node: str,
        positions,
        wxyzs=None,
        interval: float = 0.05,
    ) -> list[float]:
        """Drag a transform control (scene node ``node``) as a tab does: a start, an update
        per position (and orientation, scalar first; unturned if not given) ``interval`` s
        apart (a tab sends 20 a second), an end. Returns the updates' send times."""
        sent = []
        self._send(_messages.TransformControlsDragStartMessage(node))
        for k, position in enumerate(positions):
            wxyz = (1.0, 0.0, 0.0, 0.0) if wxyzs is None else wxyzs[k]
            update = _messages.TransformControlsUpdateMessage(
                node, tuple(float(v) for v in wxyz), tuple(float(v) for v in position)
            )
            sent.append(self._send(update))
            time.sleep(interval)
        self._send(_messages.TransformControlsDragEndMessage(node))
        return sent

    def _send(self, message) -> float:
        data = msgspec.msgpack.encode(message.as_serializable_dict())
        t = time.perf_counter()
        self._ws.send(data)
        return t

    def close(self) -> None:
        try:
            self._ws.close()
        finally:
            self._thread.join(timeout=5)


def updates_per_s(url: str, node: str, prop: str, seconds: float) -> float:
    """As a tab would (connected, then 1 s to settle): the updates of ``node`` that set
    ``prop`` received per second over ``seconds``."""
    probe = Probe(url)
    try:
        probe.wait(lambda p: p.value("pip_I") is not None)
        time.sleep(1.0)
        t0 = time.perf_counter()
        time.sleep(seconds)
        t1 = time.perf_counter()
        got = [u for u in probe.updates_of(node) if t0 <= u.time < t1 and prop in u.props]
    finally:
        probe.close()
    return len(got) / (t1 - t0)
