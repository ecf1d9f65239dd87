"""`handviz serve` in a process of its own, and the CPU time of a process and its children.

For the idle-server checks (a test asserts that nothing runs with no tab open; the viewer
benchmark measures the same and the cost of one tab playing the demo).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def tree_cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process and its living children, so far."""
    total = 0.0
    root = psutil.Process(pid)
    for proc in [root, *root.children(recursive=True)]:
        try:
            t = proc.cpu_times()
        except psutil.NoSuchProcess:
            continue
        total += t.user + t.system
    return total


def cpu_share(pid: int, seconds: float) -> float:
    """The share of one core a process and its children use over ``seconds`` (1.0 = a core)."""
    cpu0, t0 = tree_cpu_seconds(pid), time.monotonic()
    time.sleep(seconds)
    return (tree_cpu_seconds(pid) - cpu0) / (time.monotonic() - t0)


@dataclass
class Served:
    process: subprocess.Popen
    url: str
    output: list[str]


@contextmanager
def serve_process(port: int, api_port: int, *args: str, timeout: float = 60.0) -> Iterator[Served]:
    """``handviz serve`` on these ports (with ``args``) until it says it is serving; stopped
    (SIGTERM) afterwards."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    command = [sys.executable, "-m", "handviz", "serve", "--port", str(port)]
    command += ["--api-port", str(api_port), *args]
    proc = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=REPO
    )
    output: list[str] = []
    try:
        deadline = time.monotonic() + timeout
        for line in proc.stdout:
            output.append(line)
            if line.startswith("Ctrl-C to stop") or time.monotonic() > deadline:
                break
        if not output or not output[-1].startswith("Ctrl-C to stop"):
            raise RuntimeError("handviz serve did not start:\n" + "".join(output))
        # keep reading what it prints, so a full pipe never blocks it
        threading.Thread(target=output.extend, args=(proc.stdout,), daemon=True).start()
        yield Served(proc, f"http://127.0.0.1:{port}", output)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        proc.stdout.close()
