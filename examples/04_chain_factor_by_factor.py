"""04: the seed's chain of transforms, factor by factor, applied to a point of a segment.

A point P in rest-pose coordinates lands at T(theta) P in the world, T the product of the
seed's factors read left to right; the product acts on P from the right, factor by factor.

    python examples/04_chain_factor_by_factor.py
"""

import numpy as np

from handviz import HandModel

model = HandModel()
theta = {"pip_I": 60, "mcp_x_I": 30, "yaw": 20, "x": 10, "y": -40, "z": -500}
chain = model.chain("I_middle", theta)
print("T(theta) =", " ".join(f.name for f in chain))
point = np.append(model.rest_joints()["I_dip"], 1.0)  # the middle phalanx's distal end
for factor in reversed(chain):  # right to left: P1 first
    point = factor.matrix @ point
    print(f"  after {factor.name:3s} = {factor.formula:24s} -> {point[:3].round(1)}")
posed = model.forward(theta).joints["I_dip"]
print("the joint in the posed hand:", posed.round(1), "(the same point)")
