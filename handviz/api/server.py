"""Running the service with uvicorn: in a thread beside another program, or as the command.

The socket is bound here, before uvicorn starts, so a busy port is a clear error naming it, and
port 0 gives a free port whose number is known at once.
"""

from __future__ import annotations

import errno
import signal
import socket
import threading
import time
from dataclasses import dataclass, field

import uvicorn

# the app's startup loads compiled kernels: seconds, but the first start after an install compiles
# the solver's (about a minute on a busy two-core machine)
_START_TIMEOUT_S = 180.0
# Python's own asyncio loop, not uvloop (uvicorn's choice when it is installed): saturated by 64
# connections, uvloop served some connections late while others went round again, 350 to 950 ms
# at worst against 60 to 100 ms for asyncio at the same throughput (benchmarks/api.py).
_LOOP = "asyncio"
_HTTP = "httptools"


def _config(app, **options) -> uvicorn.Config:
    """uvicorn's settings for this service, in a thread or as the command."""
    return uvicorn.Config(app, loop=_LOOP, http=_HTTP, timeout_graceful_shutdown=5, **options)


class PortInUseError(OSError):
    """The address is taken (another server listens there)."""


def bind_socket(host: str, port: int) -> socket.socket:
    """A listening TCP socket on host:port (port 0: a free port), or an error naming the port."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        raise OSError(f"cannot resolve host {host!r}: {exc.strerror}") from None
    family, kind, proto, _, address = infos[0]
    sock = socket.socket(family, kind, proto)
    # reuse a port left in TIME_WAIT by a server that just stopped; a live listener still blocks
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(address)
        sock.listen(2048)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            err = PortInUseError(
                f"port {port} on {host} is already in use; stop the other server or choose "
                "another port (--port, or 0 for a free one)"
            )
        else:
            err = OSError(f"cannot listen on {host}:{port}: {exc.strerror}")
        err.errno = exc.errno
        raise err from None
    sock.set_inheritable(True)  # uvicorn's worker processes share it
    return sock


def url_for(host: str, port: int) -> str:
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


@dataclass
class ServerHandle:
    """A running uvicorn server: its address and a clean ``stop()``."""

    host: str
    port: int
    server: uvicorn.Server = field(repr=False)
    thread: threading.Thread = field(repr=False)
    sock: socket.socket = field(repr=False)

    @property
    def url(self) -> str:
        return url_for(self.host, self.port)

    @property
    def running(self) -> bool:
        return self.thread.is_alive()

    def stop(self, timeout: float = 10.0) -> None:
        """Ask uvicorn to finish open requests and exit; join the thread; free the port."""
        self.server.should_exit = True
        self.thread.join(timeout)
        if self.thread.is_alive():  # a request that would not finish: cut it off
            self.server.force_exit = True
            self.thread.join(timeout)
        self.sock.close()

    def __enter__(self) -> ServerHandle:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_in_thread(
    app,
    host: str = "127.0.0.1",
    port: int = 8000,
    *,
    log_level: str = "warning",
    access_log: bool = False,
) -> ServerHandle:
    """Serve ``app`` from a daemon thread; returns once the server accepts connections.

    ``port=0`` picks a free port (``handle.port`` is the real one). A busy port raises
    :class:`PortInUseError` naming it; a server that fails to start raises RuntimeError.
    """
    sock = bind_socket(host, port)
    real_port = sock.getsockname()[1]
    config = _config(app, log_level=log_level, access_log=access_log, lifespan="on")
    server = uvicorn.Server(config)  # it leaves signals alone outside the main thread
    failure: list[BaseException] = []

    def run() -> None:
        try:
            server.run(sockets=[sock])
        except BaseException as exc:  # report to the caller instead of dying silently
            failure.append(exc)

    thread = threading.Thread(target=run, name=f"handviz-api:{real_port}", daemon=True)
    thread.start()
    deadline = time.monotonic() + _START_TIMEOUT_S
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            server.should_exit = True
            thread.join(5)
            sock.close()
            why = repr(failure[0]) if failure else "it did not start in time"
            raise RuntimeError(f"the REST service on {url_for(host, real_port)} failed: {why}")
        time.sleep(0.005)
    return ServerHandle(host, real_port, server, thread, sock)


def serve(
    app_or_factory,
    host: str,
    port: int,
    *,
    workers: int = 1,
    access_log: bool = False,
    on_ready=None,
) -> None:
    """Serve in the foreground until Ctrl-C (the command). ``workers > 1`` needs an import
    string with ``factory=True`` semantics, e.g. ``"handviz.api.service:app_from_env"``."""
    sock = bind_socket(host, port)
    real_port = sock.getsockname()[1]
    factory = isinstance(app_or_factory, str)
    config = _config(
        app_or_factory, factory=factory, workers=workers, log_level="info", access_log=access_log
    )
    if on_ready:
        on_ready(url_for(host, real_port))
    # uvicorn shuts down cleanly on Ctrl-C or SIGTERM, then re-raises the signal; a stop the user
    # asked for is a normal end of the command (exit status 0), with one or many workers alike
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        if workers > 1:
            from uvicorn.supervisors import Multiprocess

            Multiprocess(config, sockets=[sock]).run()
        else:
            uvicorn.Server(config).run(sockets=[sock])
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        sock.close()


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt
