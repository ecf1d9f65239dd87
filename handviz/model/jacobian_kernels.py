"""Compiled Jacobian tables, and the Jacobian of points carried by the segments, pose by pose.

The algebra is :mod:`handviz.model.jacobians`'s: every parameter moves a segment about a line
(a world axis ``a`` through a pivot ``o``), so a point ``p`` on it moves with ``a x p + c``,
``c = o x a`` (a translation: ``a = 0``, ``c`` its unit vector). Compiled by numba because in
NumPy the tables of one pose are some forty small array operations (hundreds of microseconds),
which inverse kinematics pays at every iteration; here they are a few hundred stores. Imported
on first use, like :mod:`handviz.model.fk_kernels`.
"""

from __future__ import annotations

import numba
import numpy as np

_DEG = np.pi / 180.0


@numba.njit(cache=True, inline="always")
def _line(out, segment, column, a0, a1, a2, o0, o1, o2, factor):
    """Add ``factor`` times the line (a, o x a), per degree, to one segment's column."""
    f = factor * _DEG
    out[segment, 0, column] += f * a0
    out[segment, 1, column] += f * a1
    out[segment, 2, column] += f * a2
    out[segment, 3, column] += f * (o1 * a2 - o2 * a1)
    out[segment, 4, column] += f * (o2 * a0 - o0 * a2)
    out[segment, 5, column] += f * (o0 * a1 - o1 * a0)


@numba.njit(cache=True, inline="always")
def _apply(frame, v):
    """frame @ (v, 1) for a 4x4 frame and a 3-vector."""
    return (
        frame[0, 0] * v[0] + frame[0, 1] * v[1] + frame[0, 2] * v[2] + frame[0, 3],
        frame[1, 0] * v[0] + frame[1, 1] * v[1] + frame[1, 2] * v[2] + frame[1, 3],
        frame[2, 0] * v[0] + frame[2, 1] * v[1] + frame[2, 2] * v[2] + frame[2, 3],
    )


@numba.njit(cache=True)
def pose_tables(
    theta: np.ndarray,  # (21,) degrees and mm
    frames: np.ndarray,  # (15, 4, 4) its segment frames
    finger_segments: np.ndarray,  # (5, 3) segment indices proximal..distal (-1: none)
    columns: np.ndarray,  # (5, 3) parameter index of mcp_x_F, mcp_z_F and the flexion
    yaw_pitch_roll: np.ndarray,  # (3,) parameter indices
    mcp_rest: np.ndarray,  # (5, 3) rest position of each MCP
    second_rest: np.ndarray,  # (5, 3) rest position of each PIP (the thumb's IP)
    dip_rest: np.ndarray,  # (4, 3) rest position of the DIP of I, M, R, L
    dip_per_pip: float,  # 2/3
    out: np.ndarray,  # (15, 6, 21): rows a (3) then c (3), per degree or mm
) -> None:
    """One pose's Jacobian tables: :func:`handviz.model.jacobians.jacobian_tables` of one pose."""
    out[:] = 0.0
    n_segments = frames.shape[0]
    for s in range(n_segments):  # x, y, z translate every segment alike
        for k in range(3):
            out[s, 3 + k, k] = 1.0
    g = frames[0]
    w0, w1, w2 = g[0, 3], g[1, 3], g[2, 3]  # the wrist, pivot of the palm's rotations
    pitch = theta[yaw_pitch_roll[1]] * _DEG
    for s in range(n_segments):
        # yaw turns about Ry(pitch) e_x, pitch about e_y, roll about G e_z
        _line(out, s, yaw_pitch_roll[0], np.cos(pitch), 0.0, -np.sin(pitch), w0, w1, w2, 1.0)
        _line(out, s, yaw_pitch_roll[1], 0.0, 1.0, 0.0, w0, w1, w2, 1.0)
        _line(out, s, yaw_pitch_roll[2], g[0, 2], g[1, 2], g[2, 2], w0, w1, w2, 1.0)
    for f in range(5):
        prox, second, distal = finger_segments[f, 0], finger_segments[f, 1], finger_segments[f, 2]
        r = frames[prox]
        m0, m1, m2 = _apply(g, mcp_rest[f])  # the MCP
        n_seg = 3 if distal >= 0 else 2
        p0, p1, p2 = _apply(r, second_rest[f])  # the PIP (the thumb's IP)
        q0, q1, q2 = 0.0, 0.0, 0.0
        if distal >= 0:  # the DIP
            q0, q1, q2 = _apply(frames[second], dip_rest[f - 1])
        for k in range(n_seg):
            s = finger_segments[f, k]
            # mcp_x about G e_x through the MCP, mcp_z about R_prox e_z through it
            _line(out, s, columns[f, 0], g[0, 0], g[1, 0], g[2, 0], m0, m1, m2, 1.0)
            _line(out, s, columns[f, 1], r[0, 2], r[1, 2], r[2, 2], m0, m1, m2, 1.0)
            if k >= 1:  # the flexion about R_prox e_x through the PIP
                _line(out, s, columns[f, 2], r[0, 0], r[1, 0], r[2, 0], p0, p1, p2, 1.0)
            if k == 2:  # the DIP coupling: pip also turns the distal phalanx about the DIP
                _line(out, s, columns[f, 2], r[0, 0], r[1, 0], r[2, 0], q0, q1, q2, dip_per_pip)


@numba.njit(cache=True, nogil=True)
def table_loop(
    thetas: np.ndarray,  # (M, 21)
    frames: np.ndarray,  # (M, 15, 4, 4)
    finger_segments: np.ndarray,
    columns: np.ndarray,
    yaw_pitch_roll: np.ndarray,
    mcp_rest: np.ndarray,
    second_rest: np.ndarray,
    dip_rest: np.ndarray,
    dip_per_pip: float,
    out: np.ndarray,  # (M, 15, 6, 21)
) -> None:
    """:func:`pose_tables` of M poses."""
    for i in range(thetas.shape[0]):
        pose_tables(
            thetas[i], frames[i], finger_segments, columns, yaw_pitch_roll, mcp_rest,
            second_rest, dip_rest, dip_per_pip, out[i],
        )  # fmt: skip


@numba.njit(cache=True, inline="always")
def point_rows(tables, segment, p0, p1, p2, columns, out, row):
    """The Jacobian of a point p carried by ``segment``: ``out[row + d, k]`` = d p_d / d theta
    of parameter ``columns[k]``, i.e. the d-th coordinate of ``a x p + c``."""
    t = tables[segment]
    for k in range(columns.shape[0]):
        c = columns[k]
        out[row, k] = t[1, c] * p2 - t[2, c] * p1 + t[3, c]
        out[row + 1, k] = t[2, c] * p0 - t[0, c] * p2 + t[4, c]
        out[row + 2, k] = t[0, c] * p1 - t[1, c] * p0 + t[5, c]


@numba.njit(cache=True, nogil=True)
def point_jacobian_loop(
    tables: np.ndarray,  # (M, 15, 6, 21)
    segments: np.ndarray,  # (R,) segment carrying each point
    points: np.ndarray,  # (M, R, 3) world positions
    out: np.ndarray,  # (M, R, 3, 21)
) -> None:
    """d p / d theta of R points carried by segments, for M poses."""
    columns = np.arange(tables.shape[3])
    for i in range(tables.shape[0]):
        for r in range(segments.shape[0]):
            p = points[i, r]
            point_rows(tables[i], segments[r], p[0], p[1], p[2], columns, out[i, r], 0)
