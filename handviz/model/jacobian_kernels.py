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
def _apply(frame, v):
    """frame @ (v, 1) for a 4x4 frame and a 3-vector."""
    return (
        frame[0, 0] * v[0] + frame[0, 1] * v[1] + frame[0, 2] * v[2] + frame[0, 3],
        frame[1, 0] * v[0] + frame[1, 1] * v[1] + frame[1, 2] * v[2] + frame[1, 3],
        frame[2, 0] * v[0] + frame[2, 1] * v[1] + frame[2, 2] * v[2] + frame[2, 3],
    )


@numba.njit(cache=True, inline="always")
def _set_line(lines, i, a0, a1, a2, o0, o1, o2):
    """lines[i] = (a, o x a) per degree: a rotation about axis a through the pivot o."""
    lines[i, 0], lines[i, 1], lines[i, 2] = a0 * _DEG, a1 * _DEG, a2 * _DEG
    lines[i, 3] = (o1 * a2 - o2 * a1) * _DEG
    lines[i, 4] = (o2 * a0 - o0 * a2) * _DEG
    lines[i, 5] = (o0 * a1 - o1 * a0) * _DEG


@numba.njit(cache=True)
def pose_lines(
    theta: np.ndarray,  # (21,) degrees and mm
    frames: np.ndarray,  # (15, 4, 4) its segment frames
    finger_segments: np.ndarray,  # (5, 3) segment indices proximal..distal (-1: none)
    pitch_index: int,  # the parameter index of pitch
    mcp_rest: np.ndarray,  # (5, 3) rest position of each MCP
    second_rest: np.ndarray,  # (5, 3) rest position of each PIP (the thumb's IP)
    dip_rest: np.ndarray,  # (4, 3) rest position of the DIP of I, M, R, L
    lines: np.ndarray,  # (22, 6) out
) -> None:
    """The 22 elementary rotations of one pose as lines (a, o x a) per degree: 0 yaw about
    Ry(pitch) e_x, 1 pitch about e_y, 2 roll about G e_z (all through the wrist); 3 + f mcp_x of
    finger f about G e_x and 8 + f mcp_z about R_prox e_z (through its MCP); 13 + f its flexion
    about R_prox e_x through the PIP (the thumb's IP); 18 + f - 1 the DIP of I, M, R, L (f >= 1)
    about the same axis through the DIP, per degree of the DIP itself."""
    g = frames[0]
    w0, w1, w2 = g[0, 3], g[1, 3], g[2, 3]  # the wrist
    pitch = theta[pitch_index] * _DEG
    _set_line(lines, 0, np.cos(pitch), 0.0, -np.sin(pitch), w0, w1, w2)
    _set_line(lines, 1, 0.0, 1.0, 0.0, w0, w1, w2)
    _set_line(lines, 2, g[0, 2], g[1, 2], g[2, 2], w0, w1, w2)
    for f in range(5):
        r = frames[finger_segments[f, 0]]
        m0, m1, m2 = _apply(g, mcp_rest[f])  # the MCP
        _set_line(lines, 3 + f, g[0, 0], g[1, 0], g[2, 0], m0, m1, m2)
        _set_line(lines, 8 + f, r[0, 2], r[1, 2], r[2, 2], m0, m1, m2)
        p0, p1, p2 = _apply(r, second_rest[f])  # the PIP (the thumb's IP)
        _set_line(lines, 13 + f, r[0, 0], r[1, 0], r[2, 0], p0, p1, p2)
        if finger_segments[f, 2] >= 0:
            q0, q1, q2 = _apply(frames[finger_segments[f, 1]], dip_rest[f - 1])  # the DIP
            _set_line(lines, 17 + f, r[0, 0], r[1, 0], r[2, 0], q0, q1, q2)


@numba.njit(cache=True)
def scatter_lines(
    lines: np.ndarray,  # (22, 6) from pose_lines
    chain_line: np.ndarray,  # (15, E) per segment, the lines that turn it, proximal to distal
    chain_param: np.ndarray,  # (15, E) the parameter of each
    chain_mult: np.ndarray,  # (15, E) degrees of the line per degree of the parameter
    chain_len: np.ndarray,  # (15,) how many
    out: np.ndarray,  # (15, 6, 21): rows a (3) then c (3), per degree or mm
) -> None:
    """The Jacobian tables from the lines: each segment's column of a parameter is the sum of
    its lines' (the DIP coupling: pip turns the distal phalanx about the PIP and, by 2/3,
    about the DIP); x, y, z translate every segment alike."""
    out[:] = 0.0
    for s in range(out.shape[0]):
        for k in range(3):
            out[s, 3 + k, k] = 1.0
        for e in range(chain_len[s]):
            line, col, mult = chain_line[s, e], chain_param[s, e], chain_mult[s, e]
            for row in range(6):
                out[s, row, col] += mult * lines[line, row]


@numba.njit(cache=True)
def pose_tables(
    theta: np.ndarray,
    frames: np.ndarray,
    finger_segments: np.ndarray,
    pitch_index: int,
    mcp_rest: np.ndarray,
    second_rest: np.ndarray,
    dip_rest: np.ndarray,
    chain_line: np.ndarray,
    chain_param: np.ndarray,
    chain_mult: np.ndarray,
    chain_len: np.ndarray,
    lines: np.ndarray,  # (22, 6) scratch, holds the lines afterwards
    out: np.ndarray,  # (15, 6, 21)
) -> None:
    """One pose's Jacobian tables: :func:`handviz.model.jacobians.jacobian_tables` of one pose."""
    pose_lines(theta, frames, finger_segments, pitch_index, mcp_rest, second_rest, dip_rest, lines)
    scatter_lines(lines, chain_line, chain_param, chain_mult, chain_len, out)


@numba.njit(cache=True)
def point_hessian_dot(
    lines: np.ndarray,  # (22, 6) from pose_lines
    chain_line: np.ndarray,
    chain_param: np.ndarray,
    chain_mult: np.ndarray,
    chain_len: np.ndarray,
    segment: int,  # the segment carrying the point
    p: np.ndarray,  # (3,) the point, world
    r: np.ndarray,  # (3,) a direction
    slot: np.ndarray,  # (21,) each parameter's row in out, -1 to leave it out
    out: np.ndarray,  # (n, n) accumulates r . d2 p / d theta_i d theta_j
) -> None:
    """Add the second derivatives of ``r . p`` for a point carried by ``segment`` to ``out``.

    For two rotations e, f of the chain, f not proximal to e, d2 p / du_e du_f = a_e x v_f with
    v_f = a_f x p + c_f the velocity of f (the line of f turns with e; translations have none),
    and a parameter's rotations are its lines times their multipliers (the DIP coupling)."""
    n = chain_len[segment]
    for e in range(n):
        se = slot[chain_param[segment, e]]
        if se < 0:
            continue
        le = chain_line[segment, e]
        a0, a1, a2 = lines[le, 0], lines[le, 1], lines[le, 2]
        # r . (a_e x v) = (r x a_e) . v
        b0, b1, b2 = r[1] * a2 - r[2] * a1, r[2] * a0 - r[0] * a2, r[0] * a1 - r[1] * a0
        for f in range(e, n):
            sf = slot[chain_param[segment, f]]
            if sf < 0:
                continue
            lf = chain_line[segment, f]
            v0 = lines[lf, 1] * p[2] - lines[lf, 2] * p[1] + lines[lf, 3]
            v1 = lines[lf, 2] * p[0] - lines[lf, 0] * p[2] + lines[lf, 4]
            v2 = lines[lf, 0] * p[1] - lines[lf, 1] * p[0] + lines[lf, 5]
            value = chain_mult[segment, e] * chain_mult[segment, f] * (b0 * v0 + b1 * v1 + b2 * v2)
            out[se, sf] += value
            if f != e:
                out[sf, se] += value


@numba.njit(cache=True, nogil=True)
def table_loop(
    thetas: np.ndarray,  # (M, 21)
    frames: np.ndarray,  # (M, 15, 4, 4)
    finger_segments: np.ndarray,
    pitch_index: int,
    mcp_rest: np.ndarray,
    second_rest: np.ndarray,
    dip_rest: np.ndarray,
    chain_line: np.ndarray,
    chain_param: np.ndarray,
    chain_mult: np.ndarray,
    chain_len: np.ndarray,
    out: np.ndarray,  # (M, 15, 6, 21)
) -> None:
    """:func:`pose_tables` of M poses."""
    lines = np.empty((22, 6))
    for i in range(thetas.shape[0]):
        pose_tables(
            thetas[i], frames[i], finger_segments, pitch_index, mcp_rest, second_rest, dip_rest,
            chain_line, chain_param, chain_mult, chain_len, lines, out[i],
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
