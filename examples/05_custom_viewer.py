"""05: a small viewer of your own on viser: the posed hand and one slider.

python examples/05_custom_viewer.py            # then open the address it prints
python examples/05_custom_viewer.py --seconds 3   # stop by itself (as the tests run it)
"""

import argparse
import time

import viser

from handviz import HandModel
from handviz.viewer.scene import HandDrawing

parser = argparse.ArgumentParser()
parser.add_argument("--seconds", type=float, default=None)
parser.add_argument("--port", type=int, default=8099)
args = parser.parse_args()

model = HandModel()
server = viser.ViserServer(host="127.0.0.1", port=args.port, verbose=False)
server.scene.set_up_direction("+y")
hand = HandDrawing(server.scene, "/hand", model)
hand.update(model.forward({}).frame_array)
pip = server.gui.add_slider("pip_I", min=0.0, max=120.0, step=1.0, initial_value=0.0)


@pip.on_update
def _(event) -> None:  # the slider moves the index finger
    hand.update(model.forward({"pip_I": pip.value}).frame_array)


print(f"viewer: http://127.0.0.1:{server.get_port()}")
end = None if args.seconds is None else time.monotonic() + args.seconds
try:
    while end is None or time.monotonic() < end:
        time.sleep(0.2)
finally:
    server.stop()
