"""REST service speed on loopback: /fk under 64 connections, one connection, and a 10k batch.

Goals (issue 3): at least 2,000 requests/s for single-pose POST /fk at 64 concurrent connections
with zero errors and p99 under 100 ms; a single request under 2 ms at p50 with one connection;
POST /fk/batch of 10,000 poses in under 100 ms.

The server is the real command (`handviz api`, uvicorn with asyncio and httptools, no access log)
in its own process. The load comes from wrk where it is installed (Debian's `wrk`), otherwise
from a small asyncio HTTP/1.1 client here; both keep their connections alive. Load generator and
server share this machine's cores, so the figures are a lower bound for the server alone.

Run: python benchmarks/api.py [--duration 10] [--workers 1] [--python-load] [--url URL]
"""

from __future__ import annotations

import argparse
import asyncio
import ipaddress
import json
import os
import re
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from handviz.model.parameters import LOWER, PARAMETER_NAMES, UPPER  # noqa: E402

GOAL_RPS = 2000.0
GOAL_P99_MS = 100.0
GOAL_SINGLE_P50_MS = 2.0
GOAL_BATCH_MS = 100.0
BATCH = 10_000


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(LOWER), LOWER, -300.0)
    hi = np.where(np.isfinite(UPPER), UPPER, 300.0)
    return rng.uniform(lo, hi, size=(n, 21))


def fk_body() -> bytes:
    # a full name-keyed pose: the shape of the example, all 21 names present
    theta = dict(zip(PARAMETER_NAMES, np.round(random_poses(1, 1)[0], 3).tolist(), strict=True))
    return json.dumps({"theta": theta}).encode()


def check_loopback(url: str) -> tuple[str, int]:
    parts = urlsplit(url)
    host = parts.hostname or ""
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if parts.scheme != "http" or not loopback:
        raise SystemExit(f"only http:// loopback addresses are benchmark targets, not {url}")
    return host, parts.port or 80


# -- the server ------------------------------------------------------------------------------


def start_server(workers: int) -> tuple[subprocess.Popen, str]:
    cmd = [sys.executable, "-m", "handviz", "api", "--port", "0", "--workers", str(workers)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if "serving on" in line:
            url = line.split("serving on ", 1)[1].split()[0]
            break
        if not line and proc.poll() is not None:
            raise SystemExit(f"handviz api exited with {proc.returncode}")
    else:
        raise SystemExit("handviz api did not start")
    host, port = check_loopback(url)
    while time.monotonic() < deadline:  # workers may still be importing
        try:
            status, _ = request_once(host, port, "GET", "/health", b"")
            if status == 200:
                return proc, url
        except OSError:
            time.sleep(0.1)
    raise SystemExit("handviz api did not answer /health")


def stop_server(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


# -- a minimal keep-alive HTTP/1.1 client (blocking, for one connection) ----------------------


def _request_bytes(host: str, method: str, path: str, body: bytes, extra: str = "") -> bytes:
    head = f"{method} {path} HTTP/1.1\r\nHost: {host}\r\n{extra}"
    if body:
        head += f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
    return head.encode() + b"\r\n" + body


def _read_response(sock_file) -> tuple[int, bytes]:
    status_line = sock_file.readline()
    if not status_line:
        raise ConnectionError("connection closed")
    status = int(status_line.split()[1])
    length = 0
    while True:
        line = sock_file.readline()
        if line in (b"\r\n", b""):
            break
        if line[:15].lower() == b"content-length:":
            length = int(line[15:])
    return status, sock_file.read(length)


def request_once(host: str, port: int, method: str, path: str, body: bytes) -> tuple[int, bytes]:
    with socket.create_connection((host, port), timeout=30) as s:
        s.sendall(_request_bytes(host, method, path, body))
        return _read_response(s.makefile("rb"))


def one_connection(host: str, port: int, body: bytes, n: int) -> list[float]:
    """Latencies (s) of n sequential POST /fk on one kept-alive connection."""
    req = _request_bytes(host, "POST", "/fk", body)
    out = []
    with socket.create_connection((host, port), timeout=30) as s:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        f = s.makefile("rb")
        for _ in range(50):  # warm-up
            s.sendall(req)
            _read_response(f)
        for _ in range(n):
            t = time.perf_counter()
            s.sendall(req)
            status, _ = _read_response(f)
            out.append(time.perf_counter() - t)
            if status != 200:
                raise SystemExit(f"/fk answered {status}")
    return out


# -- load at many connections: wrk, or an asyncio client ----------------------------------------


def load_wrk(url: str, body: bytes, connections: int, duration: float) -> dict:
    script = (
        'wrk.method = "POST"\n'
        'wrk.headers["Content-Type"] = "application/json"\n'
        f"wrk.body = {json.dumps(body.decode())}\n"
        "done = function(summary, latency, requests)\n"
        '  io.write(string.format("JSON {\\"p50\\": %d, \\"p99\\": %d, \\"requests\\": %d, '
        '\\"non2xx\\": %d}\\n", latency:percentile(50), latency:percentile(99), '
        "summary.requests, summary.errors.status))\n"
        "end\n"
    )
    with tempfile.NamedTemporaryFile("w", suffix=".lua", delete=False) as f:
        f.write(script)
    try:
        out = subprocess.run(
            ["wrk", "-t1", f"-c{connections}", f"-d{duration:.0f}s", "--latency", "-s", f.name,
             url + "/fk"],
            capture_output=True, text=True, timeout=duration + 60, check=True,
        ).stdout  # fmt: skip
    finally:
        os.unlink(f.name)
    stats = json.loads(out.split("JSON ", 1)[1].splitlines()[0])
    rps = float(re.search(r"Requests/sec:\s+([\d.]+)", out).group(1))
    socket_errors = sum(int(n) for n in re.findall(r"(?:connect|read|write|timeout) (\d+)", out))
    return {
        "tool": "wrk -t1",
        "rps": rps,
        "p50_ms": stats["p50"] / 1000,
        "p99_ms": stats["p99"] / 1000,
        "requests": stats["requests"],
        "errors": stats["non2xx"] + socket_errors,
    }


async def _load_asyncio(host, port, body, connections, duration) -> dict:
    req = _request_bytes(host, "POST", "/fk", body)
    latencies: list[float] = []
    errors = 0
    stop_at = time.perf_counter() + duration

    async def worker():
        nonlocal errors
        reader, writer = await asyncio.open_connection(host, port)
        try:
            while time.perf_counter() < stop_at:
                t = time.perf_counter()
                writer.write(req)
                head = await reader.readuntil(b"\r\n\r\n")
                length = int(re.search(rb"(?i)content-length:\s*(\d+)", head).group(1))
                await reader.readexactly(length)
                latencies.append(time.perf_counter() - t)
                if not head.startswith(b"HTTP/1.1 200"):
                    errors += 1
        except (OSError, asyncio.IncompleteReadError):
            errors += 1
        finally:
            writer.close()

    t0 = time.perf_counter()
    await asyncio.gather(*(worker() for _ in range(connections)))
    elapsed = time.perf_counter() - t0
    lat = np.array(latencies) * 1000
    return {
        "tool": "python asyncio client",
        "rps": len(lat) / elapsed,
        "p50_ms": float(np.percentile(lat, 50)),
        "p99_ms": float(np.percentile(lat, 99)),
        "requests": len(lat),
        "errors": errors,
    }


def load_python(host, port, body, connections, duration) -> dict:
    try:
        import uvloop

        return uvloop.run(_load_asyncio(host, port, body, connections, duration))
    except ImportError:
        return asyncio.run(_load_asyncio(host, port, body, connections, duration))


# -- the 10k batch --------------------------------------------------------------------------------


def batch_times(
    host: str, port: int, repeats: int, binary: bool = False
) -> tuple[list[float], int, int]:
    body = json.dumps({"thetas": random_poses(BATCH, 2).tolist()}).encode()
    accept = "Accept: application/octet-stream\r\n" if binary else ""
    req = _request_bytes(host, "POST", "/fk/batch", body, accept)
    times = []
    with socket.create_connection((host, port), timeout=60) as s:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        f = s.makefile("rb")
        for i in range(repeats + 1):
            t = time.perf_counter()
            s.sendall(req)
            status, answer = _read_response(f)
            if status != 200:
                raise SystemExit(f"/fk/batch answered {status}: {answer[:200]!r}")
            if i:  # the first one warms up
                times.append(time.perf_counter() - t)
    return times, len(body), len(answer)


def line(label: str, value: float, unit: str, goal: str, ratio: float, ok: bool) -> None:
    verdict = "met" if ok else "NOT MET"
    print(f"{label:34s} {value:10.2f} {unit:6s} goal {goal:12s} ratio {ratio:5.2f}  {verdict}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of load (default 10)")
    ap.add_argument("--connections", type=int, default=64)
    ap.add_argument("--workers", type=int, default=1, help="server worker processes")
    ap.add_argument("--python-load", action="store_true", help="use the Python client, not wrk")
    ap.add_argument("--url", help="an already running service on loopback (default: start one)")
    args = ap.parse_args()

    load_before = os.getloadavg()[0]  # other work on the machine skews every figure below
    proc = None
    if args.url:
        url = args.url.rstrip("/")
    else:
        proc, url = start_server(args.workers)
    host, port = check_loopback(url)
    body = fk_body()
    try:
        single = np.array(one_connection(host, port, body, 3000)) * 1000
        use_wrk = shutil.which("wrk") and not args.python_load
        load = (load_wrk if use_wrk else lambda *a: load_python(host, port, *a[1:]))(
            url, body, args.connections, args.duration
        )
        times, sent, received = batch_times(host, port, 5)
        raw_times, _, raw_received = batch_times(host, port, 5, binary=True)
    finally:
        if proc:
            stop_server(proc)

    print(f"server: {url} ({'started here, ' if proc else ''}{args.workers} worker(s)); "
          f"{os.cpu_count()} cores shared with the load generator; load average before "
          f"{load_before:.1f}")  # fmt: skip
    print(f"POST /fk body: {len(body)} bytes (21 named values)")
    print()
    print(f"/fk at {args.connections} connections, {args.duration:.0f} s, {load['tool']}: "
          f"{load['requests']} requests, {load['errors']} errors")  # fmt: skip
    line("  requests per second", load["rps"], "req/s", ">= 2,000", load["rps"] / GOAL_RPS,
         load["rps"] >= GOAL_RPS)  # fmt: skip
    print(f"  {'p50 latency':32s} {load['p50_ms']:10.2f} ms")
    line("  p99 latency", load["p99_ms"], "ms", "< 100 ms", load["p99_ms"] / GOAL_P99_MS,
         load["p99_ms"] < GOAL_P99_MS)  # fmt: skip
    verdict = "met" if load["errors"] == 0 else "NOT MET"
    print(f"  {'errors':32s} {load['errors']:10d}        goal 0{'':11s} {'':12s}{verdict}")
    print()
    p50, p99 = float(np.percentile(single, 50)), float(np.percentile(single, 99))
    print(f"/fk on one connection, {len(single)} sequential requests (raw keep-alive socket):")
    line("  p50 latency", p50, "ms", "< 2 ms", p50 / GOAL_SINGLE_P50_MS, p50 < GOAL_SINGLE_P50_MS)
    print(f"  {'p99 latency':32s} {p99:10.2f} ms")
    print()
    best, med = min(times) * 1000, statistics.median(times) * 1000
    print(f"/fk/batch of {BATCH} poses: {sent / 1e6:.1f} MB up, {received / 1e6:.1f} MB down, "
          f"round trip, best and median of {len(times)}:")  # fmt: skip
    line("  best", best, "ms", "< 100 ms", best / GOAL_BATCH_MS, best < GOAL_BATCH_MS)
    line("  median", med, "ms", "< 100 ms", med / GOAL_BATCH_MS, med < GOAL_BATCH_MS)
    best, med = min(raw_times) * 1000, statistics.median(raw_times) * 1000
    print(f"  the same answered as raw float64 (Accept: application/octet-stream, "
          f"{raw_received / 1e6:.1f} MB down):")  # fmt: skip
    line("  best", best, "ms", "< 100 ms", best / GOAL_BATCH_MS, best < GOAL_BATCH_MS)
    line("  median", med, "ms", "< 100 ms", med / GOAL_BATCH_MS, med < GOAL_BATCH_MS)


if __name__ == "__main__":
    main()
