"""The command and the importable app, each as a real uvicorn process on a free port."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import httpx
import pytest

from tests.conftest import free_port, random_poses

ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}


def wait_healthy(url: str, proc: subprocess.Popen, timeout: float = 30) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"server exited with {proc.returncode}: {proc.stdout.read()}")
        try:
            if httpx.get(url + "/health", timeout=1).status_code == 200:
                return
        except httpx.TransportError:
            time.sleep(0.1)
    raise AssertionError(f"{url} did not answer within {timeout} s")


def stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.stdout.read() if proc.stdout else ""


def start_command(*args: str) -> tuple[subprocess.Popen, str]:
    """`handviz api --port 0 ...`; its first line says where it serves."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "handviz", "api", "--port", "0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=ENV,
    )
    line = ""
    deadline = time.monotonic() + 30
    while "serving on" not in line and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            raise AssertionError(f"handviz api exited with {proc.returncode}")
    url = line.split("serving on ", 1)[1].split()[0]
    return proc, url


def test_command_serves_and_stops_on_ctrl_c(model):
    proc, url = start_command("--cors-origin", "https://a.example", "https://b.example")
    try:
        assert url.startswith("http://127.0.0.1:")
        wait_healthy(url, proc)
        theta = random_poses(1, 21)[0]
        r = httpx.post(url + "/fk", json={"theta": theta.tolist()})
        assert r.status_code == 200
        assert r.json()["joints"]["L_tip"] == pytest.approx(model.forward(theta).joints["L_tip"])
        r = httpx.post(url + "/fk", json={}, headers={"Origin": "https://b.example"})
        assert r.headers["access-control-allow-origin"] == "https://b.example"
    finally:
        out = stop(proc)
    assert "Application shutdown complete" in out and proc.returncode == 0, out


def test_command_with_two_workers(model):
    proc, url = start_command("--workers", "2", "--cors-origin", "https://a.example")
    try:
        wait_healthy(url, proc, timeout=60)
        for i in range(8):  # the two workers share the socket; every answer is right
            theta = random_poses(1, 100 + i)[0]
            r = httpx.post(
                url + "/fk", json={"theta": theta.tolist()}, headers={"Origin": "https://a.example"}
            )
            assert r.status_code == 200
            assert r.headers["access-control-allow-origin"] == "https://a.example"
            assert r.json()["joints"]["I_tip"] == pytest.approx(
                model.forward(theta).joints["I_tip"]
            )
    finally:
        out = stop(proc)
    assert proc.returncode == 0, out


def test_command_stops_cleanly_on_sigterm():
    proc, url = start_command()
    wait_healthy(url, proc)
    proc.send_signal(signal.SIGTERM)
    proc.wait(15)
    out = proc.stdout.read()
    assert "Application shutdown complete" in out and proc.returncode == 0, out


def test_command_on_a_busy_port_names_it():
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen(1)
        port = holder.getsockname()[1]
        done = subprocess.run(
            [sys.executable, "-m", "handviz", "api", "--port", str(port)],
            capture_output=True,
            text=True,
            env=ENV,
            timeout=60,
        )
    assert done.returncode == 2
    assert f"port {port} on 127.0.0.1 is already in use" in done.stderr


def test_uvicorn_serves_the_importable_app(model):
    port = free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "uvicorn",
            "handviz.api:app",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=ENV,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        wait_healthy(url, proc)
        r = httpx.post(url + "/fk/batch", json={"thetas": random_poses(3, 5).tolist()})
        assert r.status_code == 200 and r.json()["count"] == 3
        assert httpx.get(url + "/docs").status_code == 200
    finally:
        out = stop(proc)
    assert proc.returncode == 0, out
