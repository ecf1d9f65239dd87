"""REST service speed on loopback: /fk under 64 connections, one connection, and a 10k batch;
/ik on one connection; each beside a bare FastAPI peer served the same way.

Goals (issue 3): at least 2,000 requests/s for single-pose POST /fk at 64 concurrent connections
with zero errors and p99 under 100 ms; a single request under 2 ms at p50 with one connection;
POST /fk/batch of 10,000 poses in under 100 ms. Issue 13: a single POST /ik (one fingertip,
reachable) under 3 ms at p50 with one connection; five fingertips and the wrist with the palm
free are measured beside it (no goal).

The server is the real command (`handviz api`, uvicorn with asyncio and httptools, no access log)
in its own process. The peer is a bare FastAPI app with one trivial JSON POST route (FastAPI's own
body parsing, a two-key answer), served by the same `handviz.api.server.serve` (the same uvicorn
settings and workers) in a process of its own, loaded by the same client over the same number of
connections with the same body, its runs interleaved with /fk's. The machine is shared and
noisy: the ratios to the peer are the figures that stay comparable between runs. The load comes
from wrk where it is installed (Debian's `wrk`), otherwise from a small asyncio HTTP/1.1 client
here; both keep their connections alive. Load generator and server share this machine's cores, so
the figures are a lower bound for the server alone.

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
GOAL_IK_P50_MS = 3.0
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


def ik_bodies() -> dict[str, bytes]:
    """Two /ik requests, by what they ask: the index tip of a random pose from that pose with
    the index's three parameters from another (reached from the first start), and the five
    fingertips and the wrist of a random pose from another random pose (the palm free)."""
    from handviz.model import HandModel
    from handviz.model.fingers import FINGER, FINGERTIPS
    from handviz.model.parameters import INDEX

    hand = HandModel()
    pose, other = random_poses(2, 3)
    start = pose.copy()
    columns = [INDEX[n] for n in FINGER["I"].parameters]
    start[columns] = other[columns]
    joints = hand.forward(pose).joints
    one = {"targets": {"I_tip": joints["I_tip"].tolist()}, "theta": start.tolist()}
    targets = {n: joints[n].tolist() for n in ("wrist", *FINGERTIPS)}
    hand_body = {"targets": targets, "theta": other.tolist(), "move_hand": True}
    return {
        "one fingertip": json.dumps(one).encode(),
        "five tips + wrist": json.dumps(hand_body).encode(),
    }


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


BARE_PATH = "/bare"


def bare_app():
    """The peer: a bare FastAPI app with one trivial JSON POST route."""
    from fastapi import FastAPI

    app = FastAPI()

    @app.post(BARE_PATH)
    async def bare(payload: dict) -> dict:
        return {"ok": True, "keys": len(payload)}

    return app


def serve_bare(workers: int) -> None:
    """The peer's process: the service's own serve() and uvicorn settings, another app."""
    from handviz.api import server

    def ready(url: str) -> None:
        print(f"bare peer: serving on {url}", flush=True)

    server.serve("benchmarks.api:bare_app", "127.0.0.1", 0, workers=workers, on_ready=ready)


def start_server(cmd: list[str], path: str, body: bytes) -> tuple[subprocess.Popen, str]:
    """Start ``cmd``, read its URL from its first 'serving on' line, wait until ``path``
    answers 200 (workers may still be importing)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=REPO
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if "serving on" in line:
            url = line.split("serving on ", 1)[1].split()[0]
            break
        if not line and proc.poll() is not None:
            raise SystemExit(f"{' '.join(cmd)} exited with {proc.returncode}")
    else:
        raise SystemExit(f"{' '.join(cmd)} did not start")
    host, port = check_loopback(url)
    method = "POST" if body else "GET"
    while time.monotonic() < deadline:
        try:
            status, _ = request_once(host, port, method, path, body)
            if status == 200:
                return proc, url
        except OSError:
            time.sleep(0.1)
    raise SystemExit(f"{url}{path} did not answer")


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


def one_connection(host: str, port: int, path: str, body: bytes, n: int) -> list[float]:
    """Latencies (s) of n sequential POSTs on one kept-alive connection."""
    req = _request_bytes(host, "POST", path, body)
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
                raise SystemExit(f"{path} answered {status}")
    return out


# -- load at many connections: wrk, or an asyncio client ----------------------------------------


def load_wrk(url: str, path: str, body: bytes, connections: int, duration: float) -> dict:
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
            ["wrk", "-t1", f"-c{connections}", f"-d{max(1, round(duration))}s", "--latency",
             "-s", f.name, url + path],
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


async def _load_asyncio(host, port, path, body, connections, duration) -> dict:
    req = _request_bytes(host, "POST", path, body)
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


def load_python(host, port, path, body, connections, duration) -> dict:
    try:
        import uvloop

        return uvloop.run(_load_asyncio(host, port, path, body, connections, duration))
    except ImportError:
        return asyncio.run(_load_asyncio(host, port, path, body, connections, duration))


# -- the 10k batch --------------------------------------------------------------------------------


def batch_body(named: bool = False) -> bytes:
    poses = random_poses(BATCH, 2).tolist()
    if named:
        poses = [dict(zip(PARAMETER_NAMES, p, strict=True)) for p in poses]
    return json.dumps({"thetas": poses}).encode()


def batch_times(
    host: str, port: int, repeats: int, binary: bool = False, named: bool = False
) -> tuple[list[float], int, int]:
    body = batch_body(named)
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


def ik_inline_or_threaded(rounds: int = 10, calls: int = 100) -> dict[tuple[str, str], float]:
    """The /ik handler's work (``ik_answer``: solve, joints, JSON) in this process's asyncio loop,
    called inline and through FastAPI's thread pool, in turns: the median wall ms of a call."""
    from fastapi.concurrency import run_in_threadpool

    from handviz.api import schemas
    from handviz.api.routes.ik import ik_answer
    from handviz.model import HandModel

    hand = HandModel()
    requests = {k: schemas.IKRequest.model_validate_json(b) for k, b in ik_bodies().items()}
    for req in requests.values():
        ik_answer(hand, req)  # loads the kernels
    times: dict[tuple[str, str], list[float]] = {}

    async def run() -> None:
        for _ in range(rounds):
            for kind, req in requests.items():
                for how in ("inline", "thread pool"):
                    out = times.setdefault((kind, how), [])
                    for _ in range(calls):
                        t = time.perf_counter()
                        if how == "inline":
                            ik_answer(hand, req)
                        else:
                            await run_in_threadpool(ik_answer, hand, req)
                        out.append(time.perf_counter() - t)

    asyncio.run(run())
    return {key: statistics.median(v) * 1000 for key, v in times.items()}


def line(label: str, value: float, unit: str, goal: str, ratio: float, ok: bool) -> None:
    verdict = "met" if ok else "NOT MET"
    print(f"{label:34s} {value:10.2f} {unit:6s} goal {goal:12s} ratio {ratio:5.2f}  {verdict}")


def pooled(rounds: list[dict]) -> dict:
    """Rounds of load as one: requests and errors summed, the rate over the summed time, the
    latency percentiles the median of the rounds'."""
    requests = sum(r["requests"] for r in rounds)
    seconds = sum(r["requests"] / r["rps"] for r in rounds)
    return {
        "tool": f"{rounds[0]['tool']}, {len(rounds)} rounds",
        "rps": requests / seconds,
        "p50_ms": statistics.median(r["p50_ms"] for r in rounds),
        "p99_ms": statistics.median(r["p99_ms"] for r in rounds),
        "requests": requests,
        "errors": sum(r["errors"] for r in rounds),
    }


def _stats(latencies_s: list[float]) -> tuple[float, float]:
    ms = np.array(latencies_s) * 1000
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 99))


def _ratio_row(label: str, fk: float, bare: float, unit: str) -> None:
    print(f"  {label:30s} {fk:10.2f} {bare:10.2f}  {unit:6s} {fk / bare:6.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of load (default 10)")
    ap.add_argument("--connections", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=5, help="turns of /fk and the peer (default 5)")
    ap.add_argument("--workers", type=int, default=1, help="server worker processes")
    ap.add_argument("--python-load", action="store_true", help="use the Python client, not wrk")
    ap.add_argument("--url", help="an already running service on loopback (default: start one)")
    ap.add_argument("--serve-bare", action="store_true", help=argparse.SUPPRESS)  # the peer
    args = ap.parse_args()
    if args.serve_bare:
        serve_bare(args.workers)
        return

    load_before = os.getloadavg()[0]  # other work on the machine skews every figure below
    body = fk_body()
    procs = []
    try:
        if args.url:
            url = args.url.rstrip("/")
        else:
            cmd = [sys.executable, "-m", "handviz", "api", "--port", "0"]
            proc, url = start_server([*cmd, "--workers", str(args.workers)], "/health", b"")
            procs.append(proc)
        bare_cmd = [sys.executable, __file__, "--serve-bare", "--workers", str(args.workers)]
        proc, bare_url = start_server(bare_cmd, BARE_PATH, body)
        procs.append(proc)
        host, port = check_loopback(url)
        _, bare_port = check_loopback(bare_url)
        use_wrk = shutil.which("wrk") and not args.python_load

        def load(path: str, at: str, at_port: int) -> dict:
            seconds = args.duration / args.rounds
            if use_wrk:
                return load_wrk(at, path, body, args.connections, seconds)
            return load_python(host, at_port, path, body, args.connections, seconds)

        # /fk and the peer in turns of a fraction of the run each, so that both meet the same
        # noise (other work on the machine comes and goes within seconds)
        single, bare_single, fk_rounds, bare_rounds = [], [], [], []
        ik_requests = ik_bodies()
        ik_answers = {}  # the answers, and whether the server has /ik at all (--url)
        for kind, ik_body in ik_requests.items():
            status, answer = request_once(host, port, "POST", "/ik", ik_body)
            if status == 200:
                ik_answers[kind] = json.loads(answer)
        ik = {kind: [] for kind in ik_answers}
        for _ in range(args.rounds):
            single += one_connection(host, port, "/fk", body, 3000 // args.rounds)
            bare_single += one_connection(host, bare_port, BARE_PATH, body, 3000 // args.rounds)
            for kind, latencies in ik.items():
                latencies += one_connection(host, port, "/ik", ik_requests[kind], 400)
        for _ in range(args.rounds):
            fk_rounds.append(load("/fk", url, port))
            bare_rounds.append(load(BARE_PATH, bare_url, bare_port))
        fk_load, bare_load = pooled(fk_rounds), pooled(bare_rounds)
        times, sent, received = batch_times(host, port, 5)
        raw_times, _, raw_received = batch_times(host, port, 5, binary=True)
        try:
            named_times, named_sent, _ = batch_times(host, port, 3, named=True)
        except SystemExit as refused:  # a server from before named batches (--url)
            named_times, named_sent = [], str(refused)
    finally:
        for proc in procs:
            stop_server(proc)

    print(f"server: {url} ({'started here, ' if not args.url else ''}{args.workers} worker(s)); "
          f"peer: {bare_url}; {os.cpu_count()} cores shared with the load generator; load "
          f"average before {load_before:.1f}")  # fmt: skip
    print(f"POST /fk body: {len(body)} bytes (21 named values); the peer gets the same body")
    print()
    print(f"/fk at {args.connections} connections, {args.duration:.0f} s in all, "
          f"{fk_load['tool']}: {fk_load['requests']} requests, "
          f"{fk_load['errors']} errors")  # fmt: skip
    line("  requests per second", fk_load["rps"], "req/s", ">= 2,000",
         fk_load["rps"] / GOAL_RPS, fk_load["rps"] >= GOAL_RPS)  # fmt: skip
    print(f"  {'p50 latency':32s} {fk_load['p50_ms']:10.2f} ms")
    line("  p99 latency", fk_load["p99_ms"], "ms", "< 100 ms", fk_load["p99_ms"] / GOAL_P99_MS,
         fk_load["p99_ms"] < GOAL_P99_MS)  # fmt: skip
    errors = fk_load["errors"] + bare_load["errors"]
    verdict = "met" if fk_load["errors"] == 0 else "NOT MET"
    print(f"  {'errors':32s} {fk_load['errors']:10d}        goal 0{'':11s} {'':12s}{verdict}")
    print()
    p50, p99 = _stats(single)
    print(f"/fk on one connection, {len(single)} sequential requests (raw keep-alive socket):")
    line("  p50 latency", p50, "ms", "< 2 ms", p50 / GOAL_SINGLE_P50_MS, p50 < GOAL_SINGLE_P50_MS)
    print(f"  {'p99 latency':32s} {p99:10.2f} ms")
    print()
    bare_p50, bare_p99 = _stats(bare_single)
    print(f"/fk beside the bare peer (POST {BARE_PATH}: a bare FastAPI app, one trivial JSON "
          "route; same serve(), uvicorn settings, client, connections and body):")  # fmt: skip
    print(f"  {'':30s} {'/fk':>10s} {'bare':>10s}  {'':6s} {'/fk / bare':>6s}")
    _ratio_row(f"req/s at {args.connections} connections", fk_load["rps"], bare_load["rps"],
               "req/s")  # fmt: skip
    _ratio_row(f"p50 at {args.connections} connections", fk_load["p50_ms"], bare_load["p50_ms"],
               "ms")  # fmt: skip
    _ratio_row(f"p99 at {args.connections} connections", fk_load["p99_ms"], bare_load["p99_ms"],
               "ms")  # fmt: skip
    _ratio_row("p50 on one connection", p50, bare_p50, "ms")
    _ratio_row("p99 on one connection", p99, bare_p99, "ms")
    if errors != fk_load["errors"]:
        print(f"  the peer had {bare_load['errors']} errors")
    print()
    hop = ik_inline_or_threaded()
    if not ik:
        print("/ik: not served here (a server from before /ik, --url)")
    for kind, latencies in ik.items():
        answer = ik_answers[kind]
        worst = max(answer["reach_mm"].values())
        print(f"/ik on one connection, {kind} ({answer['iterations']} iterations, reach "
              f"{worst:.3g} mm at worst), {len(latencies)} sequential requests:")  # fmt: skip
        ik_p50, ik_p99 = _stats(latencies)
        if kind == "one fingertip":
            line("  p50 latency", ik_p50, "ms", "< 3 ms", ik_p50 / GOAL_IK_P50_MS,
                 ik_p50 < GOAL_IK_P50_MS)  # fmt: skip
        else:
            print(f"  {'p50 latency':32s} {ik_p50:10.2f} ms")
        print(f"  {'p99 latency':32s} {ik_p99:10.2f} ms")
        print(f"  {'p50 / bare peer p50':32s} {ik_p50 / bare_p50:10.2f}")
        print(f"  {'p99 / bare peer p99':32s} {ik_p99 / bare_p99:10.2f}")
    print("/ik's work in this process's event loop, median ms a call, inline and through the "
          "thread pool (the route runs it inline):")  # fmt: skip
    for kind in ik_bodies():
        inline, threaded = hop[(kind, "inline")], hop[(kind, "thread pool")]
        print(f"  {kind:30s} {inline:10.3f} {threaded:10.3f}  ms     {threaded / inline:6.2f}")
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
    if not named_times:
        print(f"  the same poses name-keyed: refused ({named_sent[:80]})")
        return
    best, med = min(named_times) * 1000, statistics.median(named_times) * 1000
    print(f"  the same poses name-keyed ({named_sent / 1e6:.1f} MB up; no goal, the pose-by-pose "
          f"path), best and median of {len(named_times)}:")  # fmt: skip
    print(f"  {'best':32s} {best:10.2f} ms")
    print(f"  {'median':32s} {med:10.2f} ms")


if __name__ == "__main__":
    main()
