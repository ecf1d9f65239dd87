"""06: inverse kinematics: put a fingertip where you want it, inside the ranges.

python examples/06_inverse_kinematics.py
"""

import numpy as np

from handviz import HandModel
from handviz.model.ik import solve_ik

model = HandModel()
start = model.forward({})
target = start.joints["I_tip"] + np.array([0.0, -40.0, 60.0])  # down and towards the palm
result = solve_ik(model, {"I_tip": target}, start.theta)
print("free parameters:", result.free)
print(
    f"reach {result.reach['I_tip']:.2f} mm after {result.iterations} iterations,"
    f" converged {result.converged}"
)
print("index angles:", {k: round(v, 1) for k, v in result.theta_dict.items() if k.endswith("_I")})
far = solve_ik(model, {"I_tip": target + [0.0, 0.0, 500.0]}, start.theta)  # out of reach
print(f"out of reach: {far.reach['I_tip']:.1f} mm away, pointing at it, inside the ranges")
