"""The compiled batch path of forward kinematics: joint positions of N poses in one loop.

The seed's products multiplied out per pose (see :func:`handviz.model.kinematics.joint_positions`
for the algebra). Compiled by numba, because in NumPy the same arithmetic is a dozen passes over
memory for every pose component; one fused loop keeps each pose in registers. Imported on first
use, so ``import handviz`` does not pay for numba.
"""

from __future__ import annotations

import numba
import numpy as np

_DEG = np.pi / 180.0


@numba.njit(cache=True, nogil=True)
def joint_loop(
    thetas: np.ndarray,  # (N, 21) in the seed's order, degrees and mm
    mcp_x: np.ndarray,  # (5,) parameter index of mcp_x_F for T, I, M, R, L
    mcp_z: np.ndarray,  # (5,) of mcp_z_F
    third: np.ndarray,  # (5,) of dip_T, pip_I, pip_M, pip_R, pip_L
    yaw_pitch_roll: np.ndarray,  # (3,) of yaw, pitch, roll
    mcp_rest: np.ndarray,  # (5, 3) rest position j of each MCP
    lengths: np.ndarray,  # (5, 3) phalanx lengths (the thumb's third is 0)
    pip_plus_dip: float,  # 1 + 2/3: the distal phalanx turns by pip + dip
    out: np.ndarray,  # (N, 20, 3) joint positions in JOINT_NAMES order
) -> None:
    for i in range(thetas.shape[0]):
        t = thetas[i]
        # G = Ry(pitch) Rx(yaw) Rz(roll) (T5 T6 T7), written out
        yaw, pitch, roll = (
            t[yaw_pitch_roll[0]] * _DEG,
            t[yaw_pitch_roll[1]] * _DEG,
            t[yaw_pitch_roll[2]] * _DEG,
        )
        cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
        cr, sr = np.cos(roll), np.sin(roll)
        g00, g01, g02 = cp * cr + sp * sy * sr, -cp * sr + sp * sy * cr, sp * cy
        g10, g11, g12 = cy * sr, cy * cr, -sy
        g20, g21, g22 = -sp * cr + cp * sy * sr, sp * sr + cp * sy * cr, cp * cy
        tx, ty, tz = t[0], t[1], t[2]  # T8
        o = out[i]
        o[0, 0], o[0, 1], o[0, 2] = tx, ty, tz  # the wrist
        k = 1
        for f in range(5):
            a, b, p = t[mcp_x[f]] * _DEG, t[mcp_z[f]] * _DEG, t[third[f]] * _DEG
            ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
            jx, jy, jz = mcp_rest[f, 0], mcp_rest[f, 1], mcp_rest[f, 2]
            # In the MCP's frame R1 = Rx(mcp_x) Rz(mcp_z) a joint sits at (0, vy, vz), which R1
            # maps to vy * R1[:, 1] + vz * R1[:, 2].
            vy, vz = 0.0, 0.0
            for q in range(3 if f == 0 else 4):
                if q == 1:
                    vy = lengths[f, 0]
                elif q == 2:
                    vy += lengths[f, 1] * np.cos(p)
                    vz += lengths[f, 1] * np.sin(p)
                elif q == 3:
                    vy += lengths[f, 2] * np.cos(p * pip_plus_dip)
                    vz += lengths[f, 2] * np.sin(p * pip_plus_dip)
                lx = jx - vy * sb
                ly = jy + vy * ca * cb - vz * sa
                lz = jz + vy * sa * cb + vz * ca
                o[k, 0] = tx + g00 * lx + g01 * ly + g02 * lz
                o[k, 1] = ty + g10 * lx + g11 * ly + g12 * lz
                o[k, 2] = tz + g20 * lx + g21 * ly + g22 * lz
                k += 1
