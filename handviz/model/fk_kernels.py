"""Compiled forward kinematics: segment frames and joint positions of N poses, one loop each.

The seed's products, regrouped and multiplied out per pose (the algebra is in the docstrings of
:func:`handviz.model.kinematics.segment_frames` and :func:`~handviz.model.kinematics.
joint_positions`). Compiled by numba, because in NumPy the same arithmetic is a dozen passes over
memory for every pose, or, for one pose, some thirty small array operations; one fused loop keeps
each pose in registers. Imported on first use, so ``import handviz`` does not pay for numba.
"""

from __future__ import annotations

import numba
import numpy as np

_DEG = np.pi / 180.0


@numba.njit(cache=True, inline="always")
def _palm_rotation(t, yaw_pitch_roll):
    """The 9 entries, row by row, of G = Ry(pitch) Rx(yaw) Rz(roll) (T5 T6 T7) of pose t."""
    yaw = t[yaw_pitch_roll[0]] * _DEG
    pitch = t[yaw_pitch_roll[1]] * _DEG
    roll = t[yaw_pitch_roll[2]] * _DEG
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    return (
        cp * cr + sp * sy * sr, -cp * sr + sp * sy * cr, sp * cy,
        cy * sr, cy * cr, -sy,
        -sp * cr + cp * sy * sr, sp * sr + cp * sy * cr, cp * cy,
    )  # fmt: skip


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
        g00, g01, g02, g10, g11, g12, g20, g21, g22 = _palm_rotation(t, yaw_pitch_roll)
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


@numba.njit(cache=True, inline="always")
def _attach(frames, parent, child, r00, r01, r02, r10, r11, r12, r20, r21, r22, c0, c1, c2):
    """frames[child] = frames[parent] @ [R | c - R c]: a rotation R about the rest point c."""
    t0 = c0 - (r00 * c0 + r01 * c1 + r02 * c2)
    t1 = c1 - (r10 * c0 + r11 * c1 + r12 * c2)
    t2 = c2 - (r20 * c0 + r21 * c1 + r22 * c2)
    p = frames[parent]
    o = frames[child]
    for row in range(3):
        a, b, c = p[row, 0], p[row, 1], p[row, 2]
        o[row, 0] = a * r00 + b * r10 + c * r20
        o[row, 1] = a * r01 + b * r11 + c * r21
        o[row, 2] = a * r02 + b * r12 + c * r22
        o[row, 3] = a * t0 + b * t1 + c * t2 + p[row, 3]
    o[3, 0], o[3, 1], o[3, 2], o[3, 3] = 0.0, 0.0, 0.0, 1.0


@numba.njit(cache=True, nogil=True)
def frame_loop(
    thetas: np.ndarray,  # (N, 21) in the seed's order, degrees and mm
    mcp_x: np.ndarray,  # (5,) parameter index of mcp_x_F for T, I, M, R, L
    mcp_z: np.ndarray,  # (5,) of mcp_z_F
    third: np.ndarray,  # (5,) of dip_T, pip_I, pip_M, pip_R, pip_L
    yaw_pitch_roll: np.ndarray,  # (3,) of yaw, pitch, roll
    mcp_rest: np.ndarray,  # (5, 3) rest position j of each MCP
    second_rest: np.ndarray,  # (5, 3) rest position m of each PIP (the thumb's IP)
    dip_rest: np.ndarray,  # (4, 3) rest position q of the DIP of I, M, R, L
    dip_per_pip: float,  # 2/3
    out: np.ndarray,  # (N, 15, 4, 4) segment frames in SEGMENT_NAMES order
) -> None:
    for i in range(thetas.shape[0]):
        t = thetas[i]
        f = out[i]
        # the palm: G = T8 T5 T6 T7 = [Ry(pitch) Rx(yaw) Rz(roll) | (x, y, z)]
        g = f[0]
        (
            g[0, 0], g[0, 1], g[0, 2], g[1, 0], g[1, 1], g[1, 2], g[2, 0], g[2, 1], g[2, 2]
        ) = _palm_rotation(t, yaw_pitch_roll)  # fmt: skip
        g[0, 3], g[1, 3], g[2, 3] = t[0], t[1], t[2]
        g[3, 0], g[3, 1], g[3, 2], g[3, 3] = 0.0, 0.0, 0.0, 1.0
        for k in range(5):
            a, b, p = t[mcp_x[k]] * _DEG, t[mcp_z[k]] * _DEG, t[third[k]] * _DEG
            ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
            cq, sq = np.cos(p), np.sin(p)
            proximal = 1 if k == 0 else 3 * k  # T_proximal, or F_proximal
            # R1 = Rx(mcp_x) Rz(mcp_z) about the MCP (T4 T2 T3 T1)
            j0, j1, j2 = mcp_rest[k, 0], mcp_rest[k, 1], mcp_rest[k, 2]
            _attach(f, 0, proximal, cb, -sb, 0.0, ca * sb, ca * cb, -sa, sa * sb, sa * cb, ca,
                    j0, j1, j2)  # fmt: skip
            # Rx(pip) (the thumb: Rx(dip_T)) about the second joint (T1^-1 P3 P2 P1)
            m0, m1, m2 = second_rest[k, 0], second_rest[k, 1], second_rest[k, 2]
            _attach(f, proximal, proximal + 1, 1.0, 0.0, 0.0, 0.0, cq, -sq, 0.0, sq, cq,
                    m0, m1, m2)  # fmt: skip
            if k > 0:  # Rx(dip), dip = 2/3 pip, about the DIP (P1^-1 N3 N2 N1)
                d = p * dip_per_pip
                cd, sd = np.cos(d), np.sin(d)
                q0, q1, q2 = dip_rest[k - 1, 0], dip_rest[k - 1, 1], dip_rest[k - 1, 2]
                _attach(f, proximal + 1, proximal + 2, 1.0, 0.0, 0.0, 0.0, cd, -sd, 0.0, sd, cd,
                        q0, q1, q2)  # fmt: skip
