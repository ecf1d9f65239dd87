"""`handviz serve`: the viewer and, beside it, the REST service."""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path

from handviz.depth.sources import LIVE_SOURCE_NAMES


def configure_serve(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Start the viser viewer and pose editor and, beside it, the REST service. "
        "With no source it shows the bundled demo recording, paused on its first frame."
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--recording", type=Path, metavar="PATH", help="a recording to show")
    src.add_argument("--source", choices=LIVE_SOURCE_NAMES, help="a live source instead")
    src.add_argument("--no-data", action="store_true", help="the model alone, no depth frames")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="viewer port (default 8080)")
    p.add_argument("--api-port", type=int, default=8000, help="REST port (default 8000)")
    p.add_argument("--no-api", action="store_true", help="do not start the REST service")
    p.set_defaults(func=run_serve)


def start(args: argparse.Namespace, backends=None, demo_dir: Path | None = None):
    """Start the viewer and the REST service; returns (app, api handle or None, messages).

    A recording (the first demo one by default) starts paused on its first frame. ``backends``
    and ``demo_dir`` replace the real ones (tests).
    """
    from handviz.api import create_app
    from handviz.api.server import start_in_thread
    from handviz.viewer.app import ViewerApp
    from handviz.viewer.feeds import DEMO_DIR, demo_recordings

    app = ViewerApp(
        host=args.host, port=args.port, backends=backends, demo_dir=demo_dir or DEMO_DIR
    )
    session = app.session
    messages = []
    if app.port != args.port:
        messages.append(f"port {args.port} was busy: the viewer took {app.port}")
    if args.recording is not None:
        if not session.open_recording(args.recording, play=False):
            messages.append(f"recording {args.recording} not loaded: {app.notices.kept[-1][1]}")
    elif args.source is not None:
        if not session.open_source(args.source):
            messages.append(f"source {args.source} not opened: {app.notices.kept[-1][1]}")
    elif not args.no_data:
        demos = demo_recordings(session.demo_dir)
        if not demos:
            messages.append(f"no demo recording in {session.demo_dir}: showing the model alone")
        elif not session.open_recording(demos[0], play=False):
            messages.append(f"demo recording not loaded: {app.notices.kept[-1][1]}")
    api = None
    if not args.no_api:
        try:
            api = start_in_thread(create_app(model=app.model), args.host, args.api_port)
        except (OSError, RuntimeError, SystemExit) as exc:
            messages.append(f"REST service not started (--api-port {args.api_port}): {exc}")
    return app, api, messages


def run_serve(args: argparse.Namespace) -> int:
    app, api, messages = start(args)
    print(f"handviz viewer:  {app.url}")
    if api is not None:
        print(f"handviz REST:    {api.url}  (docs at {api.url}/docs)")
    for m in messages:
        print(f"note: {m}")
    print("Ctrl-C to stop.", flush=True)
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    try:
        while not stop.wait(0.5):  # a timeout, so Ctrl-C is seen at once
            pass
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        if api is not None:
            api.stop()
        app.stop()
    return 0
