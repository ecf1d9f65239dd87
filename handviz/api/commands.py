"""`handviz api`: serve the REST service with uvicorn (127.0.0.1:8000 unless told otherwise)."""

from __future__ import annotations

import argparse
import os


def configure_api(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Serve the REST service: /fk, /fk/batch, /ik, /mesh, /model, /health, "
        "docs at /docs and a landing page at /."
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default: 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default: 8000; 0 = a free one)")
    p.add_argument(
        "--cors-origin",
        dest="cors_origins",
        metavar="ORIGIN",
        nargs="+",
        action="extend",
        default=[],
        help="a web origin allowed to call the service from a browser, e.g. "
        "https://course.example.org (repeatable; none by default; '*' allows any)",
    )
    p.add_argument("--workers", type=int, default=1, help="worker processes (default: 1)")
    p.add_argument("--max-batch", type=int, default=None, help="most poses in one /fk/batch")
    p.add_argument("--access-log", action="store_true", help="log every request")
    p.set_defaults(func=run_api)


def run_api(args) -> int:
    from handviz.api import server, service

    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be 0..65535, got {args.port}")
    max_batch = args.max_batch if args.max_batch is not None else service.DEFAULT_MAX_BATCH
    if max_batch < 1:
        raise ValueError(f"--max-batch must be at least 1, got {max_batch}")

    def ready(url: str) -> None:
        origins = ", ".join(args.cors_origins) or "none"
        print(f"handviz api: serving on {url}  (docs {url}/docs; CORS origins: {origins})")
        print("press Ctrl-C to stop", flush=True)

    if args.workers == 1:
        app = service.create_app(cors_origins=args.cors_origins, max_batch=max_batch)
        server.serve(app, args.host, args.port, access_log=args.access_log, on_ready=ready)
    else:
        # each worker process builds its own app from these settings
        os.environ[service.ENV_CORS_ORIGINS] = " ".join(args.cors_origins)
        os.environ[service.ENV_MAX_BATCH] = str(max_batch)
        server.serve(
            "handviz.api.service:app_from_env",
            args.host,
            args.port,
            workers=args.workers,
            access_log=args.access_log,
            on_ready=ready,
        )
    return 0
