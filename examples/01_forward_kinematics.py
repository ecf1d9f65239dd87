"""01: forward kinematics of the 21-parameter hand, one pose and many.

python examples/01_forward_kinematics.py
"""

import numpy as np

from handviz import HandModel
from handviz.model.parameters import PARAMETERS

model = HandModel()  # the default geometry: hand length 190 mm, a right hand
pose = model.forward({"pip_I": 45, "mcp_x_M": 30})  # degrees and mm; missing names are 0
print("index tip (mm, world):", pose.joints["I_tip"].round(1))
print("middle phalanx frame:\n", pose.frames["I_middle"].round(3))

fist = model.forward("fist")  # a preset's name is a pose too
print("fist: thumb tip", fist.joints["T_tip"].round(1))

# many poses at once, drawn inside the documented ranges
rng = np.random.default_rng(0)
lo = np.array([-200.0 if p.min is None else p.min for p in PARAMETERS])
hi = np.array([200.0 if p.max is None else p.max for p in PARAMETERS])
joints = model.forward_batch(rng.uniform(lo, hi, size=(1000, 21)))
print("1000 poses ->", joints.shape, "joints")

left = HandModel(side="left")  # the mirror image, the same parameters and ranges
print("left index tip:", left.forward({"pip_I": 45}).joints["I_tip"].round(1))
