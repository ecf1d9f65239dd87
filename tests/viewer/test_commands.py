"""`handviz serve` as the command starts it: viewer, REST beside it, clear messages."""

import json
import urllib.request

from handviz.cli import build_parser
from handviz.viewer.commands import start
from tests.conftest import free_port, wait_until
from tests.viewer.fakes import FakeRecording, fake_backends


def _args(*extra):
    return build_parser("serve").parse_args(["serve", "--port", str(free_port()), *extra])


def _get(url):
    with urllib.request.urlopen(url, timeout=5) as r:
        return r.status, r.read()


def test_a_recording_that_will_not_load_is_one_message_and_the_viewer_runs(model, tmp_path):
    args = _args("--recording", "missing.npz", "--no-api")
    app, api, messages = start(args, fake_backends(model, recording=FakeRecording(model, 2, 20)))
    try:
        assert api is None
        assert messages == ["recording missing.npz not loaded: no such recording: missing.npz."]
        assert _get(app.url + "/")[0] == 200
        assert app.notices.kept[-1][0] == "Recording not loaded: missing.npz"  # tabs see it too
    finally:
        app.stop()


def test_no_arguments_shows_the_first_demo_recording_paused_on_its_first_frame(model, tmp_path):
    (tmp_path / "b.npz").write_bytes(b"")
    (tmp_path / "a.npz").write_bytes(b"")
    opened = []
    backends = fake_backends(model, recording=FakeRecording(model, 2, 20))
    inner = backends.open_recording
    backends.open_recording = lambda path: opened.append(path) or inner(path)
    app, api, messages = start(_args("--no-api"), backends, demo_dir=tmp_path)
    try:
        assert opened == [str(tmp_path / "a.npz")] and messages == []
        assert app.session.feed is not None and app.session.feed.name == "a.npz"
        assert wait_until(lambda: app.session.current is not None)
        assert app.session.current.index == 0 and not app.player.playing
    finally:
        app.stop()


def test_no_data_is_the_model_alone(model, tmp_path):
    (tmp_path / "a.npz").write_bytes(b"")
    app, api, messages = start(_args("--no-data", "--no-api"), fake_backends(model), tmp_path)
    try:
        assert messages == [] and app.session.feed is None
        assert _get(app.url + "/")[0] == 200
    finally:
        app.stop()


def test_the_rest_service_runs_beside_the_viewer(model, tmp_path):
    backends = fake_backends(model)
    port = free_port()
    app, api, messages = start(_args("--no-data", "--api-port", str(port)), backends, tmp_path)
    try:
        assert api is not None and api.port == port
        status, body = _get(api.url + "/health")
        assert status == 200 and json.loads(body)["status"] == "ok"
        assert _get(app.url + "/")[0] == 200
    finally:
        api.stop()
        app.stop()
    # a busy REST port: the viewer still starts, the message says which option
    with __import__("socket").socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        taken = busy.getsockname()[1]
        app, api, messages = start(_args("--no-data", "--api-port", str(taken)), backends, tmp_path)
        try:
            assert api is None
            assert messages[0].startswith(f"REST service not started (--api-port {taken})")
        finally:
            app.stop()


def test_serve_prints_its_address_and_stops_cleanly_on_sigterm(tmp_path):
    import signal
    import subprocess
    import sys

    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "handviz", "serve", "--no-data", "--no-api", "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("Ctrl-C to stop"):
                break
        assert f"handviz viewer:  http://127.0.0.1:{port}\n" in lines
        assert _get(f"http://127.0.0.1:{port}/")[0] == 200
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()
