"""02: the REST service from a program: start it beside this script, ask it for poses.

python examples/02_rest_client.py      (or point BASE at a running `handviz api`)
"""

import json
import urllib.request

from handviz.api import create_app
from handviz.api.server import start_in_thread

server = start_in_thread(create_app(), port=0)  # a free port on 127.0.0.1
BASE = server.url


def post(path: str, body: dict) -> dict:
    request = urllib.request.Request(
        BASE + path, json.dumps(body).encode(), {"Content-Type": "application/json"}
    )
    with urllib.request.urlopen(request) as answer:
        return json.load(answer)


try:
    fk = post("/fk", {"theta": {"pip_I": 45}})
    print("POST /fk: index tip", [round(c, 1) for c in fk["joints"]["I_tip"]])
    batch = post("/fk/batch", {"thetas": ["fist", {"pip_I": 90}, [0.0] * 21]})
    print("POST /fk/batch:", batch["count"], "poses")
    try:
        post("/fk", {"theta": {"pip_I": 200}})
    except urllib.error.HTTPError as exc:  # out of range: a 422 that names the parameter
        print("out of range:", exc.code, json.load(exc)["detail"])
finally:
    server.stop()
